"""Genetic optimiser: each operator against its equation, determinism, clean-up."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from planner import ga
from planner.camera import preset
from tests.helpers import make_site, terrain_from_heights

BOUNDS = np.array([[-50, 50], [-40, 40], [10, 60], [0, 360 - 1e-9], [-90, -30]], float)


def plan(rng, n=6):
    return rng.uniform(BOUNDS[:, 0], BOUNDS[:, 1], (n, 5))


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31))
def test_crossover_children_are_convex_combinations(seed):
    rng = np.random.default_rng(seed)
    m, f = plan(rng), plan(rng)
    a, b = ga.blend_crossover(m, f, np.random.default_rng(seed + 1), p_pair=0.7)
    lin = [0, 1, 2, 4]
    lo, hi = np.minimum(m, f)[:, lin], np.maximum(m, f)[:, lin]
    for c in (a, b):
        assert np.all(c[:, lin] >= lo - 1e-9) and np.all(c[:, lin] <= hi + 1e-9)
    # Each variable: either copied, or the two children are r and 1-r blends (sum kept).
    assert np.allclose(a[:, lin] + b[:, lin], m[:, lin] + f[:, lin])
    # Azimuth: on the shorter arc between the parents.
    arc = np.abs((f[:, 3] - m[:, 3] + 180) % 360 - 180)
    for c in (a, b):
        d = np.abs((c[:, 3] - m[:, 3] + 180) % 360 - 180)
        assert np.all(d <= arc + 1e-9)


def test_crossover_probability_zero_copies_parents():
    rng = np.random.default_rng(0)
    m, f = plan(rng), plan(rng)
    a, b = ga.blend_crossover(m, f, rng, p_pair=0.0)
    assert np.array_equal(a, m) and np.array_equal(b, f)


def test_azimuth_blend_takes_the_short_way():
    m = np.array([[0, 0, 20, 350.0, -90]])
    f = np.array([[0, 0, 20, 10.0, -90]])
    for seed in range(20):
        a, _ = ga.blend_crossover(m, f, np.random.default_rng(seed), 1.0, p_var=1.0)
        assert a[0, 3] >= 350 or a[0, 3] <= 10


def test_mutation_exponent_eq6():
    assert ga.mutation_exponent(1, 200, 1.0) == 1.0
    assert ga.mutation_exponent(101, 200, 1.0) == pytest.approx(0.5)
    assert ga.mutation_exponent(101, 200, 2.0) == pytest.approx(0.25)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31), st.floats(0.0, 1.0))
def test_mutation_stays_in_bounds(seed, a):
    rng = np.random.default_rng(seed)
    p = plan(rng, 50)
    out = ga.mutate(p, BOUNDS, rng, 0.5, a)
    assert np.all(out >= BOUNDS[:, 0] - 1e-9) and np.all(out <= BOUNDS[:, 1] + 1e-9)


def test_mutation_spread_shrinks_as_generations_pass():
    rng = np.random.default_rng(1)
    p = np.tile(BOUNDS.mean(axis=1), (4000, 1))
    spreads = []
    for g in (1, 100, 190, 200):
        a = ga.mutation_exponent(g, 200, 1.0)
        out = ga.mutate(p, BOUNDS, np.random.default_rng(g), 1.0, a)
        spreads.append(np.abs(out - p)[:, 0].mean())
    assert spreads[0] > spreads[1] > spreads[2] > spreads[3]
    assert spreads[0] > 20 and spreads[3] < 1.0
    # a = 1: uniform over the bounds (the first generation explores everywhere).
    out = ga.mutate(p, BOUNDS, rng, 1.0, 1.0)
    assert abs(out[:, 0].mean()) < 2.0 and out[:, 0].std() == pytest.approx(100 / 12 ** 0.5,
                                                                            rel=0.05)


def test_convergence_eq8():
    assert not ga.converged([1.0] * 9, 5e-5, 10)
    assert ga.converged([1.0] * 10, 5e-5, 10)
    assert not ga.converged(list(np.linspace(1.0, 1.5, 12)), 5e-5, 10)


@pytest.fixture(scope="module")
def small_site():
    from planner.synthetic import fractal_noise
    h = 3.0 * fractal_noise((121, 121), 0.5, np.random.default_rng(2), beta=3.0)
    t = terrain_from_heights(h, 0.5, 15.0, margin=15.0)
    return make_site(t, preset("canon_a4000"), gsd_m=0.005)


def test_ga_is_deterministic_and_keeps_the_best(small_site):
    p = ga.GAParams(population=10, max_generations=8, seed=4)
    r1, r2 = ga.optimise(small_site, p), ga.optimise(small_site, p)
    assert np.array_equal(r1.views, r2.views) and r1.generations == r2.generations
    # Elitism: the best fitness never drops from one generation to the next.
    assert np.all(np.diff(r1.history_best) >= -1e-12)
    assert len(r1.history_mean) == r1.generations + 1
    r3 = ga.optimise(small_site, ga.GAParams(population=10, max_generations=8, seed=5))
    assert not np.array_equal(r1.views, r3.views)


def test_ga_stops_on_a_flat_history(small_site):
    r = ga.optimise(small_site, ga.GAParams(population=6, max_generations=300, seed=1,
                                            mutation=0.0, crossover=0.0))
    assert r.converged and r.generations < 300


def test_clean_up_drops_blind_and_buried_images(small_site):
    v = np.array([[0, 0, small_site.ground_ref_m + small_site.grid_agl_m, 0, -90.0],
                  [0, 0, small_site.ground_ref_m + 20, 0, 80.0],       # looks at the sky
                  [0, 0, small_site.terrain.height_at(0, 0) - 1, 0, -90.0]])  # buried
    out = ga.clean_up(small_site, v)
    assert len(out) == 1 and np.array_equal(out[0], v[0])


def test_initial_images_all_see_the_roi(small_site):
    rng = np.random.default_rng(0)
    pop = ga.initial_population(small_site, 8, ga.GAParams(population=6), rng,
                                small_site.bounds())
    seen = small_site.scorer(occlusion=False).points_seen_per_image(pop[3:].reshape(-1, 5))
    assert np.all(seen > 0)
