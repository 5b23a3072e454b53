"""The genetic view-plan optimiser of Martin et al. (2016), §2.1.4.

A plan is n images x (east_m, north_m, up_m, azimuth_deg, elevation_deg), inside the
site's bounds (:meth:`planner.site.Site.bounds`). One generation:

1. random parent selection (mother and father drawn uniformly, not a tournament);
2. blend crossover (Eqs. 4-5): per image pair with probability ``crossover``, each of the
   five variables joins with probability 0.5, children r*m + (1-r)*f and (1-r)*m + r*f
   with r ~ U(0, 1) per variable. Azimuth blends along the shorter arc (the convex
   combination on the circle), so that 350 and 10 degrees give north, not south;
3. dynamic non-uniform mutation (Eqs. 6-7): each variable with probability ``mutation``,
   a = (1 - (g-1)/G)^alpha, G = ``max_generations``;
4. elitism: the worst 25 % of the children are replaced by the best 25 % of the parents;
5. convergence (Eq. 8): |a_c - m| / a_c < 5e-5, a_c the mean fitness of this generation,
   m the mean of the last ten generation means, or the generation cap.

The initial population is half perturbed grids (+-5 m, +-5 deg) and half random plans
whose every image was re-drawn until it sees at least one ROI point. The best plan is
cleaned up at the end: images that see nothing or sit under the terrain are dropped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from planner import baselines
from planner.errors import PlanError
from planner.site import Site


@dataclass(frozen=True)
class GAParams:
    """Table 1 defaults of the paper; ``tolerance`` and ``window`` are Eq. 8's."""

    population: int = 30
    crossover: float = 0.7
    mutation: float = 0.05
    dynamic_alpha: float = 1.0
    max_generations: int = 200
    seed: int = 1
    tolerance: float = 5e-5
    window: int = 10
    seed_noise_m: float = 5.0
    seed_noise_deg: float = 5.0
    elite_fraction: float = 0.25


@dataclass(frozen=True, eq=False)
class GAResult:
    """The best plan (cleaned, (k, 5)), its scores, and the history per generation."""

    views: np.ndarray
    fitness: float
    coverage: float
    functional_coverage: float
    history_best: np.ndarray
    history_mean: np.ndarray
    generations: int
    converged: bool
    seconds: float
    n_dropped: int


