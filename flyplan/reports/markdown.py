"""Markdown of every report fly-plan writes (report.md, rescore.md, the console tables)."""

from __future__ import annotations

PLAN_TITLES = {"grid": "Grid", "noisy_grid": "Grid with noise", "arc": "Arc",
               "double_grid": "Tilted double grid", "five_way": "5-way oblique",
               "optimized": "Optimized", "robust": "Robust optimum"}


def plan_title(key: str) -> str:
    """A plan's name in the tables: "5-way oblique", "Optimized at 5-way oblique's count"."""
    if key.startswith("optimized_") and key.endswith("_natural"):
        return f"Optimized at the {PLAN_TITLES[key[10:-8]].lower()}'s count"
    if key.endswith("_natural"):
        return f"{PLAN_TITLES[key[:-8]]} (its own overlaps)"
    return PLAN_TITLES.get(key, key)


def _starts_text(opt: dict) -> str:
    """"best of 4 runs (start 2, seed 123): " for a multi-start, else nothing."""
    st = opt.get("starts")
    if not st or st["count"] < 2:
        return ""
    k = st["chosen"]
    return (f"best of {st['count']} runs (start {k}, seed {st['seeds'][k]}, "
            f"{sum(st['seconds']):.1f} s in all): ")


def _pct(x: float | None) -> str:
    """A fraction (or metres) as percent (or cm), '–' when absent."""
    return "–" if x is None else f"{100 * x:.2f}"


def plan_markdown(report: dict) -> str:
    """report.md of ``fly-plan plan``: the plans' scores and missions, the optimiser, robustness."""
    s = report["site"]
    opt = report["optimizer"]
    lines = [f"# fly-plan report: {s['name']}", "",
             f"{s['terrain_points']} terrain points at {s['planning_resolution_m']} m; grid "
             f"{s['grid_agl_m']:.1f} m above "
             f"{_height_reference(s.get('altitude_mode'))}; max range "
             f"{s['max_range_m']:.1f} m (max GSD {s['max_gsd_m']} m); occlusion "
             f"{'on' if s['occlusion'] else 'off'}; fitness = {s['weights']['coverage']} C + "
             f"{s['weights']['functional']} Fc"
             + (f" + {s['weights']['stereo']} S" if s['weights'].get('stereo') else "")
             + ". Predicted dense: the stereo objective's completeness S (all and steep "
             "faces) and mean error (planner.stereo).", "",
             "| Image set | Images | Fitness | Percent viewable | Percent reconstructable "
             "| Predicted dense (%) | steep (%) | error (cm) "
             "| Tour (m) | Items | Sorties | Flight (min) | Min clearance (m) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
             "| ---: | ---: |"]
    for key, r in report["plans"].items():
        lines.append(f"| {plan_title(key)} | {r['n_images']} | {r['fitness']:.4f} | "
                     f"{100 * r['coverage']:.2f} | {100 * r['functional_coverage']:.2f} | "
                     f"{_pct(r.get('stereo_completeness'))} | "
                     f"{_pct(r.get('stereo_completeness_steep'))} | "
                     f"{_pct(r.get('stereo_mean_error_m'))} | "
                     f"{r['tour_length_m']:.0f}"
                     f"{'' if r['tour_optimal'] else ' (gap %.2f %%)' % (100 * r['tour_gap'])} | "
                     + (f"refused: {r['mission']['refused']} | | | |" if r['mission']['refused']
                        else f"{r['mission']['mission_items']} | {r['mission']['sorties']} | "
                        f"{r['mission']['flight_time_s'] / 60:.1f} | "
                        f"{r['mission']['min_clearance_m']:.1f} |"))
    lines += _budget_lines(report)
    om = report["plans"]["optimized"]["mission"]
    lines += ["", f"Mission files (mission.plan, mission_{report['autopilot']}.waypoints, "
                  f"mission.kml, plan.geojson) are for the optimised plan, autopilot "
                  f"{report['autopilot']}." if
              not om["refused"] else
              f"No mission files: the optimised plan's mission is refused ({om['refused']}).",
              *_terrain_following_lines(om),
              "", f"Optimiser: {_starts_text(opt)}{opt['generations']} generations, "
                  f"stopped by {opt['stop_reason']}, "
                  f"{opt['seconds']:.1f} s, {opt['images_dropped']} images dropped in clean-up.",
              "", "Robustness of the optimised plan (uniform +-k m and +-k deg):", "",
              "| k | mean reconstructable % | 5 % | 95 % |", "| ---: | ---: | ---: | ---: |"]
    for r in report["robustness"]:
        lines.append(f"| {r['noise_m']:g} | {100 * r['functional_coverage_mean']:.2f} | "
                     f"{100 * r['p5']:.2f} | {100 * r['p95']:.2f} |")
    lines += _error_model_lines(report)
    if report.get("timings_s"):
        lines += ["", "Timings (s): " + ", ".join(f"{k} {v:.1f}"
                                                  for k, v in report["timings_s"].items()) + "."]
    return "\n".join(lines) + "\n"



