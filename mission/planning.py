"""``fly-plan plan``: grid, noisy grid, arc and optimised plans, reports and maps.

Everything is computed first and written last, each file through a temporary name, so
that an error or an interrupt leaves no half-written output.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from mission.planfile import (images_to_json, write_bytes_atomic, write_json_atomic,
                              write_text_atomic)
from mission.report import site_summary
from mission.site import SiteBundle
from planner import baselines, ga
from planner.robustness import robustness

PLAN_ORDER = ("grid", "noisy_grid", "arc", "optimized")


def ga_params(bundle: SiteBundle) -> ga.GAParams:
    o = bundle.config.optimizer
    return ga.GAParams(population=o.population, crossover=o.crossover, mutation=o.mutation,
                       dynamic_alpha=o.dynamic_alpha, max_generations=o.max_generations,
                       seed=o.seed, **o.ga)


def compute_plans(bundle: SiteBundle, progress: Callable[[int, float, float], None] | None
                  = None) -> dict:
    """All four plans, their scores, the optimiser's record and the robustness curve."""
    site = bundle.site
    seed = bundle.config.optimizer.seed
    grid = baselines.grid(site)
    n = site.survey.n_images or len(grid)
    result = ga.optimise(site, ga_params(bundle), n_images=n, progress=progress,
                         min_clearance_m=bundle.config.vehicle.min_clearance_m)
    views = {"grid": grid, "noisy_grid": baselines.noisy_grid(site, seed),
             "arc": baselines.arc(site, n_images=len(grid)), "optimized": result.views}
    tours = {}
    for name in PLAN_ORDER:
        views[name], tours[name] = order_by_tour(site.home_enu_m, views[name],
                                                 bundle.config.optimizer.tsp_time_limit_s)
    scorer = site.scorer()
    scores = {name: scorer.score(v) for name, v in views.items()}
    rob = robustness(scorer, result.views, seed=seed)
    missions = {name: make_mission(bundle, views[name]) for name in PLAN_ORDER}
    return {"views": views, "scores": scores, "ga": result, "robustness": rob, "tours": tours,
            "missions": missions}


def make_mission(bundle: SiteBundle, views: np.ndarray):
    """The safety-checked mission of views (n, 5) in tour order, or the refusal
    (:class:`mission.mission.MissionSafetyError`) when it is unsafe."""
    from mission.mission import MissionSafetyError, build_mission
    s = bundle.site
    try:
        return build_mission(views, bundle.frame, s.terrain, s.home_enu_m,
                             bundle.home_alt_amsl_m, bundle.config.vehicle, s.bounds()[:2])
    except MissionSafetyError as exc:
        return exc


def mission_summary(m) -> dict:
    from mission.encode import raw_items
    if isinstance(m, Exception):
        return {"refused": str(m), "mission_items": 0, "sorties": 0, "flight_time_s": None,
                "min_clearance_m": None, "max_agl_m": None}
    return {"refused": None, "mission_items": sum(len(raw_items(m, srt)) for srt in m.sorties),
            "sorties": len(m.sorties), "flight_time_s": round(m.flight_time_s, 1),
            "min_clearance_m": round(m.min_clearance_found_m, 2),
            "max_agl_m": round(m.max_agl_found_m, 2), "autopilot": m.vehicle.autopilot}


def order_by_tour(home_enu_m: np.ndarray, views: np.ndarray, time_limit_s: float = 60.0):
    """Views (n, 5) reordered along the shortest closed 3D tour from home, and the tour.

    Node 0 is home (on the ground); the tour's length is in metres.
    """
    from planner.tsp import euclidean_matrix, solve_tsp

    pts = np.vstack([np.asarray(home_enu_m, float)[None, :3], views[:, :3]])
    tour = solve_tsp(euclidean_matrix(pts), start=0, time_limit_s=time_limit_s)
    return views[tour.order[1:] - 1], tour


