"""Shared fixtures: tiny synthetic terrains built directly in the local frame."""

from __future__ import annotations

import numpy as np
import pytest

from planner.camera import preset
# The helpers live in tests/helpers.py; the names below stay importable from conftest
# until every branch written before the move has merged (tests import tests.helpers).
from tests.helpers import REPO, SHARED_DATA, make_site, shared, terrain_from_heights  # noqa: F401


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


@pytest.fixture(scope="session")
def planned_demo(tmp_path_factory):
    """The small demo site (tests.helpers.small_demo), planned once: (site file, plan
    folder). Copy the folder (shutil.copytree) to fly it: the flight re-uses the plan
    (any autopilot: run_flight's ``autopilot=`` does not change the plan's fingerprint)."""
    from flyplan.actions.fly import plan_or_reuse
    from mission.site import load_site
    from tests.helpers import small_demo
    tmp = tmp_path_factory.mktemp("planned_demo")
    site = small_demo(tmp)
    plan_or_reuse(load_site(site), tmp / "out")
    return site, tmp / "out"