MAX_LEG_ROWS = 12


def _budget_lines(report: dict) -> list[str]:
    """The flight-time budget, what the optimised plan's estimate came to and what its
    quality is against the grid's: the quality the time buys."""
    b = report["optimizer"].get("flight_time_budget")
    if not b:
        return []
    o, g = report["plans"]["optimized"], report["plans"]["grid"]
    return ["", f"Flight-time budget: {b['factor']:g} x the grid's estimated "
                f"{b['grid_estimate_s'] / 60:.1f} min = {b['budget_s'] / 60:.1f} min (estimate: "
                f"nearest-neighbour tour and the mission's holds); the optimised plan's estimate "
                f"{b.get('optimized_estimate_s', 0) / 60:.1f} min buys fitness "
                f"{o['fitness'] - g['fitness']:+.4f}, reconstructable "
                f"{100 * (o['functional_coverage'] - g['functional_coverage']):+.2f} points and "
                f"predicted dense {100 * ((o.get('stereo_completeness') or 0) - (g.get('stereo_completeness') or 0)):+.2f} "
                f"points over the grid."]


def _terrain_following_lines(mission: dict) -> list[str]:
    """The optimised mission's photo legs: the band, their clearance extremes (flown and
    straight) and the legs that got pass-through waypoints."""
    tf = mission.get("terrain_following")
    if not tf or not tf["legs"]:
        return []
    lo, hi = tf["band_m"]
    lines = ["", f"Photo legs of the optimised mission: {tf['legs']}, clearance "
             f"{tf['min_clearance_m']:.1f}-{tf['max_agl_m']:.1f} m above the terrain as flown "
             f"(band {lo:g}-{hi:g} m; straight lines {tf['straight_min_clearance_m']:.1f}-"
             f"{tf['straight_max_agl_m']:.1f} m); {tf['waypoints_added']} pass-through "
             f"waypoints follow the terrain along {tf['legs_followed']} of them."]
    if tf["followed"]:
        lines += ["", "| Leg | Waypoints added | Clearance flown (m) | Straight line (m) |",
                  "| --- | ---: | ---: | ---: |"]
        for leg in tf["followed"][:MAX_LEG_ROWS]:
            lines.append(f"| photo {leg['from_photo']} -> {leg['to_photo']} | "
                         f"{leg['waypoints_added']} | {leg['min_clearance_m']:.1f}-"
                         f"{leg['max_agl_m']:.1f} | {leg['straight_min_clearance_m']:.1f}-"
                         f"{leg['straight_max_agl_m']:.1f} |")
        if len(tf["followed"]) > MAX_LEG_ROWS:
            lines.append(f"| and {len(tf['followed']) - MAX_LEG_ROWS} more | | | |")
    return lines


def _height_reference(altitude_mode: str | None) -> str:
    """What the grid's height is measured from, in the site's altitude mode."""
    return ("the ground under each photo (terrain following)" if altitude_mode == "terrain"
            else "the ROI's mean ground")


def _error_model_lines(report: dict) -> list[str]:
    """The error-model section of report.md: nominal vs robust, each plan under the model."""
    if "error_model" not in report:
        return []
    em, ax = report["error_model"], report["error_model"]["axes"]
    rv = report["robust_vs_nominal"]
    lines = ["", f"Execution error model ({em['n_samples']} photos, {em['autopilot']}): "
             f"horizontal median {ax['horizontal_m']['median_abs']:.2f} m (p95 "
             f"{ax['horizontal_m']['p95_abs']:.2f}), vertical mean {ax['up_m']['mean']:+.2f} m "
             f"(sd {ax['up_m']['sd']:.2f}), azimuth sd {ax['azimuth_deg']['sd']:.2f} deg, "
             f"elevation sd {ax['elevation_deg']['sd']:.2f} deg.", "",
             "| Image set | reconstructable % nominal | under the error model: mean | 10th pct |",
             "| --- | ---: | ---: | ---: |"]
    for name, u in report["under_error_model"].items():
        lines.append(f"| {name} | {100 * report['plans'][name]['functional_coverage']:.2f} | "
                     f"{100 * u['functional_coverage_mean']:.2f} | {100 * u['p10']:.2f} |")
    ro = report["robust_optimizer"]
    lines += ["", f"The robust optimum is the optimised plan refined image by image on its "
              f"expected reconstructable share over {ro['copies']} copies perturbed by the "
              f"model ({ro['rounds']} rounds, {ro['stop_reason']}). Under the model it gains "
              f"{100 * rv['gain_under_model']:+.2f} points over the optimised plan; nominally "
              + (f"it gives up {100 * rv['loss_nominal']:.2f} points." if rv['loss_nominal'] >= 0
                 else f"it gives up nothing ({-100 * rv['loss_nominal']:.2f} points more).")]
    return lines


