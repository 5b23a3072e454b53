"""``fly-plan plan``: the baselines (grid, noisy grid, arc, tilted double grid, 5-way
oblique) and the optimised plan at the same image count, reports and maps.

Everything is computed first and written last, each file through a temporary name, so
that an error or an interrupt leaves no half-written output.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Callable

import numpy as np

from flyplan import interrupts
from flyplan.actions.score import site_summary
from flyplan.reports.figures import coverage_png, measured_robustness_png, robustness_png
from flyplan.reports.markdown import plan_markdown
from mission.errors import ConfigError, InputFileError
from mission.build import Mission, MissionSafetyError, build_mission
from mission.encode import raw_items
from mission.files.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic
from mission.files.exports import write_exports
from mission.files.planfile import images_to_json
from mission.site import SiteBundle, load_site
from planner import baselines, ga
from planner.errormodel import ErrorModel, robustness_measured
from planner.errors import PlanError
from planner.multistart import MultiStartResult, optimise_best_of
from planner.robustness import robustness
from planner.robustrefine import RobustRefineParams, RobustRefineResult, refine_robust
from planner.flighttime import BudgetScorer, FlightModel, estimate_flight_s
from planner.stereo import StereoScorer

PLAN_ORDER = (*baselines.BASELINE_NAMES, "optimized")
# Baselines that also come at their own count from the survey's overlaps (--natural-counts),
# each beside the optimiser run at that count.
NATURAL_BASELINES = ("double_grid", "five_way")


def natural_names(baseline: str) -> tuple[str, str]:
    """The plan names of ``baseline`` at its natural count and of the optimum at it."""
    return f"{baseline}_natural", f"optimized_{baseline}_natural"


def known_plan_kinds() -> list[str]:
    """Every plan name ``fly-plan plan`` writes (with an error model and natural counts)."""
    return [*PLAN_ORDER, "robust", *(n for b in NATURAL_BASELINES for n in natural_names(b))]


def is_plan_kind(name: str) -> bool:
    return name in known_plan_kinds()
Progress = Callable[[int, float, float], None]


@dataclass(frozen=True)
class MissionOutcome:
    """A plan's mission, or why it is refused (the safety check's message)."""

    mission: Mission | None
    refused: str | None = None


def ga_params(bundle: SiteBundle) -> ga.GAParams:
    """The optimiser's parameters: the planner's GAParams, as the site file sets them."""
    return bundle.config.optimizer



def make_mission(bundle: SiteBundle, views: np.ndarray) -> Mission:
    """The safety-checked mission of views (n, 5) in tour order; raises
    :class:`mission.build.MissionSafetyError` when it is unsafe."""
    s = bundle.site
    return build_mission(views, bundle.frame, s.terrain, s.home_enu_m, bundle.home_alt_amsl_m,
                         bundle.config.vehicle, s.bounds()[:2])


def try_mission(bundle: SiteBundle, views: np.ndarray) -> MissionOutcome:
    """:func:`make_mission`, with a refusal kept as the outcome (every plan is reported,
    the unsafe ones too)."""
    try:
        return MissionOutcome(make_mission(bundle, views))
    except MissionSafetyError as exc:
        return MissionOutcome(None, str(exc))


def mission_summary(outcome: MissionOutcome) -> dict:
    """report.json's ``mission`` entry of a plan."""
    m = outcome.mission
    if m is None:
        return {"refused": outcome.refused, "mission_items": 0, "sorties": 0,
                "flight_time_s": None, "min_clearance_m": None, "max_agl_m": None}
    return {"refused": None, "mission_items": sum(len(raw_items(m, srt)) for srt in m.sorties),
            "sorties": len(m.sorties), "flight_time_s": round(m.flight_time_s, 1),
            "min_clearance_m": round(m.min_clearance_found_m, 2),
            "max_agl_m": round(m.max_agl_found_m, 2), "autopilot": m.vehicle.autopilot,
            "terrain_following": terrain_following_summary(m)}


def terrain_following_summary(m: Mission) -> dict:
    """The photo legs as flown: how many, how many needed pass-through waypoints and how
    many in all, the lowest and highest clearance along them (flown and straight), and
    each followed leg."""
    v, legs = m.vehicle, m.legs
    out = {"band_m": [v.min_clearance_m, v.max_agl_m], "legs": len(legs),
           "legs_followed": sum(1 for leg in legs if leg.waypoints_added),
           "waypoints_added": m.waypoints_added}
    if legs:
        out.update({
            "min_clearance_m": round(min(leg.min_clearance_m for leg in legs), 2),
            "max_agl_m": round(max(leg.max_agl_m for leg in legs), 2),
            "straight_min_clearance_m": round(min(leg.straight_min_clearance_m for leg in legs),
                                              2),
            "straight_max_agl_m": round(max(leg.straight_max_agl_m for leg in legs), 2)})
    out["followed"] = [leg.as_dict() for leg in legs if leg.waypoints_added]
    return out


