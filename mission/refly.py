"""A re-fly: the photos the executed flight still needs, optimised around those it took.

The optimiser scores each candidate together with the photos already taken, so only the
points not yet functionally covered earn fitness; it is seeded with the planned photos
that were not taken (when the plan is known) or the grid.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from mission.errors import ConfigError
from mission.rescore import match_poses
from planner import baselines, ga
from planner.site import Site

MIN_REFLY_IMAGES = 3  # fewer photos than this cannot be matched to each other


def not_taken(executed: np.ndarray, planned: np.ndarray) -> np.ndarray:
    """The planned views (m, 5) that no executed view (n, 5) matches."""
    taken = {p for _, p in match_poses(executed, planned)}
    return planned[[k for k in range(len(planned)) if k not in taken]]


def refly_image_count(site: Site, functional_coverage: float, missing: np.ndarray | None,
                      n_images: int | None = None) -> int:
    """Photos in the re-fly: ``n_images`` when given, else the planned photos not taken,
    else the grid's count times the share not reconstructable (at least three)."""
    if n_images is None:
        if missing is not None and len(missing):
            n_images = len(missing)
        else:
            n_grid = len(baselines.grid(site))
            n_images = math.ceil(n_grid * (1.0 - functional_coverage))
        n_images = max(MIN_REFLY_IMAGES, n_images)
    if n_images < 1:
        raise ConfigError(f"--images {n_images}: must be >= 1")
    return n_images


def optimise_refly(site: Site, params: ga.GAParams, executed: np.ndarray, n_images: int,
                   missing: np.ndarray | None, min_clearance_m: float,
                   progress: Callable[[int, float, float], None] | None = None) -> ga.GAResult:
    """The optimiser's re-fly: ``n_images`` views scored together with ``executed``."""
    return ga.optimise(site, params, n_images=n_images, progress=progress,
                       min_clearance_m=min_clearance_m, fixed_views=executed,
                       seed_views=missing)
