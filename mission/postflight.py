"""After the flight: re-score what the drone brought home, and plan a re-fly of the gaps.

``fly-plan rescore SOURCE`` and ``fly-plan refly`` are thin shells over
:func:`rescore_source` and :func:`refly`.
"""

from __future__ import annotations

import math
from datetime import datetime
from pathlib import Path
from typing import Callable

import numpy as np

from mission.errors import ConfigError
from mission.logs import (ExecutedPose, NoPoseError, PoseLog, fill_altitudes, read_source)
from mission.record import read_captures
from mission.rescore import captures_to_views, rescore, write_rescore
from mission.site import SiteBundle


def load_poses(source: str | Path, photos: str | Path | None = None,
               clock_offset_s: float = 0.0) -> PoseLog:
    """A :class:`PoseLog` from any source, fly-plan's own ``captures.jsonl`` included."""
    source = Path(source)
    if source.is_file() and source.suffix == ".jsonl":
        poses = []
        for r in read_captures(source):
            t = datetime.fromisoformat(r["time_utc"]).timestamp() if r.get("time_utc") else None
            poses.append(ExecutedPose(t, r["lat_deg"], r["lon_deg"], r.get("alt_amsl_m"),
                                      r.get("alt_rel_m"), r["azimuth_deg"], r["elevation_deg"],
                                      r.get("roll_deg", 0.0), f"flight record {r['source']}",
                                      f"image {r['image_index']}"))
        return PoseLog(source, "flight record", tuple(poses), None,
                       () if poses else ("no capture records",))
    return read_source(source, photos, clock_offset_s)


def usable_poses(log: PoseLog, bundle: SiteBundle) -> list[ExecutedPose]:
    """The log's poses with both altitudes, or a clear error when it has none."""
    if not log.poses:
        why = "; ".join(log.notes) or "nothing found"
        raise NoPoseError(f"{log.path}: no usable camera pose ({why})")
    return fill_altitudes(list(log.poses), bundle.home_alt_amsl_m)


def _records(poses: list[ExecutedPose]) -> list[dict]:
    out = []
    for k, p in enumerate(poses):
        rec = p.to_json()
        rec["image_index"] = k
        out.append(rec)
    return out


def rescore_source(bundle: SiteBundle, log: PoseLog, planned_views: np.ndarray | None,
                   out_dir: str | Path | None = None) -> dict:
    """Re-score the poses of ``log`` (against ``planned_views`` (n, 5) when given).

    fly-plan's own record is matched to the plan in flight order, every other source by
    one-to-one nearest matching. Writes rescore.json / rescore.md / coverage.png into
    ``out_dir`` when given. The result lists the poses used under ``"poses"``.
    """
    poses = usable_poses(log, bundle)
    recs = _records(poses)
    match = "order" if log.kind == "flight record" else "nearest"
    result = rescore(bundle, planned_views, recs, match=match)
    result["poses"] = [p.to_json() for p in poses]
    result["source"] = {"path": str(log.path), "kind": log.kind, "notes": list(log.notes)}
    if out_dir is not None:
        write_rescore(bundle, result, captures_to_views(recs, bundle), Path(out_dir))
    return result