def order_by_tour(home_enu_m: np.ndarray, views: np.ndarray, time_limit_s: float = 60.0,
                  bundle: SiteBundle | None = None):
    """Views (n, 5) reordered along the shortest closed 3D tour from home, and the tour.

    Node 0 is home (on the ground); the tour's length is in metres. With the site's
    ``bundle``, a leg costs the length of its path inside the vehicle's band above the
    raw DEM (:func:`planner.legcost.terrain_following_matrix`): the tour avoids legs that
    would dive into a valley or climb a ridge between photos where another order does not.
    """
    from planner.tsp import euclidean_matrix, solve_tsp

    pts = np.vstack([np.asarray(home_enu_m, float)[None, :3], views[:, :3]])
    dist = euclidean_matrix(pts) if bundle is None else leg_matrix(bundle, pts)
    tour = solve_tsp(dist, start=0, time_limit_s=time_limit_s)
    return views[tour.order[1:] - 1], tour


def leg_matrix(bundle: SiteBundle, pts: np.ndarray) -> np.ndarray:
    """(n, n) terrain-following leg lengths between points (n, 3) on the site's raw DEM,
    inside [min_clearance_m, max_agl_m]; from and to home (node 0) the straight lengths,
    as the take-off climbs vertically and the return flies at its own height."""
    from planner.legcost import terrain_following_matrix
    from planner.tsp import euclidean_matrix

    v, g = bundle.config.vehicle, bundle.site.terrain.raw_grid
    dist = terrain_following_matrix(pts, g.height_m, g.x0_m, g.y0_m, g.resolution_m,
                                    (v.min_clearance_m, v.max_agl_m))
    straight = euclidean_matrix(pts)
    dist[0, :], dist[:, 0] = straight[0, :], straight[:, 0]
    return dist


@contextmanager
def timed(timings: dict[str, float], name: str):
    """Add the seconds spent in the ``with`` block to ``timings[name]``."""
    t0 = time.perf_counter()
    try:
        yield
    finally:
        timings[name] = round(timings.get(name, 0.0) + time.perf_counter() - t0, 3)


ROBUST = RobustRefineParams()  # the robust refinement's copies, rounds and steps
UNDER_MODEL_DRAWS = 200  # fresh draws that score a finished plan under the error model


def load_error_model(path: str | Path) -> ErrorModel:
    """An ``error_model.json`` (or a ``rescore.json`` holding one); one line when not."""
    import json
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputFileError(f"--error-model {path}: no such file") from None
    except (OSError, ValueError) as exc:
        raise InputFileError(f"--error-model {path}: not JSON ({exc.__class__.__name__})"
                             ) from None
    try:
        return ErrorModel.from_dict(doc.get("error_model", doc) if isinstance(doc, dict)
                                    else doc)
    except PlanError as exc:
        raise ConfigError(f"--error-model {path}: {exc}") from None


def nominal_optimum(bundle: SiteBundle, params: ga.GAParams | None = None,
                    progress: Progress | None = None, starts: int | None = None,
                    n_images: int | None = None) -> MultiStartResult:
    """The optimised plan: the best of the site file's ``optimizer.starts`` independent
    optimiser runs (default :data:`planner.multistart.DEFAULT_STARTS`) at the site's image
    count (start 0 is the single run of ``params``, default the site file's), so the plan is
    never below that run's fitness and varies less from seed to seed
    (:mod:`planner.multistart`). The robust optimum starts from it. ``starts``: another
    count (benchmarks/robust.py --starts); ``n_images``: another image count (a natural
    count's comparison)."""
    site = bundle.site
    n = n_images or site.survey.n_images or len(baselines.grid(site))
    budget = flight_budget(bundle)
    return optimise_best_of(site, ga_params(bundle) if params is None else params,
                            bundle.config.optimizer_starts if starts is None else starts,
                            progress, n_images=n,
                            min_clearance_m=bundle.config.vehicle.min_clearance_m,
                            scorer=None if budget is None else BudgetScorer(
                                site.objective(), site.home_enu_m, budget["budget_s"],
                                flight_model(bundle)))