def rescore_markdown(result: dict) -> str:
    """The "Flight re-score" section: planned against executed, pose errors, the source."""
    e = result["executed"]
    lines = ["", "## Flight re-score", "",
             "| | Images | Percent viewable | Percent reconstructable |",
             "| --- | ---: | ---: | ---: |"]
    p = result.get("planned")
    if p is not None:
        lines.append(f"| Planned | {p['n_images']} | {100 * p['coverage']:.2f} | "
                     f"{100 * p['functional_coverage']:.2f} |")
    lines += [f"| Executed | {e['n_images']} | {100 * e['coverage']:.2f} | "
              f"{100 * e['functional_coverage']:.2f} |", ""]
    if p is None:
        lines.append(f"Photos taken {result['photos_taken']} (no plan to compare with).")
    else:
        lines.append(f"Photos taken {result['photos_taken']} of {result['photos_planned']} "
                     f"planned.")
    pe = result.get("pose_errors")
    if pe and pe["matched"]:
        lines += ["", f"Matched {pe['matched']} photos ({pe['match']}).", "",
                  "| Pose error | mean | median | p95 | max |",
                  "| --- | ---: | ---: | ---: | ---: |"]
        for key, label in (("position_m", "position (m)"), ("horizontal_m", "horizontal (m)"),
                           ("vertical_m", "vertical (m)"), ("azimuth_deg", "azimuth (deg)"),
                           ("elevation_deg", "elevation (deg)")):
            s = pe[key]
            lines.append(f"| {label} | {s['mean']:.3f} | {s['median']:.3f} | {s['p95']:.3f} | "
                         f"{s['max']:.3f} |")
    src = result.get("source")
    if src:
        lines += ["", f"Source: {src['path']} ({src['kind']}), {len(result.get('poses', []))} "
                  f"poses" + (f"; {'; '.join(src['notes'])}" if src["notes"] else "") + "."]
    lines += _miss_lines(result)
    lines += _interruption_lines(result.get("interruption"))
    return "\n".join(lines) + "\n"


def _miss_lines(result: dict) -> list[str]:
    """Photos whose camera missed its planned direction by 3 degrees or more, and why;
    the re-fly command when the executed share falls short of the plan."""
    off = [p for p in result.get("photos", []) if p.get("miss_reasons")]
    lines = []
    if off:
        lines += ["", "| Photo | direction off the plan (deg) | why |", "| ---: | ---: | --- |"]
        lines += [f"| {p['image_index']} | {p['direction_miss_deg']:.1f} | "
                  f"{'; '.join(p['miss_reasons'])} |" for p in off]
    if "refly_command" in result:
        lines += ["", f"The executed reconstructable share is {result['refly_needed_points']:.2f}"
                  f" points below the plan: `{result['refly_command']}` recovers it."]
    return lines


def _interruption_lines(it: dict | None) -> list[str]:
    """What ended the flight before its last photo, by whose command, what is left."""
    if it is None:
        return []
    lines = ["", "### The flight ended early", ""]
    if "by" in it:
        lines += [f"- taken over by {it['by']} in sortie {it['sortie']}, after photo "
                  f"{it['photos_taken']}: mode {it['mode']}",
                  f"- the autopilot's reason: {it['reason']}",
                  "- from then on fly-plan commanded nothing; it followed the vehicle down"]
    else:
        lines.append(f"- interrupted: {it['text']}")
    lines.append(f"- photos left: {it['photos_left']}")
    if it["photos_left"] > 0:
        lines.append(f"- to fly them: `{it['resume_command']}`")
    return lines



def refly_markdown(report: dict) -> str:
    """report.md of ``fly-plan refly``: original plan, executed, re-fly and both together."""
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



def table4(result: dict) -> str:
    """Plain-text table like the paper's Table 4."""
    lines = [f"{'plan':<14}{'images':>7}{'fitness':>9}{'viewable %':>12}{'reconstructable %':>19}"]
    for name, r in result["plans"].items():
        lines.append(f"{name:<14}{r['n_images']:>7d}{r['fitness']:>9.4f}"
                     f"{100 * r['coverage']:>12.2f}{100 * r['functional_coverage']:>19.2f}")
    return "\n".join(lines)