def refly(bundle: SiteBundle, log: PoseLog, out_dir: str | Path,
          planned_views: np.ndarray | None = None, n_images: int | None = None,
          progress: Callable[[int, float, float], None] | None = None) -> dict:
    """Plan a supplementary mission for what the executed photos leave unreconstructable.

    The optimiser scores each candidate together with the photos already taken, so only
    the points not yet functionally covered earn fitness; it is seeded with the planned
    photos that were not taken (when the plan is known) or the grid. The re-fly is
    ordered by the exact TSP, checked for safety and exported like any plan.
    Writes plan.json (plans ``refly`` and ``executed``), report.json, report.md,
    coverage.png (executed + re-fly) and the mission files into ``out_dir``.
    """
    from mission.exports import write_exports
    from mission.planfile import (images_to_json, write_bytes_atomic, write_json_atomic,
                                  write_text_atomic)
    from mission.planning import (_coverage_png, ga_params, make_mission, mission_summary,
                                  order_by_tour)
    from mission.rescore import match_poses
    from planner import baselines, ga

    site = bundle.site
    executed = captures_to_views(_records(usable_poses(log, bundle)), bundle)
    scorer = site.scorer()
    done = scorer.score(executed)
    missing = None
    if planned_views is not None:
        taken = {p for _, p in match_poses(executed, planned_views)}
        missing = planned_views[[k for k in range(len(planned_views)) if k not in taken]]
    if n_images is None:
        if missing is not None and len(missing):
            n_images = len(missing)
        else:
            n_grid = len(baselines.grid(site))
            n_images = math.ceil(n_grid * (1.0 - done.functional_coverage))
        n_images = max(3, n_images)
    if n_images < 1:
        raise ConfigError(f"--images {n_images}: must be >= 1")
    res = ga.optimise(site, ga_params(bundle), n_images=n_images, progress=progress,
                      min_clearance_m=bundle.config.vehicle.min_clearance_m,
                      fixed_views=executed, seed_views=missing)
    views = res.views
    tour = None
    if len(views):
        views, tour = order_by_tour(site.home_enu_m, views,
                                    bundle.config.optimizer.tsp_time_limit_s)
    combined = scorer.score(np.concatenate([executed, views]))
    mission = make_mission(bundle, views) if len(views) else None
    report = {
        "site": bundle.site.name, "source": {"path": str(log.path), "kind": log.kind},
        "executed": done.summary(),
        "refly": {**scorer.score(views).summary(), "n_images": int(len(views)),
                  "tour_length_m": round(tour.length, 3) if tour else 0.0,
                  "mission": mission_summary(mission) if mission is not None else None},
        "combined": combined.summary(),
        "planned": scorer.score(planned_views).summary() if planned_views is not None else None,
        "optimizer": {"generations": res.generations, "seconds": round(res.seconds, 3),
                      "images_requested": n_images, "images_dropped": res.n_dropped},
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    frame = bundle.frame
    write_bytes_atomic(out / "coverage.png", _coverage_png(
        bundle, np.concatenate([executed, views]), combined))
    if mission is not None and not isinstance(mission, Exception):
        roi_ll = np.stack(frame.enu2lonlat(*site.terrain.roi_enu_m.T), axis=1)
        write_exports(mission, out, f"{site.name} re-fly", roi_ll)
    lon, lat = frame.enu2lonlat(*site.home_enu_m[:2])
    write_json_atomic(out / "plan.json", {
        "site": {"name": site.name, "file": str(bundle.config.path),
                 "frame": {"crs_wkt": frame.crs_wkt, "origin_e_m": frame.origin_e_m,
                           "origin_n_m": frame.origin_n_m}},
        "home": {"lat_deg": float(lat), "lon_deg": float(lon),
                 "alt_amsl_m": bundle.home_alt_amsl_m},
        "plans": {"refly": {"images": images_to_json(views, frame)},
                  "executed": {"images": images_to_json(executed, frame)}}})
    write_text_atomic(out / "report.md", refly_markdown(report))
    write_json_atomic(out / "report.json", report)
    if isinstance(mission, Exception):
        report["refused"] = str(mission)
    return report


def refly_markdown(report: dict) -> str:
    rows = [("Executed", report["executed"]), ("Re-fly alone", report["refly"]),
            ("Executed + re-fly", report["combined"])]
    if report["planned"] is not None:
        rows.insert(0, ("Original plan", report["planned"]))
    lines = [f"# Re-fly of {report['site']}", "",
             f"Executed poses: {report['source']['path']} ({report['source']['kind']}).", "",
             "| | Images | Percent viewable | Percent reconstructable |",
             "| --- | ---: | ---: | ---: |"]
    for label, s in rows:
        lines.append(f"| {label} | {s['n_images']} | {100 * s['coverage']:.2f} | "
                     f"{100 * s['functional_coverage']:.2f} |")
    m = report["refly"]["mission"]
    if m:
        lines += ["", "Mission: " + (f"refused: {m['refused']}" if m["refused"] else
                                     f"{m['mission_items']} items, {m['sorties']} sortie(s), "
                                     f"{m['flight_time_s']} s, min clearance "
                                     f"{m['min_clearance_m']} m.")]
    return "\n".join(lines) + "\n"
