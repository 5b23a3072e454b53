"""Dense stereo on the CPU (OpenCV SGBM + depth-consistency fusion) on a tiny rendered scene."""

from __future__ import annotations

import numpy as np
import pytest

from reconstruction import evaluate as ev
from reconstruction.render import intrinsics_for, render, rotation_cam_from_world
from reconstruction.dense import (DenseOptions, backproject, camera_matrix, choose_neighbours,
                                  dense_cloud, fuse, pair_depth)
from tests.helpers import CAM, ring_views, tiny_truth

pytest.importorskip("cv2")


def _scene(n=8, scale=0.1):
    truth = tiny_truth()
    intr = intrinsics_for(CAM, scale)
    v = ring_views(n)
    R = rotation_cam_from_world(v[:, 3], v[:, 4])
    imgs = render(truth, intr, v[:, :3], R, seed=1)
    K = camera_matrix(intr.focal_px, intr.cx_px, intr.cy_px)
    ref = ev.reference_surface(truth)
    return truth, intr, K, R, v[:, :3], list(imgs), ref


def test_pair_depth_matches_the_true_depth():
    truth, intr, K, R, C, imgs, ref = _scene()
    pts = ref.points[ref.in_roi]
    z_true = (pts - C[0]) @ R[0][2]
    d = pair_depth(imgs[0], imgs[1], K, R[0], C[0], R[1], C[1],
                   (0.7 * z_true.min(), 1.3 * z_true.max()))
    assert d.shape == imgs[0].shape
    good = np.isfinite(d)
    assert good.mean() > 0.2
    world = backproject(d, K, R[0], C[0])
    err = np.abs(ev.surface_distance(truth, world))
    gsd = float(np.median(z_true)) / intr.focal_px
    assert np.median(err) < 2 * gsd, (np.median(err), gsd)


def test_fusion_keeps_only_agreeing_pairs():
    d = np.full((3, 2, 2), np.nan, np.float32)
    d[:, 0, 0] = [10.0, 10.05, 10.02]      # three agree
    d[:, 0, 1] = [10.0, 12.0, np.nan]      # two disagree
    d[:2, 1, 0] = [5.0, 5.01]              # two agree
    f = fuse(d, DenseOptions(depth_tolerance=0.01, min_consistent=2))
    assert np.isclose(f[0, 0], np.mean([10.0, 10.05, 10.02]), atol=1e-4)
    assert np.isnan(f[0, 1]) and np.isnan(f[1, 1])
    assert np.isclose(f[1, 0], 5.005, atol=1e-4)


def test_neighbours_are_the_adjacent_ring_cameras():
    truth, intr, K, R, C, imgs, ref = _scene()
    nb = choose_neighbours(K, R, C, (intr.width_px, intr.height_px),
                           ref.points[ref.in_roi][::7], DenseOptions(max_neighbours=2))
    for i, js in enumerate(nb):
        assert sorted(js) == sorted([(i - 1) % 8, (i + 1) % 8]), (i, js)


def test_dense_cloud_is_accurate_and_complete():
    truth, intr, K, R, C, imgs, ref = _scene()
    cloud = dense_cloud(imgs, K, R, C, ref.points[ref.in_roi][::5])
    assert cloud.n_references == 8 and cloud.n_pairs >= 16
    dist = np.abs(ev.surface_distance(truth, cloud.points))
    gsd = 20.0 / intr.focal_px
    assert np.median(dist) < 2 * gsd
    comp, _, _ = ev.completeness(ref, cloud.points, 5 * gsd)
    assert comp > 0.8, comp


def test_fused_median_is_numpys_nanmedian():
    from reconstruction.dense import _median_finite
    rng = np.random.default_rng(0)
    d = rng.normal(10.0, 0.1, (4, 30, 40)).astype(np.float32)
    d[rng.random(d.shape) < 0.5] = np.nan  # every count 0..4 of finite values occurs
    med, k = _median_finite(d)
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        want = np.nanmedian(d, axis=0)
    assert np.array_equal(np.isnan(med), np.isnan(want)) and np.allclose(med, want, equal_nan=True)
    assert np.array_equal(k, np.isfinite(d).sum(axis=0)) and set(np.unique(k)) == {0, 1, 2, 3, 4}


def test_depth_range_is_the_covisible_points_widened():
    from reconstruction.dense import _depth_range
    z = np.array([-1.0, 10.0, 20.0, 30.0, 200.0])
    seen = np.array([True, True, True, True, False])  # the far point is not in both photos
    lo, hi = _depth_range(z, seen, 0.1)
    assert 0.9 * 10.0 <= lo <= 0.9 * 10.5 and 1.1 * 29.5 <= hi <= 1.1 * 30.0
    assert _depth_range(z, np.zeros(5, bool), 0.1) is None


def test_downscaled_matching_still_rebuilds_the_scene():
    truth, intr, K, R, C, imgs, ref = _scene()
    cloud = dense_cloud(imgs, K, R, C, ref.points[ref.in_roi][::5],
                        DenseOptions(downscale=2, stride_px=2))
    dist = np.abs(ev.surface_distance(truth, cloud.points))
    gsd = 20.0 / (intr.focal_px / 2)  # the matched images' GSD
    assert np.median(dist) < 2 * gsd
    comp, _, _ = ev.completeness(ref, cloud.points, 5 * gsd)
    assert comp > 0.8, comp


@pytest.mark.parametrize("change", [{"mode": "fast"}, {"downscale": 0}, {"depth_margin": -1}])
def test_bad_dense_options_are_refused(change):
    from reconstruction.errors import ReconstructionError
    with pytest.raises(ReconstructionError):
        DenseOptions(**change)
