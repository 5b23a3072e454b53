"""Reconstruction simulation on a tiny scene: render, COLMAP, align, evaluate."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from hypothesis import given, settings, strategies as st

from reconstruction import evaluate as ev
from reconstruction.render import intrinsics_for, render, rotation_cam_from_world
from tests.helpers import CAM, REPO, ring_views, small_demo, tiny_truth

pytest.importorskip("pycolmap")


def test_render_is_deterministic_and_sees_the_terrain():
    truth = tiny_truth()
    intr = intrinsics_for(CAM, 0.05)
    v = ring_views(2)
    R = rotation_cam_from_world(v[:, 3], v[:, 4])
    a = render(truth, intr, v[:, :3], R, seed=3)
    b = render(truth, intr, v[:, :3], R, seed=3)
    assert a.shape == (2, intr.height_px, intr.width_px) and np.array_equal(a, b)
    assert a.std() > 10  # textured, not a flat sky


def test_rotation_matches_the_planner_camera_axes():
    from planner.camera import camera_axes
    az, el = 37.0, -55.0
    R = rotation_cam_from_world(az, el)[0]
    f, r, u = camera_axes(np.radians(az), np.radians(el))
    assert np.allclose(R[2], f) and np.allclose(R[0], r) and np.allclose(R[1], -u)


def test_alignment_recovers_a_known_similarity():
    truth = tiny_truth()
    ref = ev.reference_surface(truth)
    pts = ref.points[ref.in_roi][::5]
    cams = ring_views()[:, :3]
    th = np.radians(3.0)
    Rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    known = ev.Similarity(1.02, Rz, np.array([5.0, -3.0, 2.0]))
    # a model in its own frame: the inverse of the known similarity applied to the truth
    inv_R = Rz.T
    to_model = ev.Similarity(1 / 1.02, inv_R, -inv_R @ known.t / 1.02)
    model_pts, model_cams = to_model.apply(pts), to_model.apply(cams)
    # GPS tags carry 5 cm of error: ICP must take out what the centres leave
    tags = cams + np.random.default_rng(0).normal(0, 0.05, cams.shape)
    coarse = ev.umeyama(model_cams, tags)
    aligned = coarse.apply(model_pts)
    fine = ev.icp(truth, aligned)
    err_before = np.abs(ev.surface_distance(truth, aligned)).mean()
    err_after = np.abs(ev.surface_distance(truth, fine.apply(aligned))).mean()
    assert err_after < 0.005 < err_before
    assert coarse.scale == pytest.approx(1.02, abs=0.01)


def test_icp_removes_a_pure_offset():
    truth = tiny_truth()
    ref = ev.reference_surface(truth)
    pts = ref.points[ref.in_roi][::3] + [0.0, 0.0, 0.3]
    fine = ev.icp(truth, pts)
    assert fine.t[2] == pytest.approx(-0.3, abs=0.01)


def test_a_missing_strip_lowers_completeness():
    truth = tiny_truth()
    ref = ev.reference_surface(truth)
    pts = ref.points[ref.in_roi]
    full, _, _ = ev.completeness(ref, pts, 0.15)
    holed = pts[~((pts[:, 0] > -1.0) & (pts[:, 0] < 2.0))]
    part, _, done = ev.completeness(ref, holed, 0.15)
    assert full == pytest.approx(1.0, abs=1e-6)
    assert part == pytest.approx(1.0 - 3.0 / 12.0, abs=0.03)
    strip = ref.in_roi & (np.abs(ref.points[:, 0] - 0.5) < 1.2)
    assert not done[strip].any()


def test_accuracy_fits_the_unsigned_distances():
    d = np.random.default_rng(1).normal(0, 0.02, 20000)
    a = ev.accuracy(np.append(d, 5.0), outlier_m=1.0)
    assert a["n_outliers"] == 1
    assert a["mean_error_m"] == pytest.approx(0.02 * np.sqrt(2 / np.pi), rel=0.05)
    assert a["p95_error_m"] == pytest.approx(0.02 * 1.96, rel=0.05)


def test_tiny_scene_registers_with_error_a_fraction_of_the_gsd(tmp_path):
    """Eight convergent photos rendered, matched and mapped by COLMAP (incremental)."""
    from PIL import Image

    from reconstruction.colmap import footprint_pairs, reconstruct
    truth = tiny_truth()
    ref = ev.reference_surface(truth)
    intr = intrinsics_for(CAM, 0.12)
    v = ring_views()
    R = rotation_cam_from_world(v[:, 3], v[:, 4])
    imgs = render(truth, intr, v[:, :3], R, seed=1)
    names = []
    for k, im in enumerate(imgs):
        names.append(f"IMG_{k:04d}.jpg")
        Image.fromarray(im).save(tmp_path / names[-1], quality=95)
    pairs = footprint_pairs(names, intr, v[:, :3], R, ref.points[ref.in_roi][::10])
    model = reconstruct(tmp_path, names, intr, tmp_path / "work", pairs)
    assert len(model.centres) >= 7 and len(model.points) > 500
    reg = [k for k, n in enumerate(names) if n in model.centres]
    align = ev.umeyama(np.array([model.centres[names[k]] for k in reg]), v[reg, :3])
    pts = align.apply(model.points)
    pts = ev.icp(truth, pts).apply(pts)
    dist = ev.surface_distance(truth, pts)
    gsd = np.linalg.norm(v[0, :3] - [0, 0, 103]) / intr.focal_px
    acc = ev.accuracy(dist, outlier_m=0.5)
    # sparse SIFT points triangulated at ~0.45 px reprojection error (measured)
    assert np.median(np.abs(dist)) < 0.6 * gsd, (acc, gsd)
    assert acc["mean_error_m"] < 0.9 * gsd, (acc, gsd)
    assert (tmp_path / "work" / "sparse.ply").is_file()


def tiny_site(tmp_path):
    doc = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    doc["terrain"]["synthetic"]["size_m"] = 50
    doc["survey"]["agl_m"] = [15, 60]
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_simulate_cli_writes_metrics_and_table(tmp_path):
    from mission.files.planfile import images_to_json
    from mission.site import load_site
    site = tiny_site(tmp_path)
    bundle = load_site(site)
    ground = float(bundle.site.terrain.height_at(0.0, 0.0))
    v = ring_views(6, radius_m=12.0, height_m=ground + 28.0, elevation_deg=-65.0)
    out = tmp_path / "out"
    out.mkdir()
    (out / "plan.json").write_text(json.dumps(
        {"plans": {"grid": {"images": images_to_json(v, bundle.frame)}}}))
    r = subprocess.run([sys.executable, "-m", "flyplan", "simulate", str(site), "--out",
                        str(out), "--plans", "grid", "--fast", "--scale", "0.1", "--json"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "sim" / "grid" / "metrics.json").read_text())
    for key in ("registered_images", "n_points", "mean_error_m", "std_error_m", "p95_error_m",
                "completeness", "completeness_steep", "timings_s"):
        assert key in m
    assert m["registered_images"] == 6 and m["n_points"] > 100
    assert m["mean_error_m"] < 2 * m["rendered_gsd_m"]
    assert 0 < m["completeness"] <= 1
    # The dense step (on by default): many more points, as accurate, more complete.
    for key in ("dense_points", "dense_mean_error_m", "dense_p95_error_m",
                "dense_completeness", "dense_completeness_steep"):
        assert key in m, key
    assert m["dense_points"] > 10 * m["n_points"]
    assert m["dense_mean_error_m"] < 2 * m["rendered_gsd_m"]
    assert m["dense_completeness"] > m["completeness"], m
    assert (out / "sim" / "grid" / "cloud_dense_aligned.npy").is_file()
    # CPU seconds per stage (the machine's load changes the wall time, not these).
    cpu = m["cpu_s"]
    assert set(cpu) == {"render_s", "sparse_s", "evaluation_s", "dense_s", "total_s"}
    assert all(v >= 0 for v in cpu.values()) and cpu["sparse_s"] > 0 and cpu["dense_s"] > 0
    for f in ("error.png", "completeness.png", "sim.rrd", "work/sparse.ply"):
        assert (out / "sim" / "grid" / f).is_file(), f
    md = (out / "sim" / "report.md").read_text()
    assert "| grid | 6 (6) |" in md and "| grid (dense) | 6 (6) |" in md
    # the photos carry their pose as a drone's do: the post-flight reader reads them back
    from mission.logs import read_source
    log = read_source(out / "sim" / "grid" / "photos")
    assert len(log.poses) == 6 and "gimbal" in log.poses[0].source
    assert log.poses[0].elevation_deg == pytest.approx(-65.0, abs=0.01)


def test_bad_plan_name_is_one_line(tmp_path):
    r = subprocess.run([sys.executable, "-m", "flyplan", "simulate", str(tiny_site(tmp_path)),
                        "--out", str(tmp_path / "o"), "--plans", "grid,spiral"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "spiral" in r.stderr and r.stderr.count("\n") == 1


@pytest.mark.slow  # flies the demo in the built-in SITL first
def test_sitl_flight_renders_photos_that_the_post_flight_tools_read(tmp_path):
    """The loop closed: the built-in SITL's camera makes the photos; rescore reads them
    like a drone's and simulate --flight rebuilds the site from them (sparse: the dense
    step has its own tests and would double this one's time)."""
    from flyplan.actions.fly import run_flight
    site = small_demo(tmp_path)
    out = tmp_path / "out"
    result = run_flight(str(site), str(out), speedup=40.0, rerun_mode="off",
                        render_photos=True)
    photos = sorted((out / "flight" / "photos").glob("*.jpg"))
    assert len(photos) == result["photos_taken"] > 0
    r = subprocess.run([sys.executable, "-m", "flyplan", "rescore", str(out / "flight" / "photos"),
                        "--site", str(site), "--plan", str(out / "plan.json"), "--json",
                        "--out", str(tmp_path / "rs")], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["executed"]["functional_coverage"] == pytest.approx(
        result["executed"]["functional_coverage"], abs=0.005)
    r = subprocess.run([sys.executable, "-m", "flyplan", "simulate", str(site), "--out",
                        str(out), "--flight", str(out / "flight"), "--fast", "--no-dense"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "sim" / "flight" / "metrics.json").read_text())
    assert m["registered_images"] == len(photos) and m["n_points"] > 1000
    assert m["mean_error_m"] < 2 * m["rendered_gsd_m"]


@settings(max_examples=40, deadline=None)
@given(st.floats(0.2, 50.0), st.floats(-180, 180), st.floats(-30, 30), st.floats(-30, 30),
       st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3), st.integers(0, 2**31 - 1))
