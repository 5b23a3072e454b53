"""The optimiser's flight-time estimate (planner/flighttime.py) against the mission's own
time model, and the budget that bounds the optimised plan by it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner import baselines, ga
from planner.flighttime import BudgetScorer, FlightModel, estimate_flight_s
from tests.helpers import rough_site


@pytest.fixture(scope="module")
def site():
    return rough_site(81, 12.0, 8.0)


def test_estimate_is_the_missions_model_on_a_line():
    from mission.build import VehicleConfig, leg_time_s, settle_time_s
    v = VehicleConfig()
    home = np.array([0.0, 0.0, 0.0])
    views = np.array([[10.0, 0.0, 30.0, 90.0, -90.0], [20.0, 0.0, 30.0, 270.0, -60.0],
                      [30.0, 0.0, 40.0, 0.0, -45.0]])
    above = np.array([0.0, 0.0, 30.0])
    want = leg_time_s(home, above, v)
    prev = above
    yaw, pitch = 90.0, -90.0
    for row in views:
        want += leg_time_s(prev, row[:3], v) + settle_time_s(yaw, pitch, row[3], row[4], v) \
            + v.photo_time_s
        prev, yaw, pitch = row[:3], row[3], row[4]
    back = np.array([0.0, 0.0, 40.0])
    want += leg_time_s(prev, back, v) + leg_time_s(back, home, v)
    got = estimate_flight_s(views, home, FlightModel())
    # the mission rounds holds to 0.01 s
    assert got == pytest.approx(want, abs=0.05)
    assert estimate_flight_s(views[::-1], home) == pytest.approx(got)  # its own order


def test_absent_images_cost_nothing_and_populations_match_plans(site):
    g = baselines.grid(site)
    home = site.home_enu_m
    padded = np.concatenate([g, np.full((3, 5), np.nan)])
    assert estimate_flight_s(padded, home) == pytest.approx(estimate_flight_s(g, home))
    pop = np.stack([g, padded[:len(g)]])
    assert np.allclose(estimate_flight_s(pop, home), estimate_flight_s(g, home))


def test_the_budget_bounds_the_optimised_plan(site):
    n = len(baselines.grid(site))
    home = site.home_enu_m
    params = ga.GAParams(population=10, max_generations=8, seed=2)
    free = ga.optimise(site, params, n_images=n)
    t_grid = estimate_flight_s(baselines.grid(site), home)
    t_free = estimate_flight_s(free.views, home)
    assert t_free > 1.1 * t_grid  # unbounded, the optimum flies longer than the grid
    sc = BudgetScorer(site.scorer(), home, 1.05 * t_grid)
    bounded = ga.optimise(site, params, n_images=n, scorer=sc)
    assert estimate_flight_s(bounded.views, home) <= 1.05 * t_grid * 1.01
    assert bounded.functional_coverage <= free.functional_coverage + 1e-9
    s = sc.score(bounded.views)
    assert s.fitness == pytest.approx(site.scorer().score(bounded.views).fitness
                                      - float(sc.penalty(bounded.views[None])[0]))


def test_the_bounded_plan_is_never_worse_than_the_grid(site):
    n = len(baselines.grid(site))
    home = site.home_enu_m
    g = baselines.grid(site)
    sc = BudgetScorer(site.scorer(), home, 1.0 * estimate_flight_s(g, home))
    res = ga.optimise(site, ga.GAParams(population=8, max_generations=4, seed=4), n_images=n,
                      scorer=sc)
    assert res.fitness >= sc.score(g).fitness - 1e-9