def write_outputs(bundle: SiteBundle, computed: dict, out_dir: Path) -> dict:
    """Write plan.json, report.json, report.md, coverage.png, robustness.png, terrain.tif."""
    out_dir.mkdir(parents=True, exist_ok=True)
    views, scores, res = computed["views"], computed["scores"], computed["ga"]
    frame = bundle.frame
    lon, lat = frame.enu2lonlat(*bundle.site.home_enu_m[:2])
    home = {"lat_deg": float(lat), "lon_deg": float(lon), "alt_amsl_m": bundle.home_alt_amsl_m}
    plan_doc = {
        "site": {**site_summary(bundle), "file": str(bundle.config.path),
                 "frame": {"crs_wkt": frame.crs_wkt, "origin_e_m": frame.origin_e_m,
                           "origin_n_m": frame.origin_n_m}},
        "home": home,
        "plans": {name: {"images": images_to_json(views[name], frame)} for name in PLAN_ORDER},
    }
    report = {
        "site": site_summary(bundle), "home": home,
        "autopilot": bundle.config.vehicle.autopilot,
        "plans": {name: {**scores[name].summary(),
                         "tour_length_m": round(computed["tours"][name].length, 3),
                         "tour_optimal": computed["tours"][name].optimal,
                         "tour_gap": round(computed["tours"][name].gap, 6),
                         "mission": mission_summary(computed["missions"][name])}
                  for name in PLAN_ORDER},
        "optimizer": {"generations": res.generations, "converged": res.converged,
                      "stop_reason": res.stop_reason,
                      "seconds": round(res.seconds, 3), "images_dropped": res.n_dropped,
                      "history_best": [round(x, 6) for x in res.history_best],
                      "history_mean": [round(x, 6) for x in res.history_mean]},
        "robustness": [r.as_dict() for r in computed["robustness"]],
    }
    png_cov = _coverage_png(bundle, views["optimized"], scores["optimized"])
    png_rob = _robustness_png(computed["robustness"])
    write_bytes_atomic(out_dir / "coverage.png", png_cov)
    write_bytes_atomic(out_dir / "robustness.png", png_rob)
    _write_terrain_tif(bundle, out_dir / "terrain.tif")
    from mission.exports import write_exports
    roi_ll = np.stack(frame.enu2lonlat(*bundle.site.terrain.roi_enu_m.T), axis=1)
    if not isinstance(computed["missions"]["optimized"], Exception):
        write_exports(computed["missions"]["optimized"], out_dir, bundle.site.name, roi_ll)
    write_json_atomic(out_dir / "plan.json", plan_doc)
    write_text_atomic(out_dir / "report.md", report_markdown(bundle, report))
    write_json_atomic(out_dir / "report.json", report)
    return report


def plan_site(bundle: SiteBundle, out_dir: str | Path,
              progress: Callable[[int, float, float], None] | None = None) -> dict:
    """Compute the four plans and write every output into ``out_dir``; returns the report."""
    return write_outputs(bundle, compute_plans(bundle, progress), Path(out_dir))


def report_markdown(bundle: SiteBundle, report: dict) -> str:
    s = report["site"]
    opt = report["optimizer"]
    lines = [f"# fly-plan report: {s['name']}", "",
             f"{s['terrain_points']} terrain points at {s['planning_resolution_m']} m; grid "
             f"{s['grid_agl_m']:.1f} m above the ROI's mean ground; max range "
             f"{s['max_range_m']:.1f} m (max GSD {s['max_gsd_m']} m); occlusion "
             f"{'on' if s['occlusion'] else 'off'}; fitness = {s['weights']['coverage']} C + "
             f"{s['weights']['functional']} Fc.", "",
             "| Image set | Images | Fitness | Percent viewable | Percent reconstructable "
             "| Tour (m) | Items | Sorties | Flight (min) | Min clearance (m) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    names = {"grid": "Grid", "noisy_grid": "Grid with noise", "arc": "Arc",
             "optimized": "Optimized"}
    for key, r in report["plans"].items():
        lines.append(f"| {names[key]} | {r['n_images']} | {r['fitness']:.4f} | "
                     f"{100 * r['coverage']:.2f} | {100 * r['functional_coverage']:.2f} | "
                     f"{r['tour_length_m']:.0f}"
                     f"{'' if r['tour_optimal'] else ' (gap %.2f %%)' % (100 * r['tour_gap'])} | "
                     + (f"refused: {r['mission']['refused']} | | | |" if r['mission']['refused']
                        else f"{r['mission']['mission_items']} | {r['mission']['sorties']} | "
                        f"{r['mission']['flight_time_s'] / 60:.1f} | "
                        f"{r['mission']['min_clearance_m']:.1f} |"))
    om = report["plans"]["optimized"]["mission"]
    lines += ["", "Mission files (mission.plan, mission.waypoints, mission.kml, plan.geojson) "
                  f"are for the optimised plan, autopilot {report['autopilot']}." if
              not om["refused"] else
              f"No mission files: the optimised plan's mission is refused ({om['refused']}).",
              "", f"Optimiser: {opt['generations']} generations, stopped by "
                  f"{opt['stop_reason']}, "
                  f"{opt['seconds']:.1f} s, {opt['images_dropped']} images dropped in clean-up.",
              "", "Robustness of the optimised plan (uniform +-k m and +-k deg):", "",
              "| k | mean reconstructable % | 5 % | 95 % |", "| ---: | ---: | ---: | ---: |"]
    for r in report["robustness"]:
        lines.append(f"| {r['noise_m']:g} | {100 * r['functional_coverage_mean']:.2f} | "
                     f"{100 * r['p5']:.2f} | {100 * r['p95']:.2f} |")
    return "\n".join(lines) + "\n"