def test_umeyama_recovers_any_similarity(scale, yaw, pitch, roll, t, seed):
    from scipy.spatial.transform import Rotation
    R = Rotation.from_euler("zyx", [yaw, pitch, roll], degrees=True).as_matrix()
    src = np.random.default_rng(seed).uniform(-50, 50, (12, 3))
    dst = scale * src @ R.T + np.array(t)
    s = ev.umeyama(src, dst)
    assert s.scale == pytest.approx(scale, rel=1e-9)
    assert np.allclose(s.R, R, atol=1e-9) and np.allclose(s.apply(src), dst, atol=1e-6)


def test_an_orthophoto_gives_the_albedo(tmp_path):
    """terrain.ortho: a GeoTIFF dark in the west and bright in the east shows in a photo."""
    import rasterio
    from rasterio.transform import from_origin

    from reconstruction.options import SimOptions
    from reconstruction.truth import make_truth
    from mission.site import load_site
    site = tiny_site(tmp_path)
    bundle = load_site(site)
    ox, oy = bundle.frame.origin_e_m, bundle.frame.origin_n_m
    img = np.full((200, 200), 40, np.uint8)
    img[:, 100:] = 220
    with rasterio.open(tmp_path / "ortho.tif", "w", driver="GTiff", width=200, height=200,
                       count=1, dtype="uint8", crs=bundle.frame.crs_wkt,
                       transform=from_origin(ox - 50, oy + 50, 0.5, 0.5)) as ds:
        ds.write(img, 1)
    doc = yaml.safe_load(site.read_text())
    doc["terrain"]["ortho"] = str(tmp_path / "ortho.tif")
    site.write_text(yaml.safe_dump(doc))
    bundle = load_site(site)
    intr = intrinsics_for(bundle.site.camera, 0.05)
    truth = make_truth(bundle, SimOptions(), intr)
    assert truth.ortho is not None and truth.ortho.min() < 0.3 < 0.7 < truth.ortho.max()
    ground = float(bundle.site.terrain.height_at(0.0, 0.0))
    v = np.array([[0.0, 0.0, ground + 25.0, 0.0, -90.0]])
    photo = render(truth, intr, v[:, :3], rotation_cam_from_world(v[:, 3], v[:, 4]),
                   noise_dn=0)[0].astype(float)
    w = photo.shape[1]
    assert photo[:, : w // 3].mean() < 0.5 * photo[:, -w // 3:].mean()


def test_pairs_capped_to_the_most_overlapping_partners():
    """A strip of nadir photos: every overlapping pair without a cap; with one of 2, each
    photo keeps its two nearest (most overlapping) and no pair is farther than 2 apart
    unless a photo at the strip's end needs it."""
    from reconstruction.colmap import footprint_pairs
    truth = tiny_truth()
    ref = ev.reference_surface(truth)
    intr = intrinsics_for(CAM, 0.05)
    n = 7
    centres = np.column_stack([np.linspace(-6.0, 6.0, n), np.zeros(n), np.full(n, 118.0)])
    R = rotation_cam_from_world(np.zeros(n), np.full(n, -90.0))
    names = [f"P{k}" for k in range(n)]
    pts = ref.points[::5]  # the whole 40 m mound: overlaps fall off with the distance
    every = footprint_pairs(names, intr, centres, R, pts)
    assert len(every) == n * (n - 1) // 2  # 2 m apart under a ~20 m footprint: all overlap
    capped = footprint_pairs(names, intr, centres, R, pts, max_partners=2)
    gaps = sorted(abs(int(a[1:]) - int(b[1:])) for a, b in capped)
    assert set(capped) <= set(every) and max(gaps) == 2
    for k in range(n):
        partners = {int(b[1:]) for a, b in capped if a == names[k]} | \
            {int(a[1:]) for a, b in capped if b == names[k]}
        assert {j for j in (k - 1, k + 1) if 0 <= j < n} <= partners