def flight_model(bundle: SiteBundle) -> FlightModel:
    """The vehicle's rates for the optimiser's flight-time estimate."""
    v = bundle.config.vehicle
    return FlightModel(v.cruise_speed_m_s, v.climb_rate_m_s, v.descent_rate_m_s,
                       v.yaw_rate_deg_s, v.gimbal_rate_deg_s, v.settle_time_s,
                       v.photo_time_s, v.gimbal == "three_axis")


def flight_budget(bundle: SiteBundle, optimised: np.ndarray | None = None) -> dict | None:
    """``optimizer.flight_time_budget`` in seconds: the multiple of the grid's estimated
    flight time (planner.flighttime), with the optimised plan's estimate when given;
    None without a budget."""
    factor = bundle.config.flight_time_budget
    if factor is None:
        return None
    model, home = flight_model(bundle), bundle.site.home_enu_m
    grid_s = estimate_flight_s(baselines.grid(bundle.site), home, model)
    out = {"factor": factor, "grid_estimate_s": round(grid_s, 1),
           "budget_s": round(factor * grid_s, 1)}
    if optimised is not None:
        out["optimized_estimate_s"] = round(estimate_flight_s(optimised, home, model), 1)
    return out


def robust_optimum(bundle: SiteBundle, model: ErrorModel, nominal_views: np.ndarray,
                   progress: Progress | None = None, g0: int = 0,
                   params: RobustRefineParams | None = None) -> RobustRefineResult:
    """The nominal optimum refined image by image on its expected fitness over
    :data:`ROBUST` perturbed copies (common random numbers: every move is judged on the
    same draws), then cleaned up as the optimiser's. ``progress`` gets one call a round,
    numbered on from the optimiser's last generation ``g0``. ``params``: other settings
    than :data:`ROBUST` with the site's seed (benchmarks/robust.py's seeds and control)."""
    if params is None:
        params = replace(ROBUST, seed=bundle.config.optimizer.seed)
    report = None
    if progress is not None:
        def report(r: int, fit: float, _fc: float) -> None:
            progress(g0 + r, fit, fit)
    rr = refine_robust(bundle.site, nominal_views, model, params, progress=report)
    views = ga.clean_up(bundle.site, rr.views, bundle.config.vehicle.min_clearance_m)
    return replace(rr, views=views)


def under_model(scorer, views: np.ndarray, model: ErrorModel, seed: int) -> dict:
    """Functional coverage of ``views`` over fresh draws of the model (not the optimiser's)."""
    d = model.draws(len(views), UNDER_MODEL_DRAWS, seed + 7919)
    fc = scorer.score_population(d.apply(views))[1]
    return {"functional_coverage_mean": round(float(fc.mean()), 6),
            "p10": round(float(np.percentile(fc, 10)), 6), "draws": UNDER_MODEL_DRAWS}


def natural_plans(bundle: SiteBundle, progress: Progress | None = None) -> dict:
    """Each of :data:`NATURAL_BASELINES` at its own count from the survey's overlaps and
    the optimum at that count (best of the site's starts): {name: views (n, 5)}."""
    site, out = bundle.site, {}
    for name in NATURAL_BASELINES:
        base_name, opt_name = natural_names(name)
        views = getattr(baselines, name)(site, natural=True)
        out[base_name] = views
        out[opt_name] = nominal_optimum(bundle, progress=progress,
                                        n_images=len(views)).best.views
    return out


