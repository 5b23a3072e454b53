"""``fly-plan rescore``: re-score what the drone brought home (a flight record, a PX4 ULog,
a tlog, an ArduPilot .bin, or a folder of geotagged photos) against the plan."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flyplan.actions.score import plan_name as canonical_plan_name
from flyplan.reports.figures import coverage_png
from flyplan.reports.markdown import rescore_markdown
from mission.errors import ConfigError, InputFileError
from mission.files.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from mission.files.planfile import read_plans
from mission.logs import ExecutedPose, NoPoseError, PoseLog, fill_altitudes, read_source
from mission.logs.record import read_records, record_time_s
from mission.rescore import captures_to_views, rescore
from mission.site import SiteBundle, load_site

FLIGHT_RECORD = "flight record"  # the PoseLog kind of fly-plan's own captures.jsonl


def load_poses(source: str | Path, photos: str | Path | None = None,
               clock_offset_s: float = 0.0) -> PoseLog:
    """A :class:`PoseLog` from any source, fly-plan's own ``captures.jsonl`` included."""
    source = Path(source)
    if source.is_file() and source.suffix == ".jsonl":
        poses = []
        for r in read_records(source):  # the missing altitude is filled in usable_poses
            poses.append(ExecutedPose(record_time_s(r), r["lat_deg"], r["lon_deg"],
                                      r["alt_amsl_m"], r["alt_rel_m"], r["azimuth_deg"],
                                      r["elevation_deg"], r["roll_deg"],
                                      f"{FLIGHT_RECORD} {r['source']}",
                                      f"image {r['image_index']}"))
        return PoseLog(source, FLIGHT_RECORD, tuple(poses), None,
                       () if poses else ("no capture records",))
    return read_source(source, photos, clock_offset_s)


def usable_poses(log: PoseLog, bundle: SiteBundle) -> list[ExecutedPose]:
    """The log's poses with both altitudes, or a clear error when it has none."""
    if not log.poses:
        why = "; ".join(log.notes) or "nothing found"
        raise NoPoseError(f"{log.path}: no usable camera pose ({why})")
    return fill_altitudes(list(log.poses), bundle.home_alt_amsl_m)


def pose_records(poses: list[ExecutedPose]) -> list[dict]:
    """Capture records (as the flight recorder writes them) of the poses, in order."""
    out = []
    for k, p in enumerate(poses):
        rec = p.to_json()
        rec["image_index"] = k
        out.append(rec)
    return out


def planned_views(bundle: SiteBundle, src: Path, plan_file: str | Path | None,
                  plan_name: str) -> np.ndarray | None:
    """The plan's views: ``plan_file``, or plan.json beside a flight record's folder, or
    None (no plan to compare with)."""
    if plan_file is None:
        guess = src.resolve().parent.parent / "plan.json"
        if src.suffix != ".jsonl" or not guess.is_file():
            return None
        plan_file = guess
    plans = read_plans(Path(plan_file), bundle.frame)
    name = canonical_plan_name(plan_name)
    if name not in plans:
        raise ConfigError(f"{plan_file}: no plan {plan_name!r}; it has {', '.join(plans)}")
    return plans[name]


def executed_source(source: str | Path, site_file: str | Path, photos_dir=None,
                    clock_offset_s: float = 0.0, plan_file=None, plan_name: str = "optimized",
                    label: str = "") -> tuple[Path, SiteBundle, PoseLog, np.ndarray | None]:
    """(source path, site bundle, its PoseLog, the planned views or None); ``label``
    names the option that gave ``source`` in the error for a missing one."""
    src = Path(source)
    if not src.exists():
        raise InputFileError(f"{label}{src}: not found (give a log file or a folder of "
                             f"photos)")
    bundle = load_site(site_file)
    log = load_poses(src, photos_dir, clock_offset_s)
    return src, bundle, log, planned_views(bundle, src, plan_file, plan_name)


def write_rescore(bundle: SiteBundle, result: dict, executed: np.ndarray,
                  out_dir: Path) -> None:
    """rescore.json, rescore.md and coverage.png (the executed poses' Fig. 9) in out_dir."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if len(executed):
        score = bundle.site.scorer().score(executed)
        write_bytes_atomic(out_dir / "coverage.png",
                           coverage_png(bundle, executed, score, "executed"))
    write_text_atomic(out_dir / "rescore.md", rescore_markdown(result))
    write_json_atomic(out_dir / "rescore.json", result)
    write_error_model(result, out_dir)


# The autopilot a log comes from, for the error model (a tlog or photos could be either).
AUTOPILOT_OF_KIND = {"ulog": "px4", "dataflash": "ardupilot"}


def write_error_model(result: dict, out_dir: Path, autopilot: str | None = None) -> None:
    """``error_model.json`` beside rescore.json when the re-score fitted one (>= 3 photos
    matched to the plan); ``autopilot`` labels it."""
    model = result.get("error_model")
    if model is None:
        return
    if autopilot is not None:
        model["autopilot"] = autopilot
    write_json_atomic(Path(out_dir) / "error_model.json", model)


def rescore_source(bundle: SiteBundle, log: PoseLog, planned: np.ndarray | None,
                   out_dir: str | Path | None = None) -> dict:
    """Re-score the poses of ``log`` (against ``planned`` (n, 5) when given).

    fly-plan's own record is matched to the plan in flight order, every other source by
    one-to-one nearest matching. Writes rescore.json / rescore.md / coverage.png into
    ``out_dir`` when given. The result lists the poses used under ``"poses"``.
    """
    poses = usable_poses(log, bundle)
    recs = pose_records(poses)
    match = "order" if log.kind == FLIGHT_RECORD else "nearest"
    result = rescore(bundle, planned, recs, match=match)
    result["poses"] = [p.to_json() for p in poses]
    result["source"] = {"path": str(log.path), "kind": log.kind, "notes": list(log.notes)}
    if "error_model" in result:
        result["error_model"]["autopilot"] = AUTOPILOT_OF_KIND.get(log.kind, "unknown")
        result["error_model"]["sources"] = [f"{log.kind} {log.path.name}"]
    if out_dir is not None:
        write_rescore(bundle, result, captures_to_views(recs, bundle), Path(out_dir))
    return result


def rescore_command(source: str | Path, site_file: str | Path, photos_dir=None,
                    clock_offset_s: float = 0.0, plan_file=None, plan_name: str = "optimized",
                    out_dir: str | Path | None = None) -> tuple[dict, Path]:
    """``fly-plan rescore``: the re-score and the folder it was written to (default
    ``out/rescore/<source name>``)."""
    src, bundle, log, planned = executed_source(source, site_file, photos_dir, clock_offset_s,
                                                plan_file, plan_name)
    out = Path(out_dir) if out_dir else Path("out") / "rescore" / src.stem
    return rescore_source(bundle, log, planned, out), out
