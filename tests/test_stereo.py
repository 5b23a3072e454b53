"""The stereo objective (planner/stereo.py): its pair term against a direct computation,
and what it must rank: converging pairs above coincident views, near views above far."""

import math

import numpy as np
import pytest

from planner import baselines, ga
from planner.camera import preset
from planner.scoring import Weights
from planner.stereo import StereoParams, StereoScorer
from tests.helpers import make_site, terrain_from_heights


@pytest.fixture(scope="module")
def site():
    x = np.arange(121) * 0.5
    heights = np.tile(np.where(x > 30, (x - 30) * 0.8, 0.0), (121, 1))  # a flat and a ramp
    t = terrain_from_heights(heights, 0.5, 20.0, margin=10.0)
    return make_site(t, preset("canon_a4000"))


def _direct(sc: StereoScorer, views: np.ndarray) -> np.ndarray:
    """h per point from the formula in the module docstring, pair by pair in Python."""
    pr, t = sc.params, sc.terrain
    lists = sc.nominal.image_lists(views)
    seen = [[] for _ in range(t.n_points)]
    for i in range(len(lists)):
        for p in lists.get(i)[0]:
            seen[p].append(i)
    d_max = sc.nominal.max_range_m
    h = np.zeros(t.n_points)
    for p, imgs in enumerate(seen):
        if len(imgs) < 2:
            continue
        pt, n = t.point_enu_m[p], t.normal_enu[p]
        rays = [(views[i, :3] - pt) for i in imgs]
        d = np.array([np.linalg.norm(r) for r in rays])
        u = [r / np.linalg.norm(r) for r in rays]
        c = np.array([max(0.0, float(x @ n)) for x in u])
        keep = np.argsort(-(c * np.maximum(0, 1 - d / d_max)), kind="stable")[:pr.m_best]
        vals = []
        for a in range(len(keep)):
            for b in range(a + 1, len(keep)):
                i, j = keep[a], keep[b]
                alpha = math.acos(min(1.0, max(-1.0, float(u[i] @ u[j]))))
                w1 = 1 / (1 + math.exp(-pr.k1 * (alpha - pr.alpha1_rad)))
                w3 = 1 - 1 / (1 + math.exp(-pr.k3 * (alpha - pr.alpha3_rad)))
                dl, ds = max(d[i], d[j]), min(d[i], d[j])
                w2 = max(0.0, 1 - dl / d_max)
                vals.append(w1 * w2 * w3 * min(c[i], c[j]) * (ds / dl) ** pr.gamma)
        h[p] = sum(sorted(vals, reverse=True)[:pr.k_best])
    return h


def test_kernel_matches_the_formula(site):
    sc = StereoScorer(site.scorer(), StereoParams(gamma=1.5, m_best=6, k_best=4))
    views = baselines.grid(site)[:14]
    got = sc.stereo(views).h
    want = _direct(sc, views)
    assert np.count_nonzero(want) > 100
    # The kernel tabulates w1 * w3 over cos(alpha): agreement to a part in a thousand.
    assert np.allclose(got, want, rtol=2e-3, atol=2e-4)


def test_coincident_views_rebuild_nothing_and_a_converging_pair_does(site):
    sc = StereoScorer(site.scorer())
    one = np.array([[0.0, 0.0, 30.0, 0.0, -90.0]] * 2)
    assert sc.stereo(one).completeness < 0.01  # w1(0) = sigmoid(-2 pi) only
    pair = np.array([[-5.0, 0.0, 30.0, 90.0, -80.0], [5.0, 0.0, 30.0, 270.0, -80.0]])
    s = sc.stereo(pair)
    assert s.completeness > 0.05 and s.mean_error_m is not None and s.mean_error_m < 0.1


def test_far_pairs_score_below_near_ones(site):
    sc = StereoScorer(site.scorer())
    near = np.array([[-4.0, -10.0, 20.0, 90.0, -70.0], [4.0, -10.0, 20.0, 270.0, -70.0]])
    far = near.copy()
    far[:, 2] = 40.0
    far[:, 0] *= 2.0
    hn, hf = sc.stereo(near), sc.stereo(far)
    both = (hn.h > 0) & (hf.h > 0)
    assert both.sum() > 20 and np.median(hn.h[both] / hf.h[both]) > 1.0


def test_stereo_weight_makes_the_optimiser_raise_predicted_completeness(site):
    w = Weights(coverage=1.0, functional=0.0, stereo=1.0)
    from dataclasses import replace
    s2 = replace(site, weights=w)
    obj = s2.objective()
    assert isinstance(obj, StereoScorer)
    params = ga.GAParams(population=8, max_generations=6, seed=3)
    res = ga.optimise(s2, params, n_images=10)
    first = obj.score_population(ga.initial_population(
        s2, 10, params, np.random.default_rng(3), s2.bounds()))[2].max()
    assert res.fitness >= first - 1e-9
    assert res.fitness == pytest.approx(obj.score(res.views).fitness)
    sc = obj.stereo(res.views)
    assert res.fitness == pytest.approx(res.coverage + sc.completeness, abs=1e-9)


def test_params_are_checked():
    from planner.errors import PlanError
    with pytest.raises(PlanError, match="tau"):
        StereoParams(tau=0.0)
    with pytest.raises(PlanError, match="m_best"):
        StereoParams(m_best=1)


def test_refiner_keeps_its_incremental_fitness_equal_to_a_full_score(site):
    from dataclasses import replace
    s2 = replace(site, weights=Weights(coverage=1.0, functional=0.5, stereo=1.0))
    obj = s2.objective()
    views = baselines.grid(s2)[:12]
    r = obj.refiner(s2, 1.0, 3.0)
    rng = np.random.default_rng(5)
    start = obj.score_population(views[None])[2][0]
    out = r.refine(views, 4, rng)
    full = obj.score_population(out[None])[2][0]
    assert r.fitness == pytest.approx(full, abs=1e-9)
    assert full >= start - 1e-12
    assert not np.array_equal(out, views)  # some move was kept


def test_refiner_with_fixed_photos_scores_them_with_the_plan(site):
    from dataclasses import replace
    s2 = replace(site, weights=Weights(coverage=1.0, functional=0.0, stereo=1.0))
    obj = s2.objective()
    g = baselines.grid(s2)
    fixed, views = g[:6], g[6:14]
    r = obj.refiner(s2, 1.0, 3.0, fixed)
    out = r.refine(views, 3, np.random.default_rng(2))
    assert np.array_equal(out.shape, views.shape)
    full = obj.score_population(np.concatenate([fixed, out])[None])[2][0]
    assert r.fitness == pytest.approx(full, abs=1e-9)
