"""Execution error models: fit, save, common random numbers, measured robustness, robust scoring."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner import baselines
from planner.errormodel import (ErrorModel, RobustScorer, residuals, robustness_measured)
from planner.errors import PlanError
from tests.helpers import make_site


def _model(seed=0, m=20, bias_up_m=-0.7):
    rng = np.random.default_rng(seed)
    r = np.column_stack([rng.normal(0, 0.8, m), rng.normal(0, 0.8, m),
                         rng.normal(bias_up_m, 0.3, m), rng.normal(0, 0.3, m),
                         rng.normal(0, 0.2, m)])
    return ErrorModel(r, "px4", ("test",))


def test_residuals_wrap_azimuth_and_check_shapes():
    e = np.array([[1.0, 2.0, 3.0, 359.0, -80.0]])
    p = np.array([[0.0, 0.0, 0.0, 1.0, -90.0]])
    assert np.allclose(residuals(e, p), [[1.0, 2.0, 3.0, -2.0, 10.0]])
    with pytest.raises(PlanError, match="same shape"):
        residuals(e, np.zeros((2, 5)))


def test_summary_and_round_trip():
    m = _model()
    s = m.summary()
    assert s["n_samples"] == 20 and s["autopilot"] == "px4"
    assert abs(s["axes"]["up_m"]["mean"] - np.mean(m.residuals_m_deg[:, 2])) < 1e-12
    back = ErrorModel.from_dict(m.as_dict())
    assert np.allclose(back.residuals_m_deg, m.residuals_m_deg, atol=1e-4)
    assert back.autopilot == "px4" and back.sources == ("test",)


@pytest.mark.parametrize("doc, match", [
    ({}, "not a fly-plan error model"),
    ({"kind": "fly-plan error model"}, "residuals"),
    ({"kind": "fly-plan error model", "residuals": [[1, 2, 3]]}, "shape"),
    ({"kind": "fly-plan error model", "residuals": [[0, 0, 0, 0, 0]]}, "at least 3"),
    ({"kind": "fly-plan error model", "residuals": [[0, 0, 0, 0, "x"]] * 3}, "residuals"),
    ({"kind": "fly-plan error model", "residuals": [[0, 0, 0, 0, float("nan")]] * 3}, "finite"),
])
def test_bad_models_are_one_line_errors(doc, match):
    with pytest.raises(PlanError, match=match):
        ErrorModel.from_dict(doc)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 12), st.integers(1, 6))
def test_common_random_numbers(seed, n, copies):
    """The same draws perturb every plan the same way; scale 0 changes nothing."""
    m = _model(seed % 97)
    rng = np.random.default_rng(seed)
    views = np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(20, 40, n),
                             rng.uniform(0, 360, n), rng.uniform(-85, -30, n)])
    d1 = m.draws(n, copies, seed=7)
    d2 = m.draws(n, copies, seed=7)
    a, b = d1.apply(views), d2.apply(views)
    assert a.shape == (copies, n, 5) and np.array_equal(a, b)
    assert np.allclose(d1.apply(views, 0.0), views[None])
    # Up offsets are exactly the draws' (positions are never folded).
    assert np.allclose(a[..., :3] - views[None, :, :3], d1.offsets_m_deg[..., :3])
    assert np.all(a[..., 4] <= 0.0) and np.all(a[..., 4] >= -90.0)


def test_robust_scorer_matches_its_definition(rough_terrain, canon):
    site = make_site(rough_terrain, canon, gsd_m=0.01, agl_m=(10.0, 60.0))
    scorer = site.scorer()
    grid = baselines.grid(site)
    model = _model(3)
    rs = RobustScorer(scorer, model, n_images=len(grid), copies=5, seed=2)
    cov, fc, fit = rs.score_population(grid[None])
    copies = model.draws(len(grid), 5, 2).apply(grid)
    c2, f2, _ = scorer.score_population(copies)
    assert np.isclose(cov[0], c2.mean()) and np.isclose(fc[0], f2.mean())
    assert np.isclose(fit[0], scorer.fitness_of(cov, fc)[0])
    p10 = RobustScorer(scorer, model, n_images=len(grid), copies=5, seed=2, statistic="p10")
    assert np.isclose(p10.score_population(grid[None])[1][0], np.percentile(f2, 10))
    # Detail scoring stays nominal.
    assert rs.score(grid).functional_coverage == scorer.score(grid).functional_coverage


def test_zero_error_model_is_the_nominal_scorer(rough_terrain, canon):
    site = make_site(rough_terrain, canon, gsd_m=0.01, agl_m=(10.0, 60.0))
    scorer = site.scorer()
    grid = baselines.grid(site)
    zero = ErrorModel(np.zeros((5, 5)))
    rs = RobustScorer(scorer, zero, n_images=len(grid), copies=3)
    assert np.allclose(rs.score_population(grid[None])[1], scorer.score_population(grid[None])[1])
    levels = robustness_measured(scorer, grid, _model(), scales=(0.0, 1.0, 3.0), draws=6)
    assert [lv.scale for lv in levels] == [0.0, 1.0, 3.0]
    assert levels[0].draws == 1 and levels[1].draws == 6
    assert levels[0].functional_coverage_mean == scorer.score(grid).functional_coverage


def test_robust_scorer_rejects_bad_settings(rough_terrain, canon):
    scorer = make_site(rough_terrain, canon).scorer()
    with pytest.raises(PlanError, match="statistic"):
        RobustScorer(scorer, _model(), 4, statistic="median")
    with pytest.raises(PlanError, match="copies"):
        RobustScorer(scorer, _model(), 4, copies=0)