def compute_plans(bundle: SiteBundle, progress: Progress | None = None,
                  timings: dict[str, float] | None = None,
                  error_model: ErrorModel | None = None, natural_counts: bool = False
                  ) -> dict:
    """Every plan (:data:`PLAN_ORDER`), their scores, tours and missions, the optimiser's record and the
    robustness curve; ``timings`` (when given) gets the seconds of each stage. With an
    ``error_model``, also the robust optimum, every plan scored under the model and the
    robustness curve under the measured error. With ``natural_counts``, also
    :func:`natural_plans`."""
    site, opt = bundle.site, bundle.config.optimizer
    timings = timings if timings is not None else {}
    with timed(timings, "ga"):
        grid = baselines.grid(site)
        starts = nominal_optimum(bundle, progress=progress)
        result = starts.best
    views = {name: baselines.baseline(site, name, opt.seed, n_images=len(grid))
             for name in baselines.BASELINE_NAMES}
    views["optimized"] = result.views
    computed: dict = {"ga": result, "ga_starts": starts}
    if error_model is not None:
        with timed(timings, "robust_refine"):
            computed["robust_refine"] = robust_optimum(bundle, error_model, result.views,
                                                       progress, starts.generations_total)
        views["robust"] = computed["robust_refine"].views
    if natural_counts:
        with timed(timings, "natural_counts"):
            views.update(natural_plans(bundle, progress))
    names = list(views)
    tours = {}
    with timed(timings, "tours"):
        for name in names:
            views[name], tours[name] = order_by_tour(site.home_enu_m, views[name],
                                                     bundle.config.tsp_time_limit_s, bundle)
    scorer = site.scorer()
    objective = site.objective()  # each plan's fitness is the optimiser's
    scores = {name: objective.score(v) for name, v in views.items()}
    stereo = StereoScorer(scorer)
    computed["stereo"] = {name: stereo.stereo(v) for name, v in views.items()}
    with timed(timings, "robustness"):
        computed["robustness"] = robustness(scorer, result.views, seed=opt.seed)
        if error_model is not None:
            computed["error_model"] = error_model
            computed["under_model"] = {name: under_model(scorer, v, error_model, opt.seed)
                                       for name, v in views.items()}
            computed["robustness_measured"] = {
                name: robustness_measured(scorer, views[name], error_model, seed=opt.seed)
                for name in ("optimized", "robust")}
    with timed(timings, "missions"):
        missions = {name: try_mission(bundle, views[name]) for name in names}
    computed.update({"views": views, "scores": scores, "tours": tours, "missions": missions})
    return computed


def home_lla(bundle: SiteBundle) -> dict:
    """Home (the site's take-off point) in WGS84: lat_deg, lon_deg, alt_amsl_m."""
    lon, lat = bundle.frame.enu2lonlat(*bundle.site.home_enu_m[:2])
    return {"lat_deg": float(lat), "lon_deg": float(lon),
            "alt_amsl_m": float(bundle.home_alt_amsl_m)}


def plan_document(bundle: SiteBundle, plans: dict[str, np.ndarray]) -> dict:
    """plan.json: the site (summary, file, frame), home, and each plan's images."""
    frame = bundle.frame
    return {
        "site": {**site_summary(bundle), "file": str(bundle.config.path),
                 "frame": {"crs_wkt": frame.crs_wkt, "origin_e_m": frame.origin_e_m,
                           "origin_n_m": frame.origin_n_m}},
        "home": home_lla(bundle),
        "plans": {name: {"images": images_to_json(v, frame)} for name, v in plans.items()},
    }


def _rounded(d: dict) -> dict:
    return {k: round(v, 6) if isinstance(v, float) else v for k, v in d.items()}


def _plan_entry(computed: dict, name: str) -> dict:
    tour = computed["tours"][name]
    return {**computed["scores"][name].summary(),
            **_rounded(computed["stereo"][name].summary()),
            "tour_length_m": round(tour.length_m, 3),
            "tour_optimal": tour.optimal, "tour_gap": round(tour.gap, 6),
            "tour_seconds": round(tour.seconds, 3),
            "mission": mission_summary(computed["missions"][name])}


def plan_report(bundle: SiteBundle, computed: dict, timings: dict[str, float]) -> dict:
    """report.json of ``fly-plan plan``."""
    res = computed["ga"]
    return {
        "site": site_summary(bundle), "home": home_lla(bundle),
        "autopilot": bundle.config.vehicle.autopilot,
        "plans": {name: _plan_entry(computed, name) for name in computed["views"]},
        "optimizer": {"generations": res.generations, "converged": res.converged,
                      "stop_reason": res.stop_reason,
                      "seconds": round(res.seconds, 3), "images_dropped": res.n_dropped,
                      "starts": computed["ga_starts"].as_dict(),
                      "history_best": [round(x, 6) for x in res.history_best],
                      "history_mean": [round(x, 6) for x in res.history_mean],
                      "flight_time_budget": flight_budget(bundle, computed["views"]["optimized"])},
        "robustness": [r.as_dict() for r in computed["robustness"]],
        **_robust_report(computed),
        "timings_s": timings,
    }


