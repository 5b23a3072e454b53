"""The two dense judges on the same geometry: a steep face seen by a converging oblique
triple and by a nadir triple must be rebuilt by OpenCV SGBM (reconstruction.dense) and by
OpenMVS PatchMatch (reconstruction.openmvs, the real program of ../shared/tools/openmvs)
alike, from the same COLMAP model of the same rendered photos."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from planner.synthetic import fractal_noise
from reconstruction import evaluate as ev
from reconstruction.colmap import reconstruct
from reconstruction.dense import camera_matrix, dense_cloud
from reconstruction.render import intrinsics_for, render, rotation_cam_from_world
from reconstruction.truth import Truth, add_detail
from tests.helpers import CAM

pytest.importorskip("cv2")


def _face_truth() -> Truth:
    """40 m x 40 m at 0.2 m: a 6 m step rising east over 3 m (a 63 degree face) through
    the middle of a 12 m ROI, on rough ground."""
    res, n = 0.2, 201
    x = (np.arange(n) - n // 2) * res
    gx, _ = np.meshgrid(x, x)
    h = 100.0 + 6.0 * np.clip((gx + 1.5) / 3.0, 0.0, 1.0) \
        + 0.2 * fractal_noise((n, n), res, np.random.default_rng(4), beta=3.0)
    h = add_detail(h, res, 0.02, 4)
    roi = np.array([[-6.0, -6.0], [6.0, -6.0], [6.0, 6.0], [-6.0, 6.0]])
    return Truth(h, float(x[0]), float(x[0]), res, roi, texture_seed=4)


VIEWS = {  # east, north, up, azimuth, elevation
    "nadir": np.array([[-4.0, 0.0, 140.0, 0.0, -90.0], [0.0, 0.0, 140.0, 0.0, -90.0],
                       [4.0, 0.0, 140.0, 0.0, -90.0], [0.0, 4.0, 140.0, 0.0, -90.0]]),
    # from the west, looking east and down at the face, converging on it
    "oblique": np.array([[-24.0, -7.0, 118.0, 74.0, -35.0], [-25.0, 0.0, 118.0, 90.0, -35.0],
                         [-24.0, 7.0, 118.0, 106.0, -35.0], [-20.0, 0.0, 124.0, 90.0, -50.0]]),
}


def _photos(truth, views, folder):
    intr = intrinsics_for(CAM, 0.1)
    R = rotation_cam_from_world(views[:, 3], views[:, 4])
    imgs = render(truth, intr, views[:, :3], R, seed=3)
    folder.mkdir(parents=True)
    names = []
    for k, img in enumerate(imgs):
        names.append(f"p{k}.png")
        Image.fromarray(img).save(folder / names[-1])
    return intr, R, names


def _tolerance(intr) -> float:
    """Five GSDs at the nadir photos' 40 m (the simulation's completeness radius)."""
    return 5 * 40.0 / intr.focal_px


def test_the_face_needs_points_on_it():
    """The control: the ground's points without the face's do not pass the check."""
    truth = _face_truth()
    ref = ev.reference_surface(truth)
    flat = ref.points[ref.in_roi & ~ref.steep]
    _, steep = _steep_completeness(truth, ref, flat, _tolerance(intrinsics_for(CAM, 0.1)))
    assert steep < 0.5


def _steep_completeness(truth, ref, pts, tol):
    comp, steep, _ = ev.completeness(ref, pts, tol)
    return comp, steep


@pytest.fixture(scope="module", params=sorted(VIEWS))
def model(request, tmp_path_factory):
    truth = _face_truth()
    views = VIEWS[request.param]
    work = tmp_path_factory.mktemp(request.param)
    intr, R, names = _photos(truth, views, work / "photos")
    known = {n: (R[k], views[k, :3]) for k, n in enumerate(names)}
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    m = reconstruct(work / "photos", names, intr, work / "colmap", pairs, known, 2, 4096)
    ref = ev.reference_surface(truth)
    assert ref.steep[ref.in_roi].sum() > 50  # the face is in the ROI
    return request.param, truth, ref, intr, R, views, names, m, work


def test_sgbm_rebuilds_the_face(model):
    kind, truth, ref, intr, R, views, names, m, work = model
    imgs = [np.asarray(Image.open(work / "photos" / n).convert("L")) for n in names]
    K = camera_matrix(intr.focal_px, intr.cx_px, intr.cy_px)
    cloud = dense_cloud(imgs, K, R, views[:, :3], m.points)
    tol = _tolerance(intr)
    comp, steep = _steep_completeness(truth, ref, cloud.points, tol)
    assert steep > 0.5, (kind, comp, steep)


def test_openmvs_rebuilds_the_face(model):
    from reconstruction.openmvs import OpenMvsOptions, available, openmvs_cloud
    why = available()
    if why:
        pytest.skip(why)
    kind, truth, ref, intr, R, views, names, m, work = model
    pts = openmvs_cloud(work / "colmap" / "sparse", work / "photos", work / "openmvs",
                        OpenMvsOptions(min_resolution=320))
    assert len(pts) > 1000
    err = np.abs(ev.surface_distance(truth, pts))
    tol = _tolerance(intr)
    assert np.median(err) < tol
    comp, steep = _steep_completeness(truth, ref, pts, tol)
    assert steep > 0.5, (kind, comp, steep)
