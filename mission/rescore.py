"""Re-scoring: the executed camera poses scored with the same kernel as the plan."""

from __future__ import annotations

import numpy as np

from mission.site import SiteBundle


def captures_to_views(captures: list[dict], bundle: SiteBundle) -> np.ndarray:
    """Executed views (n, 5) in the local frame from capture records (WGS84, true azimuth)."""
    if not captures:
        return np.zeros((0, 5))
    lon = np.array([c["lon_deg"] for c in captures])
    lat = np.array([c["lat_deg"] for c in captures])
    e, n = bundle.frame.lonlat2enu(lon, lat)
    az = bundle.frame.true2grid_azimuth_deg(np.array([c["azimuth_deg"] for c in captures]),
                                            e, n)
    return np.column_stack([e, n, [c["alt_amsl_m"] for c in captures], az,
                            [c["elevation_deg"] for c in captures]])


def _stats(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"mean": None, "median": None, "p95": None, "max": None}
    return {"mean": round(float(np.mean(x)), 4), "median": round(float(np.median(x)), 4),
            "p95": round(float(np.percentile(x, 95)), 4), "max": round(float(np.max(x)), 4)}


def rescore(bundle: SiteBundle, planned_views: np.ndarray, captures: list[dict]) -> dict:
    """Planned vs executed coverage and functional coverage, per-photo pose errors.

    Captures are matched to planned photos in flight order (the i-th photo taken is the
    i-th photo of the tour); surplus or missing photos are reported, not matched.
    """
    scorer = bundle.site.scorer()
    executed = captures_to_views(captures, bundle)
    planned = scorer.score(planned_views)
    done = scorer.score(executed) if len(executed) else None
    k = min(len(executed), len(planned_views))
    d = executed[:k, :3] - planned_views[:k, :3]
    az_err = np.abs((executed[:k, 3] - planned_views[:k, 3] + 180.0) % 360.0 - 180.0)
    el_err = np.abs(executed[:k, 4] - planned_views[:k, 4])
    photos = [{"image_index": captures[i]["image_index"], "planned_index": i,
               "position_error_m": round(float(np.linalg.norm(d[i])), 3),
               "azimuth_error_deg": round(float(az_err[i]), 3),
               "elevation_error_deg": round(float(el_err[i]), 3)} for i in range(k)]
    return {
        "planned": planned.summary(),
        "executed": (done.summary() if done is not None else
                     {"n_images": 0, "coverage": 0.0, "functional_coverage": 0.0,
                      "fitness": 0.0}),
        "photos_planned": int(len(planned_views)), "photos_taken": int(len(executed)),
        "pose_errors": {
            "matched": k,
            "position_m": _stats(np.linalg.norm(d, axis=1)),
            "horizontal_m": _stats(np.linalg.norm(d[:, :2], axis=1)),
            "vertical_m": _stats(np.abs(d[:, 2])),
            "azimuth_deg": _stats(az_err), "elevation_deg": _stats(el_err)},
        "photos": photos,
    }


def rescore_markdown(result: dict) -> str:
    p, e = result["planned"], result["executed"]
    pe = result["pose_errors"]
    lines = ["", "## Flight re-score", "",
             "| | Images | Percent viewable | Percent reconstructable |",
             "| --- | ---: | ---: | ---: |",
             f"| Planned | {p['n_images']} | {100 * p['coverage']:.2f} | "
             f"{100 * p['functional_coverage']:.2f} |",
             f"| Executed | {e['n_images']} | {100 * e['coverage']:.2f} | "
             f"{100 * e['functional_coverage']:.2f} |", "",
             f"Photos taken {result['photos_taken']} of {result['photos_planned']} planned."]
    if pe["matched"]:
        lines += ["", "| Pose error | mean | median | p95 | max |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        for key, label in (("position_m", "position (m)"), ("horizontal_m", "horizontal (m)"),
                           ("vertical_m", "vertical (m)"), ("azimuth_deg", "azimuth (deg)"),
                           ("elevation_deg", "elevation (deg)")):
            s = pe[key]
            lines.append(f"| {label} | {s['mean']:.3f} | {s['median']:.3f} | {s['p95']:.3f} | "
                         f"{s['max']:.3f} |")
    return "\n".join(lines) + "\n"