def _robust_report(computed: dict) -> dict:
    """report.json's error-model part: the model, the robust optimiser's record, every plan
    under the model, the measured robustness curves and what the robust plan gives up."""
    if "error_model" not in computed:
        return {}
    res, under = computed["robust_refine"], computed["under_model"]
    nominal = {k: computed["scores"][k].functional_coverage for k in ("optimized", "robust")}
    return {
        "error_model": computed["error_model"].summary(),
        "robust_optimizer": {
            "method": "nominal optimum refined on the expected fitness over the copies",
            "rounds": res.rounds, "stop_reason": res.stop_reason,
            "seconds": round(res.seconds, 3), "copies": res.copies, "image_passes": res.passes,
            "max_nominal_loss": ROBUST.max_nominal_loss,
            "expected_functional_coverage_start": round(res.expected_fc_start, 6),
            "expected_functional_coverage": round(res.expected_fc, 6),
            "images_dropped": int(len(computed["views"]["optimized"]) - len(res.views))},
        "under_error_model": under,
        "robust_vs_nominal": {
            "gain_under_model": round(under["robust"]["functional_coverage_mean"]
                                      - under["optimized"]["functional_coverage_mean"], 6),
            "loss_nominal": round(nominal["optimized"] - nominal["robust"], 6)},
        "robustness_measured": {name: [lv.as_dict() for lv in levels]
                                for name, levels in computed["robustness_measured"].items()},
    }


def roi_lonlat_deg(bundle: SiteBundle) -> np.ndarray:
    """The ROI polygon (k, 2) as lon, lat degrees, for the exports."""
    return np.stack(bundle.frame.enu2lonlat(*bundle.site.terrain.roi_enu_m.T), axis=1)


def write_outputs(bundle: SiteBundle, computed: dict, out_dir: Path,
                  timings: dict[str, float] | None = None) -> dict:
    """Write plan.json, report.json, report.md, coverage.png, robustness.png, terrain.tif
    and the optimised plan's mission files; returns the report."""
    timings = timings if timings is not None else {}
    views, scores = computed["views"], computed["scores"]
    with interrupts.computing("rendering the figures"), timed(timings, "figures"):
        png_cov = coverage_png(bundle, views["optimized"], scores["optimized"], "optimized")
        png_rob = robustness_png(computed["robustness"], bundle.site.name, "optimized")
    report = plan_report(bundle, computed, timings)
    with interrupts.committing():  # a Ctrl-C here waits: the new set of files is whole
        out_dir.mkdir(parents=True, exist_ok=True)
        write_bytes_atomic(out_dir / "coverage.png", png_cov)
        write_bytes_atomic(out_dir / "robustness.png", png_rob)
        if "robustness_measured" in computed:
            write_bytes_atomic(out_dir / "robustness_measured.png", measured_robustness_png(
                computed["robustness_measured"], bundle.site.name))
        write_terrain_tif(bundle, out_dir / "terrain.tif")
        optimised = computed["missions"]["optimized"].mission
        if optimised is not None:
            write_exports(optimised, out_dir, bundle.site.name, roi_lonlat_deg(bundle))
        write_json_atomic(out_dir / "plan.json", plan_document(bundle, views))
        write_text_atomic(out_dir / "report.md", plan_markdown(report))
        write_json_atomic(out_dir / "report.json", report)
    return report


def plan_site(bundle: SiteBundle, out_dir: str | Path, progress: Progress | None = None,
              timings: dict[str, float] | None = None,
              error_model: ErrorModel | None = None, natural_counts: bool = False) -> dict:
    """Compute the plans of :data:`PLAN_ORDER` (with an ``error_model`` the robust optimum too) and
    write every output into ``out_dir``; returns the report (``timings_s``: the seconds of
    each stage, those already in ``timings`` included)."""
    timings = dict(timings or {})
    with interrupts.computing():
        computed = compute_plans(bundle, progress, timings, error_model, natural_counts)
    return write_outputs(bundle, computed, Path(out_dir), timings)


def default_out_dir(bundle: SiteBundle) -> Path:
    """``out/<site name>``: where plan and fly write without ``--out``."""
    return Path("out") / bundle.site.name


def plan(site_file: str | Path, out_dir: str | Path | None = None,
         progress: Progress | None = None,
         error_model_file: str | Path | None = None, natural_counts: bool = False
         ) -> tuple[dict, Path]:
    """``fly-plan plan``: load the site (and the error model), plan, write; returns the
    report and the folder."""
    t0 = time.perf_counter()
    with interrupts.computing("loading the site"):
        model = load_error_model(error_model_file) if error_model_file is not None else None
        bundle = load_site(site_file)
    timings = {"load": round(time.perf_counter() - t0, 3)}
    out = Path(out_dir) if out_dir is not None else default_out_dir(bundle)
    return plan_site(bundle, out, progress, timings, model, natural_counts), out


def write_terrain_tif(bundle: SiteBundle, path: Path) -> None:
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

