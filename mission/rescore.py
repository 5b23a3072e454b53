"""Re-scoring: the executed camera poses scored with the same kernel as the plan."""

from __future__ import annotations

import numpy as np

from mission.frames import roll_free_deg
from mission.site import SiteBundle


def captures_to_views(captures: list[dict], bundle: SiteBundle) -> np.ndarray:
    """Executed views (n, 5) in the local frame from capture records (WGS84, true azimuth).

    A record gives ``alt_amsl_m``, or ``alt_rel_m`` (above the site's home) instead; one
    with neither is refused in one line naming it. A camera with roll is scored as the
    nearest camera without (:func:`mission.frames.roll_free_deg`): the planner's have none.
    """
    if not captures:
        return np.zeros((0, 5))
    az_el = np.array([roll_free_deg(c["azimuth_deg"], c["elevation_deg"],
                                    c.get("roll_deg") or 0.0) for c in captures])
    return _views(captures, bundle, az_el)


def _views(captures: list[dict], bundle: SiteBundle, az_el_deg: np.ndarray) -> np.ndarray:
    lon = np.array([c["lon_deg"] for c in captures])
    lat = np.array([c["lat_deg"] for c in captures])
    e, n = bundle.frame.lonlat2enu(lon, lat)
    az = bundle.frame.true2grid_azimuth_deg(az_el_deg[:, 0], e, n)
    up = [_altitude_amsl_m(c, k, bundle.home_alt_amsl_m) for k, c in enumerate(captures)]
    return np.column_stack([e, n, up, az, az_el_deg[:, 1]])


def _axes(captures: list[dict], bundle: SiteBundle) -> np.ndarray:
    """(n, 2) grid azimuth and elevation of each capture's optical axis as recorded."""
    if not captures:
        return np.zeros((0, 2))
    az_el = np.array([[c["azimuth_deg"], c["elevation_deg"]] for c in captures], float)
    return _views(captures, bundle, az_el)[:, 3:5]


def _altitude_amsl_m(capture: dict, k: int, home_alt_amsl_m: float) -> float:
    """A capture's altitude above mean sea level, from either altitude it has."""
    if capture.get("alt_amsl_m") is not None:
        return float(capture["alt_amsl_m"])
    if capture.get("alt_rel_m") is not None:
        return float(capture["alt_rel_m"]) + home_alt_amsl_m
    from mission.logs import NoPoseError
    raise NoPoseError(f"capture {capture.get('name') or k}: no altitude (neither alt_amsl_m "
                      f"nor alt_rel_m): a photo needs one to be scored")


def match_poses(executed: np.ndarray, planned: np.ndarray, max_distance_m: float = 25.0,
                deg_as_m: float = 0.2) -> list[tuple[int, int]]:
    """(executed index, planned index) pairs of one-to-one nearest matches.

    Cost: position distance + ``deg_as_m`` metres per degree of azimuth and elevation
    error (a photo that is in the right place looking the wrong way is a worse match);
    pairs farther apart than ``max_distance_m`` stay unmatched.
    """
    from scipy.optimize import linear_sum_assignment
    if len(executed) == 0 or len(planned) == 0:
        return []
    d = np.linalg.norm(executed[:, None, :3] - planned[None, :, :3], axis=2)
    daz = np.abs((executed[:, None, 3] - planned[None, :, 3] + 180.0) % 360.0 - 180.0)
    # Near nadir the azimuth hardly changes what a photo sees.
    daz *= np.cos(np.radians(np.maximum(executed[:, None, 4], planned[None, :, 4])))
    del_ = np.abs(executed[:, None, 4] - planned[None, :, 4])
    cost = d + deg_as_m * (daz + del_)
    rows, cols = linear_sum_assignment(cost)
    return [(int(r), int(c)) for r, c in zip(rows, cols) if d[r, c] <= max_distance_m]


def _error_model(executed: np.ndarray, planned: np.ndarray, match: str):
    """The execution error model of the matched photos (None with fewer than 3)."""
    from planner.errormodel import MIN_SAMPLES, ErrorModel, residuals
    if len(executed) < MIN_SAMPLES:
        return None
    return ErrorModel(residuals(executed, planned), sources=(f"matched by {match}",))


def _stats(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"mean": None, "median": None, "p95": None, "max": None}
    return {"mean": round(float(np.mean(x)), 4), "median": round(float(np.median(x)), 4),
            "p95": round(float(np.percentile(x, 95)), 4), "max": round(float(np.max(x)), 4)}


