"""``fly-plan simulate``: render every photo of a plan or a flight, rebuild the site with
COLMAP, and measure accuracy and completeness against the truth (the paper's §2.2).

Per plan, into ``DIR/sim/<plan>/``: ``photos/`` (JPEG with GPS EXIF and DJI-style XMP
gimbal/flight angles, readable by ``fly-plan rescore``), ``work/`` (COLMAP database,
sparse model, ``sparse.ply``), ``error.png`` (Fig. 13), ``completeness.png``, ``sim.rrd``
and ``metrics.json``; ``DIR/sim/report.md`` holds the paper's Table 11 for this site
beside the paper's own numbers.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Callable

from flyplan.actions.plan import is_plan_kind, known_plan_kinds
from flyplan.actions.score import plan_name
from mission.errors import ConfigError
from mission.files.atomic import write_json_atomic, write_text_atomic
from mission.files.planfile import read_plans
from mission.site import SiteBundle, load_site
from reconstruction import evaluate as ev
from reconstruction.options import SimOptions
from reconstruction.photos import SimPose, flight_poses, plan_poses
from reconstruction.pipeline import clean_json, simulate_poses
from reconstruction.render import intrinsics_for
from reconstruction.truth import make_truth



PAPER_TABLE11 = {
    "case1": {"grid": (3.2, 3.6, 9.5, 100, 93.67), "noisy_grid": (1.8, 1.8, 5.3, 100, 93.25),
              "arc": (2.1, 3.8, 6.6, 100, 97.72), "optimized": (1.6, 1.7, 4.8, 100, 99.91)},
    "case2": {"grid": (10.8, 11.1, 33.3, 100, 87.94),
              "noisy_grid": (9.20, 8.90, 25.2, 100, 87.10),
              "arc": (11.1, 20.0, 39.2, 68, 87.64), "optimized": (8.30, 9.00, 24.6, 100, 88.02)},
}


def _case_key(bundle: SiteBundle) -> str | None:
    name = bundle.site.name.lower()
    return "case1" if "case1" in name else "case2" if "case2" in name else None


def _jobs(bundle: SiteBundle, out: Path, plans: list[str] | None, flight_dir: Path | None,
          options: SimOptions, stage) -> list[tuple[str, list[SimPose], Path | None]]:
    """(label, poses, folder of photos already rendered or None) for each survey."""
    if flight_dir is not None:
        fd = Path(flight_dir)
        poses = flight_poses(bundle, fd)
        photos = fd / "photos"
        return [("flight", poses, photos if photos.is_dir() and all(
            (photos / p.name).is_file() for p in poses) else None)]
    plan_path = out / "plan.json"
    if not plan_path.is_file():
        from flyplan.actions.plan import plan_site
        stage("plan", "planning", 0, 0)
        plan_site(bundle, out)
    all_plans = read_plans(plan_path, bundle.frame)
    jobs = []
    for name in plans or list(all_plans):
        if name not in all_plans:
            raise ConfigError(f"--plans {name}: {plan_path} has {', '.join(all_plans)}")
        jobs.append((name, plan_poses(bundle, all_plans[name], options), None))
    return jobs


def simulate_site(bundle: SiteBundle, out_dir: str | Path, plans: list[str] | None = None,
                  flight_dir: str | Path | None = None, options: SimOptions = SimOptions(),
                  stage: Callable[[str, str, int, int], None] = lambda p, s, k, n: None
                  ) -> dict:
    """Simulate each plan of ``out_dir/plan.json`` (planned first when absent) or the
    executed poses of ``flight_dir``; writes ``out_dir/sim/...``; returns the report."""
    out = Path(out_dir)
    intr = intrinsics_for(bundle.site.camera, options.scale)
    jobs = _jobs(bundle, out, plans, flight_dir, options, stage)
    stage("truth", "ground truth", 0, 0)
    t0 = time.perf_counter()
    truth = make_truth(bundle, options, intr)
    ref = ev.reference_surface(truth)
    truth_s = time.perf_counter() - t0
    results = {}
    for name, poses, photo_dir in jobs:
        results[name] = simulate_poses(bundle, truth, ref, poses, intr, out / "sim" / name,
                                       options, name, lambda s, k, n, nm=name: stage(nm, s, k, n),
                                       photo_dir)
    _add_flight_times(out, results)
    report = {"site": bundle.site.name, "truth_s": round(truth_s, 3),
              "options": {k: v for k, v in options.__dict__.items()}, "plans": results}
    write_text_atomic(out / "sim" / "report.md", table11_markdown(bundle, report))
    write_json_atomic(out / "sim" / "report.json", clean_json(report))
    return report


def _add_flight_times(out: Path, results: dict) -> None:
    """Each plan's mission flight time and predicted dense completeness from the plan's
    report.json beside plan.json (``fly-plan plan``), so that Table 11 shows what each
    model costs in the air; nothing when there is none (a flight, another tool's plan)."""
    path = out / "report.json"
    try:
        plans = json.loads(path.read_text()).get("plans", {}) if path.is_file() else {}
    except (OSError, ValueError, AttributeError):
        return
    for name, m in results.items():
        p = plans.get(name) if isinstance(plans, dict) else None
        mission = p.get("mission") if isinstance(p, dict) else None
        if isinstance(mission, dict) and isinstance(mission.get("flight_time_s"), (int, float)):
            m["flight_time_s"] = float(mission["flight_time_s"])
        if isinstance(p, dict) and isinstance(p.get("stereo_completeness"), (int, float)):
            m["predicted_dense_completeness"] = float(p["stereo_completeness"])


def _dense_text(opts: dict) -> str:
    engines = list(opts.get("engines") or ["sgbm"]) if opts.get("dense") else []
    texts = {"sgbm": "OpenCV SGBM, fused over >= 3 photos",
             "openmvs": "OpenMVS PatchMatch at half size, fused over >= 3 views: rows (OpenMVS)"}
    return "".join(f" and dense cloud ({texts[e]})" for e in engines)


def _cloud_row(label: str, m: dict, prefix: str, points_key: str, tail: str) -> str:
    """One Table 11 row of a cloud: the metrics ``prefix``+mean_error_m, ... of ``m``."""
    def cm(key):
        v = m.get(prefix + key)
        return f"{100 * v:.2f}" if v is not None else "–"
    steep = m.get(prefix + "completeness_steep")
    return (f"| {label} | {m['n_images']} ({m.get('registered_images', 0)}) | "
            f"{m.get(points_key, 0)} | {cm('mean_error_m')} | {cm('std_error_m')} | "
            f"{cm('p95_error_m')} | {100 * (m.get(prefix + 'completeness') or 0):.2f} | "
            f"{'–' if steep is None else f'{100 * steep:.2f}'} | {tail} |")


def table11_markdown(bundle: SiteBundle, report: dict) -> str:
    """The paper's Table 11 for this site, beside the paper's numbers where it has them."""
    case = _case_key(bundle)
    paper = PAPER_TABLE11.get(case, {})
    opts = report["options"]
    lines = [f"# Reconstruction simulation: {report['site']}", "",
             f"Rendered at {opts['scale']} of the camera's pixels per side; COLMAP "
             f"{'triangulation from the true poses (fast)' if opts['fast'] else 'incremental mapping'}"
             f"; sparse cloud{_dense_text(opts)}. "
             f"Completeness: share of the ROI's true surface area within the tolerance of a "
             f"reconstructed point; the paper's figures are dense.",
             "", "| View plan | Images (registered) | Points | Gaussian mean error (cm) | "
             "Std (cm) | 95th pct (cm) | Completeness (%) | Steep faces (%) | Flight (min) | "
             "Predicted dense (%) | paper: mean / std / p95 (cm), completeness (%) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    dense_rows = []
    for name, m in report["plans"].items():
        p = paper.get(name)
        ptxt = f"{p[0]} / {p[1]} / {p[2]}, {p[4]}" if p else "–"
        fl = f"{m['flight_time_s'] / 60:.1f}" if m.get("flight_time_s") is not None else "–"
        pdc = m.get("predicted_dense_completeness")
        pd = f"{100 * pdc:.2f}" if pdc is not None else "–"
        tail = f"{fl} | {pd} | {ptxt}"
        lines.append(_cloud_row(name, m, "", "n_points", tail))
        if "openmvs_points" in m:
            dense_rows.append(_cloud_row(f"{name} (OpenMVS)", m, "openmvs_", "openmvs_points", tail))
        if "dense_points" in m:
            dense_rows.append(_cloud_row(f"{name} (dense)", m, "dense_", "dense_points", tail))
    lines += dense_rows
    lines += ["", "Stage timings (s):", "", "| View plan | render | features | matching | "
              "mapping | evaluation | dense | OpenMVS | total |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, m in report["plans"].items():
        t = m.get("timings_s", {})
        lines.append(f"| {name} | " + " | ".join(
            f"{t[k]:.1f}" if k in t else "–" for k in ("render_s", "features_s", "matching_s",
                                                       "mapping_s", "evaluation_s", "dense_s", "openmvs_s",
                                                       "total_s"))
            + " |")
    return "\n".join(lines) + "\n"



def simulate_command(site_file: str | Path, out_dir: str | Path, plans: str,
                     flight_dir: str | Path | None, options: SimOptions,
                     stage: Callable[[str, str, int, int], None] = lambda p, s, k, n: None
                     ) -> dict:
    """``fly-plan simulate``: ``plans`` is the comma-separated list of ``--plans`` (None:
    every plan of plan.json; unused with ``flight_dir``)."""
    names = [plan_name(p) for p in (plans or "").split(",") if p.strip()]
    bad = [p for p in names if not is_plan_kind(p)]
    if bad:
        raise ConfigError(f"--plans {plans!r}: unknown {', '.join(bad)}; use "
                          f"{', '.join(known_plan_kinds())}")
    bundle = load_site(site_file)
    return simulate_site(bundle, out_dir, None if flight_dir else names or None, flight_dir, options,
                         stage)
