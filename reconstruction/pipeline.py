"""One simulated survey: render (or take) the photos, rebuild the site with COLMAP, align the
cloud to the truth and measure accuracy and completeness (the paper's §2.2). Writes the
plan's folder: photos, COLMAP work, maps, Rerun recording and metrics.json."""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from mission.errors import InputFileError
from mission.files.atomic import write_bytes_atomic, write_json_atomic
from mission.site import SiteBundle
from reconstruction import evaluate as ev
from reconstruction.maps import completeness_png, error_png, rerun_recording
from reconstruction.options import SimOptions
from reconstruction.photos import SimPose, render_photos
from reconstruction.render import Intrinsics
from reconstruction.truth import Truth, rendered_gsd_m

PAIR_SAMPLE_POINTS = 20_000  # surface points that decide which footprints overlap
TOLERANCE_GSD = 5.0  # default completeness radius, in rendered GSDs
OUTLIER_GSD = 50.0  # errors beyond this many rendered GSDs are outliers ...
OUTLIER_MIN_M = 0.5  # ... but never below half a metre



def simulate_poses(bundle: SiteBundle, truth: Truth, ref: ev.Reference, poses: list[SimPose],
                   intr: Intrinsics, out_dir: Path, options: SimOptions, label: str,
                   stage: Callable[[str, int, int], None] = lambda s, k, n: None,
                   photo_dir: Path | None = None) -> dict:
    """Render (unless ``photo_dir`` holds the photos), reconstruct, align, evaluate."""
    from reconstruction.colmap import footprint_pairs, reconstruct
    from reconstruction.errors import MappingError
    out_dir.mkdir(parents=True, exist_ok=True)
    timings = {}
    cpu = _CpuClock()  # CPU seconds per stage (all threads): what a shared machine's load does not change
    t0 = time.perf_counter()
    if photo_dir is None:
        photo_dir = out_dir / "photos"
        names = render_photos(bundle.site.camera, truth, poses, intr, photo_dir, options,
                              lambda k, n: stage("rendering", k, n))
    else:
        names = [p.name for p in poses]
        missing = [n for n in names if not (photo_dir / n).is_file()]
        if missing:
            raise InputFileError(f"{photo_dir}: photos missing: {', '.join(missing[:5])}")
    timings["render_s"] = time.perf_counter() - t0
    cpu.lap("render_s")
    sample = ref.points[ref.in_roi][:: max(1, int(ref.in_roi.sum() // PAIR_SAMPLE_POINTS))]
    C = np.array([p.centre_enu_m for p in poses])
    R = np.array([p.R for p in poses])
    pairs = footprint_pairs(names, intr, C, R, sample, max_partners=options.max_partners)
    known = {p.name: (p.R, p.centre_enu_m) for p in poses} if options.fast else None
    metrics = {"plan": label, "n_images": len(poses), "mode": "fast" if options.fast
               else "incremental", "image_pairs": len(pairs),
               "image_size_px": [intr.width_px, intr.height_px],
               "rendered_gsd_m": rendered_gsd_m(bundle, intr),
               "truth_resolution_m": truth.resolution_m,
               "cloud": "sparse (COLMAP)" + "".join(
                   f" + dense ({ENGINE_TITLES[e]})" for e in _engines(options))}
    try:
        model = reconstruct(photo_dir, names, intr, out_dir / "work", pairs, known,
                            options.threads, options.max_features,
                            stage=lambda s: stage(s, 0, 0))
    except MappingError as exc:
        metrics.update({"registered_images": 0, "n_points": 0, "error": str(exc),
                        "timings_s": timings})
        write_json_atomic(out_dir / "metrics.json", clean_json(metrics))
        return metrics
    timings.update(model.timings_s)
    cpu.lap("sparse_s")
    t0 = time.perf_counter()
    stage("evaluation", 0, 0)
    reg = [p for p in poses if p.name in model.centres]
    metrics["registered_images"] = len(reg)
    if options.fast:
        align = ev.Similarity.identity()
    elif len(reg) >= 3:
        align = ev.umeyama(np.array([model.centres[p.name] for p in reg]),
                           np.array([p.tag_enu_m for p in reg]))
    else:
        align = None
    if align is None or len(model.points) == 0:
        metrics.update({"n_points": int(len(model.points)), "mean_error_m": None,
                        "completeness": 0.0, "completeness_steep": 0.0, "timings_s": timings})
        write_json_atomic(out_dir / "metrics.json", clean_json(metrics))
        return metrics
    pts0 = align.apply(model.points)
    fine = ev.icp(truth, pts0)
    pts = fine.apply(pts0)
    icp_shift = float(np.linalg.norm(np.mean(pts - pts0, axis=0)))
    icp_rot = float(np.degrees(np.arccos(np.clip((np.trace(fine.R) - 1) / 2, -1, 1))))
    full = align.then(fine)
    gsd = metrics["rendered_gsd_m"]
    tol = options.tolerance_m if options.tolerance_m is not None else TOLERANCE_GSD * gsd
    acc, dist, done = evaluate_cloud(truth, ref, pts, gsd, tol)
    comp = acc["completeness"]
    cam_err = np.linalg.norm(full.apply(np.array([model.centres[p.name] for p in reg]))
                             - np.array([p.centre_enu_m for p in reg]), axis=1)
    timings["evaluation_s"] = time.perf_counter() - t0
    cpu.lap("evaluation_s")
    metrics.update({
        "n_points": int(len(pts)), **acc, "completeness_tolerance_m": tol,
        "alignment": {"scale": full.scale, "translation_m": full.t.tolist(),
                      "icp_shift_m": icp_shift, "icp_rotation_deg": icp_rot},
        "camera_centre_error_m": {"median": float(np.median(cam_err)),
                                  "max": float(np.max(cam_err))},
        "mean_reprojection_error_px": float(np.mean(model.error_px)) if len(model.error_px)
        else None,
        "timings_s": {**timings, "total_s": float(sum(timings.values()))}})
    _dense_steps(metrics, timings, cpu, out_dir, model, photo_dir, [p.name for p in reg],
                 intr, full, truth, ref, gsd, tol, options, stage)
    metrics["cpu_s"] = {**cpu.laps, "total_s": float(sum(cpu.laps.values()))}
    stage("maps", 0, 0)
    write_bytes_atomic(out_dir / "error.png", error_png(truth, pts, dist, label, gsd))
    write_bytes_atomic(out_dir / "completeness.png",
                       completeness_png(truth, ref, done, label, comp, tol))
    rerun_recording(out_dir / "sim.rrd", truth, ref, done, pts, dist, C, R, intr, label)
    np.save(out_dir / "cloud_aligned.npy", pts.astype(np.float32))
    write_json_atomic(out_dir / "metrics.json", clean_json(metrics))
    return metrics


def _dense_steps(metrics: dict, timings: dict, cpu: "_CpuClock", out_dir: Path, model,
                 photo_dir: Path, names: list[str], intr: Intrinsics, align, truth: Truth,
                 ref: ev.Reference, gsd: float, tol: float, options: SimOptions,
                 stage: Callable[[str, int, int], None]) -> None:
    """Each dense judge of ``options`` on the sparse model, its metrics added."""
    for engine in _engines(options):
        stage("dense" if engine == "sgbm" else f"dense ({ENGINE_TITLES[engine]})", 0, 0)
        if engine == "sgbm":
            _dense_into(metrics, timings, cpu, out_dir, model, photo_dir, names, intr, align,
                        truth, ref, gsd, tol)
        else:
            _openmvs_into(metrics, timings, cpu, out_dir, photo_dir, align, truth, ref, gsd,
                          tol, options.threads)


def _dense_into(metrics: dict, timings: dict, cpu: "_CpuClock", out_dir: Path, model,
                photo_dir: Path, names: list[str], intr: Intrinsics, align, truth: Truth,
                ref: ev.Reference, gsd: float, tol: float) -> None:
    """The dense step, its metrics, wall and CPU seconds added; its cloud saved."""
    t0 = time.perf_counter()
    dense_pts, dense_metrics = dense_step(model, photo_dir, names, intr, align, truth, ref,
                                          gsd, tol)
    timings["dense_s"] = time.perf_counter() - t0
    cpu.lap("dense_s")
    metrics.update(dense_metrics)
    metrics["timings_s"] = {**timings, "total_s": float(sum(timings.values()))}
    np.save(out_dir / "cloud_dense_aligned.npy", dense_pts.astype(np.float32))


ENGINE_TITLES = {"sgbm": "OpenCV SGBM", "openmvs": "OpenMVS PatchMatch"}


def _engines(options: SimOptions) -> tuple[str, ...]:
    return tuple(options.engines) if options.dense else ()


def _openmvs_into(metrics: dict, timings: dict, cpu: "_CpuClock", out_dir: Path,
                  photo_dir: Path, align, truth: Truth, ref: ev.Reference, gsd: float,
                  tol: float, threads: int) -> None:
    """OpenMVS's dense cloud of the sparse model in ``out_dir/work``, aligned with the
    sparse cloud's similarity, and its ``openmvs_*`` metrics; its cloud saved."""
    from reconstruction.openmvs import OpenMvsOptions, openmvs_cloud
    t0 = time.perf_counter()
    raw = openmvs_cloud(out_dir / "work" / "sparse", photo_dir, out_dir / "work" / "openmvs",
                        OpenMvsOptions(threads=threads))
    pts = align.apply(raw) if len(raw) else np.zeros((0, 3))
    if len(pts):
        m, _, _ = evaluate_cloud(truth, ref, pts, gsd, tol)
        metrics.update({"openmvs_points": int(len(pts)), "openmvs_points_roi": m["n_points_roi"],
                        "openmvs_mean_error_m": m["mean_error_m"],
                        "openmvs_std_error_m": m["std_error_m"],
                        "openmvs_p95_error_m": m["p95_error_m"],
                        "openmvs_completeness": m["completeness"],
                        "openmvs_completeness_steep": m["completeness_steep"]})
    else:
        metrics.update({"openmvs_points": 0, "openmvs_mean_error_m": None,
                        "openmvs_completeness": 0.0, "openmvs_completeness_steep": 0.0})
    timings["openmvs_s"] = time.perf_counter() - t0
    cpu.lap("openmvs_s")
    metrics["timings_s"] = {**timings, "total_s": float(sum(timings.values()))}
    np.save(out_dir / "cloud_openmvs_aligned.npy", pts.astype(np.float32))


class _CpuClock:
    """Process CPU seconds between laps (``laps``: name -> seconds)."""

    def __init__(self) -> None:
        self.t = time.process_time()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.process_time()
        self.laps[name] = self.laps.get(name, 0.0) + now - self.t
        self.t = now


def evaluate_cloud(truth: Truth, ref: ev.Reference, pts: np.ndarray, gsd: float,
                   tol: float) -> tuple[dict, np.ndarray, np.ndarray]:
    """Accuracy over the ROI and completeness of an aligned cloud ``pts`` (k, 3): the
    metrics, each point's signed distance to the truth and the reference points reached."""
    from planner.geometry import points_in_polygon
    dist = ev.surface_distance(truth, pts)
    in_roi = points_in_polygon(pts[:, :2], truth.roi_enu_m)  # the survey area, as the paper
    acc = ev.accuracy(dist[in_roi], outlier_m=max(OUTLIER_GSD * gsd, OUTLIER_MIN_M))
    comp, comp_steep, done = ev.completeness(ref, pts, tol)
    return ({**acc, "n_points_roi": int(in_roi.sum()), "completeness": comp,
             "completeness_steep": comp_steep}, dist, done)


def dense_step(model, photo_dir: Path, names: list[str], intr: Intrinsics, align,
               truth: Truth, ref: ev.Reference, gsd: float, tol: float,
               options=None) -> tuple[np.ndarray, dict]:
    """The dense cloud of the registered photos at the sparse model's poses, aligned to the
    truth with the sparse cloud's similarity, and its ``dense_*`` metrics."""
    from PIL import Image

    from reconstruction.dense import DenseOptions, camera_matrix, dense_cloud
    empty = {"dense_points": 0, "dense_mean_error_m": None, "dense_p95_error_m": None,
             "dense_completeness": 0.0, "dense_completeness_steep": 0.0}
    names = [n for n in names if n in model.rotations]
    if len(names) < 3 or len(model.points) == 0:
        return np.zeros((0, 3)), empty
    images = [np.asarray(Image.open(photo_dir / n).convert("L")) for n in names]
    K = camera_matrix(intr.focal_px, intr.cx_px, intr.cy_px)
    cloud = dense_cloud(images, K, np.array([model.rotations[n] for n in names]),
                        np.array([model.centres[n] for n in names]), model.points,
                        options or DenseOptions())
    if len(cloud.points) == 0:
        return np.zeros((0, 3)), {**empty, "dense_pairs": cloud.n_pairs}
    pts = align.apply(cloud.points)
    m, _, _ = evaluate_cloud(truth, ref, pts, gsd, tol)
    return pts, {"dense_points": int(len(pts)), "dense_points_roi": m["n_points_roi"],
                 "dense_pairs": cloud.n_pairs, "dense_mean_error_m": m["mean_error_m"],
                 "dense_std_error_m": m["std_error_m"], "dense_p95_error_m": m["p95_error_m"],
                 "dense_completeness": m["completeness"],
                 "dense_completeness_steep": m["completeness_steep"]}


def clean_json(d):
    """JSON-safe: NaN -> None, numpy -> Python, floats rounded."""
    if isinstance(d, dict):
        return {k: clean_json(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [clean_json(v) for v in d]
    if isinstance(d, (float, np.floating)):
        return None if not math.isfinite(d) else round(float(d), 6)
    if isinstance(d, np.integer):
        return int(d)
    return d

