"""Scoring reports over a site: the paper's Table 4 for any set of plans."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mission.errors import ConfigError
from mission.files.planfile import read_plans
from mission.site import SiteBundle, load_site
from planner import baselines

BASELINES = baselines.BASELINE_NAMES


def plan_name(name: str) -> str:
    """The one spelling of a plan name: ``noisy_grid`` (``noisy-grid`` is accepted)."""
    return name.strip().replace("-", "_")


def baseline_views(bundle: SiteBundle, name: str) -> np.ndarray:
    """Views (n, 5) of the baseline plan ``name`` (one of :data:`BASELINES`), at the
    grid's image count."""
    name = plan_name(name)
    if name not in BASELINES:
        raise ConfigError(f"plan {name!r} is unknown; use {', '.join(BASELINES)} or a "
                          f"PLAN.json")
    return baselines.baseline(bundle.site, name, seed=bundle.config.optimizer.seed)


def resolve_plans(bundle: SiteBundle, specs: list[str]) -> dict[str, np.ndarray]:
    """Plan specs (baseline names or plan-file paths) -> {name: views (n, 5)}."""
    plans: dict[str, np.ndarray] = {}
    for spec in specs:
        if plan_name(spec) in BASELINES:
            plans[plan_name(spec)] = baseline_views(bundle, spec)
        elif spec.endswith(".json") or Path(spec).exists():
            plans.update(read_plans(spec, bundle.frame))
        else:
            raise ConfigError(f"--plan {spec!r}: use {', '.join(BASELINES)} or a PLAN.json file")
    return plans


def score_plans(bundle: SiteBundle, specs: list[str]) -> dict:
    """Score each plan on the site: ``{"site": ..., "plans": {name: summary}}``.

    Each summary holds ``n_images``, ``coverage``, ``functional_coverage`` and
    ``fitness``, coverages as fractions 0-1.
    """
    scorer = bundle.site.scorer()
    plans = resolve_plans(bundle, specs)
    out = {}
    for name, views in plans.items():
        out[name] = scorer.score(views).summary()
    return {"site": site_summary(bundle), "plans": out}


def score(site_file: str | Path, specs: list[str]) -> dict:
    """``fly-plan score``: load the site and score the plans (default: the baselines)."""
    return score_plans(load_site(site_file), list(specs) or list(BASELINES))


def site_summary(bundle: SiteBundle) -> dict:
    """The site's entry of every report: terrain, survey, weights, origin."""
    s, t = bundle.site, bundle.site.terrain
    lon, lat = bundle.frame.origin_lonlat_deg
    return {
        "name": s.name, "terrain_points": t.n_points, "planning_resolution_m": t.resolution_m,
        "nodata_cells": t.n_nodata_cells, "roi_nodata_cells": t.n_roi_nodata_cells,
        "grid_agl_m": round(s.grid_agl_m, 3), "altitude_mode": s.altitude_mode,
        "max_range_m": round(s.max_range_m, 3),
        "max_gsd_m": s.survey.max_gsd_m, "occlusion": s.occlusion,
        "weights": {"coverage": s.weights.coverage, "functional": s.weights.functional,
                    "stereo": s.weights.stereo},
        "origin": {"lat_deg": lat, "lon_deg": lon},
    }