def _figure_png(fig) -> bytes:
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return buf.getvalue()


def _coverage_png(bundle: SiteBundle, views: np.ndarray, score) -> bytes:
    """Fig. 9: reconstructable green, visible-only red, unseen grey, over a hillshade;
    cameras as triangles with their view directions."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = bundle.site.terrain
    ny, nx = t.height_m.shape
    dzdy, dzdx = np.gradient(t.height_m, t.resolution_m)
    shade = np.clip(0.55 + 0.45 * (-dzdx * 0.5 + dzdy * 0.5) / np.sqrt(1 + dzdx**2 + dzdy**2),
                    0, 1)
    rgb = np.repeat(shade[..., None], 3, axis=2) * 0.35 + 0.6
    palette = np.array([[0.1, 0.65, 0.2], [0.85, 0.15, 0.1], [0.45, 0.45, 0.45]])
    colour = np.where(score.functional, 0, np.where(score.seen, 1, 2))
    jj, ii = t.point_cell[:, 0], t.point_cell[:, 1]
    rgb[jj, ii] = palette[colour] * (0.75 + 0.25 * shade[jj, ii, None])
    x0, y0, x1, y1 = t.extent_m
    r = t.resolution_m / 2
    aspect = (y1 - y0) / max(x1 - x0, 1e-9)
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect) + 0.8))
    ax.imshow(rgb, origin="lower", extent=(x0 - r, x1 + r, y0 - r, y1 + r),
              interpolation="nearest")
    az, el = np.radians(views[:, 3]), np.radians(views[:, 4])
    arrow = 0.12 * max(x1 - x0, y1 - y0)
    # Arrow length ~ the horizontal part of the optical axis (nadir images: a dot).
    ax.quiver(views[:, 0], views[:, 1], np.sin(az) * np.cos(el) * arrow,
              np.cos(az) * np.cos(el) * arrow, angles="xy", scale_units="xy", scale=1,
              width=0.003, color="navy")
    ax.plot(views[:, 0], views[:, 1], "^", color="navy", ms=4)
    ax.set_xlim(x0 - r, x1 + r)
    ax.set_ylim(y0 - r, y1 + r)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{bundle.site.name}: {100 * score.functional_coverage:.2f} % reconstructable "
                 f"(green), {100 * score.coverage:.2f} % viewable (green + red)", fontsize=10)
    data = _figure_png(fig)
    plt.close(fig)
    return data


def _robustness_png(levels) -> bytes:
    """Fig. 10: percent reconstructable against +-k m / +-k deg noise."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = np.array([r.noise_m for r in levels])
    mean = np.array([r.functional_coverage_mean for r in levels]) * 100
    p5 = np.array([r.p5 for r in levels]) * 100
    p95 = np.array([r.p95 for r in levels]) * 100
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.fill_between(k, p5, p95, alpha=0.3, label="5-95 %")
    ax.plot(k, mean, "o-", label="mean")
    ax.set_xlabel("noise: +-k m and +-k deg")
    ax.set_ylabel("percent reconstructable")
    ax.legend()
    ax.grid(alpha=0.3)
    data = _figure_png(fig)
    plt.close(fig)
    return data


def _write_terrain_tif(bundle: SiteBundle, path: Path) -> None:
    """The planning height grid as a GeoTIFF in the site's CRS."""
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import from_origin

    t, f = bundle.site.terrain, bundle.frame
    ny, nx = t.height_m.shape
    r = t.resolution_m
    west = f.origin_e_m + t.x0_m - r / 2
    north = f.origin_n_m + t.y0_m + (ny - 0.5) * r
    tmp = path.with_name(path.name + ".tmp")
    with rasterio.open(tmp, "w", driver="GTiff", height=ny, width=nx, count=1,
                       dtype="float32", crs=CRS.from_wkt(f.crs_wkt),
                       transform=from_origin(west, north, r, r)) as ds:
        ds.write(t.height_m[::-1].astype("float32"), 1)
    tmp.replace(path)