def blend_crossover(mother: np.ndarray, father: np.ndarray, rng: np.random.Generator,
                    p_pair: float, p_var: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Two children (n, 5) of two parents (n, 5), Eqs. 4-5 (azimuth on the circle)."""
    n = len(mother)
    pair = rng.random(n) < p_pair
    join = pair[:, None] & (rng.random((n, 5)) < p_var)
    r = rng.random((n, 5))
    delta = father - mother
    delta[:, 3] = (delta[:, 3] + 180.0) % 360.0 - 180.0  # shorter arc
    a = np.where(join, mother + (1.0 - r) * delta, mother)  # r*m + (1-r)*f
    b = np.where(join, mother + r * delta, father)          # (1-r)*m + r*f
    a[:, 3] %= 360.0
    b[:, 3] %= 360.0
    return a, b


def mutation_exponent(generation: int, max_generations: int, alpha: float) -> float:
    """Eq. 6: a = (1 - (g - 1) / G)^alpha, generation g counted from 1."""
    return max(0.0, 1.0 - (generation - 1) / max_generations) ** alpha


def mutate(plan: np.ndarray, bounds: np.ndarray, rng: np.random.Generator, p: float,
           a: float) -> np.ndarray:
    """Eq. 7 on each variable with probability ``p``; stays inside ``bounds`` (5, 2)."""
    out = plan.copy()
    lo, hi = bounds[:, 0], bounds[:, 1]
    x = np.clip(out, lo, hi)
    hit = rng.random(out.shape) < p
    r = rng.uniform(lo, hi, out.shape)
    down = lo + np.maximum(r - lo, 0.0) ** a * np.maximum(x - lo, 0.0) ** (1.0 - a)
    up = hi - np.maximum(hi - r, 0.0) ** a * np.maximum(hi - x, 0.0) ** (1.0 - a)
    new = np.where(r <= x, down, up)
    out[hit] = new[hit]
    return out


def converged(means: list[float], tolerance: float, window: int) -> bool:
    """Eq. 8 over the generation means so far."""
    if len(means) < window:
        return False
    a_c = means[-1]
    m = float(np.mean(means[-window:]))
    return a_c != 0 and abs(a_c - m) / abs(a_c) < tolerance


def _fit_count(views: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``views`` trimmed (evenly) or padded (with repeats) to n rows."""
    if len(views) == n:
        return views.copy()
    if len(views) > n:
        return views[np.linspace(0, len(views) - 1, n).round().astype(int)].copy()
    extra = views[rng.integers(0, len(views), n - len(views))]
    return np.concatenate([views, extra])


def random_plan(site: Site, n: int, rng: np.random.Generator, bounds: np.ndarray,
                max_rounds: int = 200) -> np.ndarray:
    """n random images, each re-drawn until it sees at least one ROI point."""
    sc = site.scorer(occlusion=False)
    plan = rng.uniform(bounds[:, 0], bounds[:, 1], (n, 5))
    for _ in range(max_rounds):
        blind = sc.points_seen_per_image(plan) == 0
        if not blind.any():
            return plan
        plan[blind] = rng.uniform(bounds[:, 0], bounds[:, 1], (int(blind.sum()), 5))
    raise PlanError(f"no random image sees the ROI after {max_rounds} draws: check agl_m, "
                    f"elevation_deg and max_gsd_m")


def initial_population(site: Site, n: int, params: GAParams, rng: np.random.Generator,
                       bounds: np.ndarray, seed_views: np.ndarray | None = None) -> np.ndarray:
    """(P, n, 5): half perturbed grids (or perturbed ``seed_views``), half random plans
    (the paper's seeding)."""
    base = baselines.grid(site) if seed_views is None or not len(seed_views) else seed_views
    grid = _fit_count(base, n, rng)
    pop = np.empty((params.population, n, 5))
    n_grid = params.population // 2
    for k in range(params.population):
        if k < n_grid:
            p = baselines.perturb(grid, rng, params.seed_noise_m, params.seed_noise_deg)
            pop[k] = np.clip(p, bounds[:, 0], bounds[:, 1])
        else:
            pop[k] = random_plan(site, n, rng, bounds)
    return pop


def clean_up(site: Site, views: np.ndarray, min_clearance_m: float = 0.0,
             fixed_views: np.ndarray | None = None) -> np.ndarray:
    """Drop images that see no terrain point or sit under the terrain (or closer to it
    than ``min_clearance_m``, the vehicle's flyable margin). With ``fixed_views``, also
    drop images whose removal does not lower the combined fitness (they add nothing)."""
    t = site.terrain
    under = views[:, 2] <= t.height_at(views[:, 0], views[:, 1]) + min_clearance_m
    seen = site.scorer().points_seen_per_image(views) > 0
    views = views[seen & ~under]
    if fixed_views is None or not len(views):
        return views
    sc = site.scorer()
    full = sc.score(np.concatenate([fixed_views, views])).fitness
    # Each image's marginal value: the plans with one image left out, scored at once.
    loo = np.stack([np.concatenate([fixed_views, np.delete(views, k, axis=0),
                                    np.full((1, 5), np.nan)]) for k in range(len(views))])
    worth = full - sc.score_population(loo)[2]
    return views[worth > 1e-12]


def _with_fixed(pop: np.ndarray, fixed: np.ndarray | None) -> np.ndarray:
    """(P, n, 5) plans with the fixed views (m, 5) before each: (P, m + n, 5)."""
    if fixed is None or not len(fixed):
        return pop
    return np.concatenate([np.broadcast_to(fixed, (len(pop),) + fixed.shape), pop], axis=1)


def optimise(site: Site, params: GAParams = GAParams(), n_images: int | None = None,
             progress: Callable[[int, float, float], None] | None = None,
             min_clearance_m: float = 0.0, fixed_views: np.ndarray | None = None,
             seed_views: np.ndarray | None = None, scorer=None) -> GAResult:
    """Run the genetic algorithm on ``site``; ``progress(g, best, mean)`` per generation.

    ``min_clearance_m``: the clean-up also drops images closer than this to the terrain.
    ``fixed_views`` (m, 5): photos already taken; each plan is scored together with them,
    so only what they leave uncovered earns fitness (a re-fly of the gaps). The result's
    scores are then the combined ones. ``seed_views``: replaces the grid in the seeding.
    ``scorer``: the population fitness (default ``site.scorer()``; a
    :class:`planner.errormodel.RobustScorer` optimises under an execution error model).
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    bounds = site.bounds()
    bounds[3] = (0.0, 360.0 - 1e-9)
    n = n_images or site.survey.n_images or len(baselines.grid(site))
    scorer = site.scorer() if scorer is None else scorer
    fixed = None if fixed_views is None else np.asarray(fixed_views, float).reshape(-1, 5)
    pop = initial_population(site, n, params, rng, bounds, seed_views)
    fit = scorer.score_population(_with_fixed(pop, fixed))[2]
    P = params.population
    n_elite = max(1, int(round(params.elite_fraction * P)))
    best_hist, mean_hist = [float(fit.max())], [float(fit.mean())]
    done = False
    g = 0
    for g in range(1, params.max_generations + 1):
        a = mutation_exponent(g, params.max_generations, params.dynamic_alpha)
        children = np.empty_like(pop)
        for k in range(0, P, 2):
            m, f = rng.choice(P, size=2, replace=False)
            ca, cb = blend_crossover(pop[m], pop[f], rng, params.crossover)
            children[k] = mutate(ca, bounds, rng, params.mutation, a)
            if k + 1 < P:
                children[k + 1] = mutate(cb, bounds, rng, params.mutation, a)
        child_fit = scorer.score_population(_with_fixed(children, fixed))[2]
        # Elitism: the best parents (their fitness is known) replace the worst children.
        worst = np.argsort(child_fit)[:n_elite]
        elite = np.argsort(fit)[::-1][:n_elite]
        children[worst] = pop[elite]
        child_fit[worst] = fit[elite]
        pop, fit = children, child_fit
        best_hist.append(float(fit.max()))
        mean_hist.append(float(fit.mean()))
        if progress is not None:
            progress(g, best_hist[-1], mean_hist[-1])
        if converged(mean_hist[1:], params.tolerance, params.window):
            done = True
            break
    best = pop[int(np.argmax(fit))]
    cleaned = clean_up(site, best, min_clearance_m, fixed)
    s = scorer.score(cleaned if fixed is None else np.concatenate([fixed, cleaned]))
    return GAResult(cleaned, s.fitness, s.coverage, s.functional_coverage,
                    np.array(best_hist), np.array(mean_hist), g, done,
                    time.perf_counter() - t0, len(best) - len(cleaned))
