"""``fly-plan refly``: plan a supplementary mission for the points the executed photos
leave unreconstructable, ordered by the exact TSP, checked for safety and exported like
any plan."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from flyplan.actions.plan import (ga_params, mission_summary, order_by_tour, plan_document,
                                  roi_lonlat_deg, try_mission)
from flyplan.actions.rescore import executed_source, pose_records, usable_poses
from flyplan.reports.figures import coverage_png
from flyplan.reports.markdown import refly_markdown
from mission.files.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from mission.files.exports import write_exports
from mission.logs import PoseLog
from mission.refly import not_taken, optimise_refly, refly_image_count
from mission.rescore import captures_to_views
from mission.site import SiteBundle


def refly(bundle: SiteBundle, log: PoseLog, out_dir: str | Path,
          planned_views: np.ndarray | None = None, n_images: int | None = None,
          progress: Callable[[int, float, float], None] | None = None) -> dict:
    """Plan the re-fly of what ``log``'s photos leave unreconstructable.

    Writes plan.json (plans ``refly`` and ``executed``), report.json, report.md,
    coverage.png (executed + re-fly) and the mission files into ``out_dir``; the report
    has ``refused`` when the re-fly's mission is unsafe (then no mission files).
    """
    site = bundle.site
    executed = captures_to_views(pose_records(usable_poses(log, bundle)), bundle)
    scorer = site.scorer()
    done = scorer.score(executed)
    missing = not_taken(executed, planned_views) if planned_views is not None else None
    n_images = refly_image_count(site, done.functional_coverage, missing, n_images)
    res = optimise_refly(site, ga_params(bundle), executed, n_images, missing,
                         bundle.config.vehicle.min_clearance_m, progress)
    views, tour = res.views, None
    if len(views):
        views, tour = order_by_tour(site.home_enu_m, views,
                                    bundle.config.tsp_time_limit_s, bundle)
    both = np.concatenate([executed, views])
    combined = scorer.score(both)
    outcome = try_mission(bundle, views) if len(views) else None
    report = {
        "site": site.name, "source": {"path": str(log.path), "kind": log.kind},
        "executed": done.summary(),
        "refly": {**scorer.score(views).summary(), "n_images": int(len(views)),
                  "tour_length_m": round(tour.length_m, 3) if tour else 0.0,
                  "mission": mission_summary(outcome) if outcome is not None else None},
        "combined": combined.summary(),
        "planned": scorer.score(planned_views).summary() if planned_views is not None else None,
        "optimizer": {"generations": res.generations, "seconds": round(res.seconds, 3),
                      "images_requested": n_images, "images_dropped": res.n_dropped},
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(out / "coverage.png", coverage_png(bundle, both, combined,
                                                          "executed + re-fly"))
    if outcome is not None and outcome.mission is not None:
        write_exports(outcome.mission, out, f"{site.name} re-fly", roi_lonlat_deg(bundle))
    write_json_atomic(out / "plan.json", plan_document(bundle, {"refly": views,
                                                                "executed": executed}))
    write_text_atomic(out / "report.md", refly_markdown(report))
    write_json_atomic(out / "report.json", report)
    if outcome is not None and outcome.refused:
        report["refused"] = outcome.refused
    return report


def refly_command(site_file: str | Path, source: str | Path, out_dir: str | Path,
                  photos_dir=None, clock_offset_s: float = 0.0, plan_file=None,
                  plan_name: str = "optimized", n_images: int | None = None,
                  progress: Callable[[int, float, float], None] | None = None) -> dict:
    """``fly-plan refly``: read what was flown (``source``), plan and write the re-fly."""
    _, bundle, log, planned = executed_source(source, site_file, photos_dir, clock_offset_s,
                                              plan_file, plan_name, "--executed ")
    return refly(bundle, log, out_dir, planned, n_images, progress)
