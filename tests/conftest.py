"""Shared fixtures: tiny synthetic terrains built directly in the local frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from planner.camera import preset
from planner.site import Site, Survey
from planner.terrain import dem_from_array, make_terrain

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def shared(*parts: str) -> Path:
    """Path under ../shared/data, skipping the test when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} is absent (the shared data folder is not beside the repo)")
    return p


def terrain_from_heights(heights: np.ndarray, res: float, roi_half: float, margin: float = 5.0):
    """Terrain of a south-to-north height grid centred on the origin, square ROI."""
    ny, nx = heights.shape
    dem = dem_from_array(heights, -nx * res / 2, -ny * res / 2, res, "", "test")
    roi = np.array([[-roi_half, -roi_half], [roi_half, -roi_half], [roi_half, roi_half],
                    [-roi_half, roi_half]])
    return make_terrain(dem, roi, (0.0, 0.0), res, margin)


@pytest.fixture(scope="session")
def flat_terrain():
    return terrain_from_heights(np.zeros((121, 121)), 0.5, 25.0)


@pytest.fixture(scope="session")
def wall_terrain():
    """Flat ground with a 10 m high, 2 m thick wall along x = 0."""
    res = 0.5
    h = np.zeros((121, 121))
    x = (np.arange(121) - 60) * res
    h[:, np.abs(x) < 1.0] = 10.0
    return terrain_from_heights(h, res, 25.0)


@pytest.fixture(scope="session")
def rough_terrain():
    from planner.synthetic import fractal_noise
    rng = np.random.default_rng(5)
    h = 4.0 * fractal_noise((161, 161), 0.5, rng, beta=3.0)
    return terrain_from_heights(h, 0.5, 30.0)


@pytest.fixture(scope="session")
def canon():
    return preset("canon_a4000")


def make_site(terrain, camera, gsd_m=0.01, **kw) -> Site:
    survey = Survey(gsd_m=gsd_m, max_gsd_m=kw.pop("max_gsd_m", 1.5 * gsd_m), **kw)
    return Site("test", terrain, camera, survey, np.array([0.0, 0.0, 0.0]))