def rescore(bundle: SiteBundle, planned_views: np.ndarray | None, captures: list[dict],
            match: str = "order") -> dict:
    """Planned vs executed coverage and functional coverage, per-photo pose errors.

    ``match="order"``: the i-th photo taken is the i-th photo of the tour (a flight of
    our own mission); ``"nearest"``: one-to-one nearest matching (any other source).
    Surplus or missing photos are reported, not matched. ``planned_views`` None: the
    executed poses are scored alone.
    """
    scorer = bundle.site.scorer()
    executed = captures_to_views(captures, bundle)
    done = scorer.score(executed) if len(executed) else None
    empty = {"n_images": 0, "coverage": 0.0, "functional_coverage": 0.0, "fitness": 0.0}
    result = {"executed": done.summary() if done is not None else empty,
              "photos_taken": int(len(executed))}
    if planned_views is None:
        return result
    planned = scorer.score(planned_views)
    if match == "order":
        pairs = [(i, i) for i in range(min(len(executed), len(planned_views)))]
    else:
        pairs = match_poses(executed, planned_views)
    ei = np.array([p[0] for p in pairs], int)
    pi = np.array([p[1] for p in pairs], int)
    d = executed[ei, :3] - planned_views[pi, :3]
    az_err = np.abs((executed[ei, 3] - planned_views[pi, 3] + 180.0) % 360.0 - 180.0)
    el_err = np.abs(executed[ei, 4] - planned_views[pi, 4])
    miss = direction_miss_deg(_axes(captures, bundle)[ei], planned_views[pi, 3:5])
    photos = [{"image_index": captures[e].get("image_index", int(e)),
               "name": captures[e].get("name"), "planned_index": int(p),
               "position_error_m": round(float(np.linalg.norm(d[k])), 3),
               "azimuth_error_deg": round(float(az_err[k]), 3),
               "elevation_error_deg": round(float(el_err[k]), 3),
               "direction_miss_deg": round(float(miss[k]), 2),
               "miss_reasons": _miss_reasons(captures[e], float(miss[k]))}
              for k, (e, p) in enumerate(pairs)]
    fitted = _error_model(executed[ei], planned_views[pi], match)
    return {
        "planned": planned.summary(), **result,
        **({"error_model": fitted.as_dict()} if fitted is not None else {}),
        "photos_planned": int(len(planned_views)),
        "pose_errors": {
            "matched": len(pairs), "match": match,
            "unmatched_planned": sorted(set(range(len(planned_views))) - set(pi.tolist())),
            "unmatched_executed": sorted(set(range(len(executed))) - set(ei.tolist())),
            "position_m": _stats(np.linalg.norm(d, axis=1)),
            "horizontal_m": _stats(np.linalg.norm(d[:, :2], axis=1)),
            "vertical_m": _stats(np.abs(d[:, 2])),
            "azimuth_deg": _stats(az_err), "elevation_deg": _stats(el_err),
            "direction_miss_deg": _stats(miss)},
        "photos": photos,
        **_shortfall(planned.summary(), result["executed"]),
    }


REFLY_SHORTFALL = 0.03  # executed reconstructable this far below the plan: say how to re-fly


def direction_miss_deg(exec_az_el_deg: np.ndarray, plan_az_el_deg: np.ndarray) -> np.ndarray:
    """(n,) angles between executed and planned view directions, (n, 2) (azimuth,
    elevation) each: the camera's miss, whatever the azimuth of a nadir view."""
    a1, e1 = np.radians(exec_az_el_deg[:, 0]), np.radians(exec_az_el_deg[:, 1])
    a2, e2 = np.radians(plan_az_el_deg[:, 0]), np.radians(plan_az_el_deg[:, 1])
    c = np.sin(e1) * np.sin(e2) + np.cos(e1) * np.cos(e2) * np.cos(a1 - a2)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _miss_reasons(capture: dict, miss_deg: float) -> list[str]:
    """Why a photo's camera was off its planned direction (the record's mount limits,
    the airframe's lean), or nothing when it was within a few degrees."""
    from mission.mount import miss_reasons
    rpy = capture.get("vehicle_rpy_deg") or (0.0, 0.0, 0.0)
    return miss_reasons(tuple(capture.get("mount_limits") or ()), rpy, miss_deg)


def _shortfall(planned: dict, executed: dict) -> dict:
    """{"refly_needed": points} when the executed reconstructable share falls more than
    REFLY_SHORTFALL below the plan's."""
    short = planned["functional_coverage"] - executed["functional_coverage"]
    return {"refly_needed_points": round(100 * short, 2)} if short > REFLY_SHORTFALL else {}
