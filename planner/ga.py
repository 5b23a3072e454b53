"""The genetic view-plan optimiser of Martin et al. (2016), §2.1.4.

A plan is n images x (east_m, north_m, up_m, azimuth_deg, elevation_deg), inside the
site's search space: every plan the optimiser makes (random plans, mutation, crossover
results, refinement moves) goes through :meth:`planner.site.Site.clip_views`, the one
place that knows its shape; Eq. 7 draws inside :meth:`planner.site.Site.bounds`.
One generation:

1. random parent selection (mother and father drawn uniformly, not a tournament);
2. blend crossover (Eqs. 4-5): per image pair with probability ``crossover``, each of the
   five variables joins with probability 0.5, children r*m + (1-r)*f and (1-r)*m + r*f
   with r ~ U(0, 1) per variable. Azimuth blends along the shorter arc (the convex
   combination on the circle), so that 350 and 10 degrees give north, not south;
3. dynamic non-uniform mutation (Eqs. 6-7): each variable with probability ``mutation``,
   a = (1 - (g-1)/G)^alpha, G = ``max_generations``;
4. elitism: the worst 25 % of the children are replaced by the best 25 % of the parents;
5. stopping: by default (``stop="stall"``) when the *best* fitness has not risen by more
   than ``stall_tolerance`` over the last ``stall_generations`` generations, after at
   least ``min_generations``; with ``stop="paper"`` Eq. 8, |a_c - m| / a_c < 5e-5, a_c
   the mean fitness of this generation, m the mean of the last ten generation means.
   The generation cap ends either.

Beyond the paper (``method="memetic"``, the default): after each generation the best
plan is refined by local moves, one image at a time, each kept only when it raises the
fitness (:class:`Refiner`). A move costs one image pass and the length of that image's
point list (:class:`planner.scoring.PlanState`), not a plan pass, so the refinement
buys many more trials per second than the generations do. ``method="paper"`` is the
paper's algorithm, step for step and random draw for random draw.

The initial population is half perturbed grids (+-5 m, +-5 deg) and half random plans
whose every image was re-drawn until it sees at least one ROI point. The best plan is
cleaned up at the end: images that see nothing or sit under the terrain are dropped.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from planner import baselines
from planner import vislists as vl
from planner.errors import PlanError
from planner.scoring import ImageLists, PlanState, Scorer
from planner.site import Site

STOP_RULES = ("stall", "paper")
METHODS = ("memetic", "paper")


@dataclass(frozen=True)
class GAParams:
    """Table 1 defaults of the paper; ``tolerance`` and ``window`` are Eq. 8's.

    ``stop``: "stall" (default) or "paper" (Eq. 8). The stall rule stops at generation
    g >= ``min_generations`` when best(g) - best(g - ``stall_generations``) <=
    ``stall_tolerance``. Defaults 5e-4 over 5 generations after 5: fitness is C + Fc, so
    5e-4 is 0.05 percentage points, five terrain points in 10 000 (one point is 1e-4 on
    the smaller sites, so single-point noise does not keep a run going). With the
    memetic method nearly all of the gain comes in the first five generations; on the
    shipped sites a 10-generation window ran 5-7 generations longer for at most 0.05
    points more Fc (benchmarks/ga.py, seeds 1-5). The paper's method improves in rare
    jumps (60 generations flat on case 1): run it with ``stop="paper"`` or a long
    ``stall_generations``.
    ``method``: "memetic" (default) or "paper". ``refine_rounds``: rounds of local moves
    on the best plan per generation (one candidate move per image a round, so a round
    costs one plan's worth of image passes); ``refine_step_m`` / ``refine_step_deg``:
    the moves' initial standard deviations, adapted by the one-fifth success rule.
    """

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
    stop: str = "stall"
    stall_generations: int = 5
    stall_tolerance: float = 5e-4
    min_generations: int = 5
    method: str = "memetic"
    refine_rounds: int = 10
    refine_step_m: float = 2.0
    refine_step_deg: float = 5.0

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> None:
            raise PlanError(f"optimizer.{name} = {getattr(self, name)!r}: {allowed}")

        if self.stop not in STOP_RULES:
            bad("stop", f"must be one of {', '.join(STOP_RULES)}")
        if self.method not in METHODS:
            bad("method", f"must be one of {', '.join(METHODS)}")
        for name in ("population", "max_generations", "window", "stall_generations"):
            if not isinstance(getattr(self, name), (int, np.integer)) or getattr(self, name) < 1:
                bad(name, "must be an integer >= 1")
        if self.population < 2:
            bad("population", "must be an integer >= 2")
        for name in ("min_generations", "refine_rounds"):
            if not isinstance(getattr(self, name), (int, np.integer)) or getattr(self, name) < 0:
                bad(name, "must be an integer >= 0")
        for name in ("crossover", "mutation", "elite_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                bad(name, "must be between 0 and 1")
        for name in ("dynamic_alpha", "tolerance", "stall_tolerance", "seed_noise_m",
                     "seed_noise_deg"):
            if not getattr(self, name) >= 0.0:
                bad(name, "must be a number >= 0")
        for name in ("refine_step_m", "refine_step_deg"):
            if not getattr(self, name) > 0.0:
                bad(name, "must be a number > 0")


@dataclass(frozen=True, eq=False)
class GAResult:
    """The best plan (cleaned, (k, 5)), its scores, and the history per generation.

    ``stop_reason``: why the run ended ("stall: ...", "paper Eq. 8", "generation cap").
    ``history_fc``, ``history_seconds``, ``history_passes``: per generation (0 = the
    initial population) the best plan's functional coverage, the seconds since the start
    and the image passes spent so far (one image scored once is one pass: the unit of
    cost that makes the methods comparable at equal evaluations).
    """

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
    stop_reason: str = ""
    history_fc: np.ndarray | None = None
    history_seconds: np.ndarray | None = None
    history_passes: np.ndarray | None = None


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


def stalled(best: list[float], params: GAParams) -> bool:
    """The stall rule over the best fitness per generation so far (index 0 = the
    initial population): past ``min_generations``, the best has not risen by more than
    ``stall_tolerance`` in the last ``stall_generations`` generations."""
    g = len(best) - 1
    k = params.stall_generations
    if g < max(params.min_generations, k):
        return False
    return best[-1] - best[-1 - k] <= params.stall_tolerance


def _clip(site: Site, views: np.ndarray) -> np.ndarray:
    """``site.clip_views`` with azimuth kept below 360 (the search space is [0, 360))."""
    out = site.clip_views(views)
    out[..., 3] = np.minimum(out[..., 3], _AZ_MAX)
    return out


_AZ_MAX = 360.0 - 1e-9


def _fit_count(views: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """``views`` trimmed (evenly) or padded (with repeats) to n rows."""
    if len(views) == n:
        return views.copy()
    if len(views) > n:
        return views[np.linspace(0, len(views) - 1, n).round().astype(int)].copy()
    extra = views[rng.integers(0, len(views), n - len(views))]
    return np.concatenate([views, extra])


def random_plan(site: Site, n: int, rng: np.random.Generator, bounds: np.ndarray,
                max_rounds: int = 200, scorer: Scorer | None = None) -> np.ndarray:
    """n random images, each re-drawn until it sees at least one ROI point (``scorer``:
    the site's unoccluded scorer, when the caller has one already)."""
    sc = site.scorer(occlusion=False) if scorer is None else scorer
    plan = _clip(site, rng.uniform(bounds[:, 0], bounds[:, 1], (n, 5)))
    blind = ~sc.sees_any(plan)
    for _ in range(max_rounds):
        if not blind.any():
            return plan
        redo = np.nonzero(blind)[0]
        plan[redo] = _clip(site, rng.uniform(bounds[:, 0], bounds[:, 1], (len(redo), 5)))
        blind[redo] = ~sc.sees_any(plan[redo])  # only the new draws
    if not blind.any():
        return plan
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
    free = site.scorer(occlusion=False)  # one for all the random plans (its grids are big)
    for k in range(params.population):
        if k < n_grid:
            p = baselines.perturb(grid, rng, params.seed_noise_m, params.seed_noise_deg)
            pop[k] = _clip(site, p)
        else:
            pop[k] = random_plan(site, n, rng, bounds, scorer=free)
    return pop


def _unperturbed_seed(site: Site, n: int, params: GAParams,
                      seed_views: np.ndarray | None) -> np.ndarray:
    """The grid (or ``seed_views``) at n images, unperturbed: a constrained scorer (a
    flight-time budget) keeps it in the population, so the result is never worse than
    the plan that meets the constraint. Its own random stream: the GA's stays the same."""
    base = baselines.grid(site) if seed_views is None or not len(seed_views) else seed_views
    return _clip(site, _fit_count(base, n, np.random.default_rng([params.seed, 2])))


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


@dataclass(eq=False)
class Refiner:
    """Local refinement of one plan (the memetic step), with its per-image point lists
    and incremental state kept between calls, so that refining the same plan again
    (the elite usually stays the best) costs no re-scoring.

    Each round draws one candidate move per image (Gaussian steps of ``step_m`` in
    position, ``step_deg`` in angles; one image in ten is instead re-drawn as a copy of
    another image of the plan, moved by a full step, which lets a useless image jump to
    where the plan is thin), scores all candidates in one parallel pass, and then, image
    by image in random order, keeps a move when it raises the plan's fitness given the
    moves kept before it. Steps follow the one-fifth success rule.
    """

    site: Site
    scorer: Scorer
    step_m: float
    step_deg: float
    fixed_lists: ImageLists | None = None
    views: np.ndarray | None = None
    lists: ImageLists | None = None
    state: PlanState | None = None
    passes: int = 0
    scale: np.ndarray | None = None

    def _load(self, views: np.ndarray) -> None:
        if self.views is not None and np.array_equal(self.views, views):
            return
        self.views = views.copy()
        self.lists = self.scorer.image_lists(views)
        self.passes += len(views)
        full = self.lists if self.fixed_lists is None else ImageLists.join(
            [self.fixed_lists, self.lists])
        self.state = self.scorer.plan_state(full)

    @property
    def fitness(self) -> float:
        return self.state.fitness

    def refine(self, views: np.ndarray, rounds: int, rng: np.random.Generator) -> np.ndarray:
        """``views`` (n, 5) after ``rounds`` rounds of moves; the returned plan's fitness
        is ``self.state.fitness``."""
        self._load(views)
        n = len(self.views)
        step0 = np.array([self.step_m] * 3 + [self.step_deg] * 2)
        scale = step0.copy() if self.scale is None else self.scale
        w = self.scorer.weights
        st = self.state
        for _ in range(rounds):
            cand = move_candidates(self.site, self.views, scale, rng)
            new = self.scorer.image_lists(cand)
            self.passes += n
            old = self.lists
            kept, d_seen, d_func = vl._accept_moves(
                rng.permutation(n), old.idx, old.bits, old.offset, old.length, new.idx,
                new.bits, new.offset, new.length, st.bins, st.seen, float(w.coverage),
                float(w.functional))
            st.n_seen += int(d_seen)
            st.n_functional += int(d_func)
            self.views[kept] = cand[kept]
            self.lists = ImageLists(*vl._take_lists(kept, old.idx, old.bits, old.offset,
                                                     old.length, new.idx, new.bits,
                                                     new.offset, new.length))
            scale = one_fifth_rule(scale, int(kept.sum()), n, step0)
        self.scale = scale
        return self.views.copy()


def move_candidates(site: Site, views: np.ndarray, scale: np.ndarray,
                    rng: np.random.Generator) -> np.ndarray:
    """One candidate move per image of ``views`` (n, 5): a Gaussian step of ``scale`` (5,),
    or for one image in ten a copy of another image moved by a step; folded, clipped."""
    n = len(views)
    cand = views + rng.normal(0.0, 1.0, (n, 5)) * scale
    jump = rng.random(n) < 0.1
    if jump.any():
        src = views[rng.integers(0, n, int(jump.sum()))]
        cand[jump] = src + rng.normal(0.0, 1.0, src.shape) * scale
    cand[:, 3] %= 360.0
    baselines.fold_elevation(cand)
    return _clip(site, cand)


def one_fifth_rule(scale: np.ndarray, kept: int, n: int, step0: np.ndarray) -> np.ndarray:
    """Widen the steps while moves succeed (more than a fifth kept), narrow them when not."""
    return np.clip(scale * (1.25 if kept > 0.2 * n else 0.85), 0.05 * step0, 4.0 * step0)


def _call_progress(progress: Callable | None, g: int, best: float, mean: float,
                   reason: str) -> None:
    """``progress(g, best, mean, stop_reason)``; a three-argument callback (the older
    form) gets the first three. ``stop_reason`` is "" until the last generation."""
    if progress is None:
        return
    try:
        n_args = len(inspect.signature(progress).parameters)
    except (TypeError, ValueError):
        n_args = 4
    if n_args >= 4 or any(p.kind == p.VAR_POSITIONAL
                          for p in inspect.signature(progress).parameters.values()):
        progress(g, best, mean, reason)
    else:
        progress(g, best, mean)


def _refine_best(refiner: Refiner, rounds: int, rng: np.random.Generator, pop: np.ndarray,
                 fit: np.ndarray, fcs: np.ndarray, other_scorer, fixed: np.ndarray | None) -> int:
    """Refine the population's best plan in place (plans, fitness and Fc arrays); returns
    the image passes spent. With ``other_scorer`` (a scorer that is not the refiner's,
    e.g. a robust one) the refined plan replaces the best only when that scorer rates it
    at least as well, and its rating is what the population keeps."""
    b = int(np.argmax(fit))
    before = refiner.passes
    refined = refiner.refine(pop[b], rounds, rng)
    if other_scorer is None:
        pop[b], fit[b] = refined, refiner.fitness
        fcs[b] = refiner.state.functional_coverage
        return refiner.passes - before
    _, r_fc, r_fit = other_scorer.score_population(_with_fixed(refined[None], fixed))
    if r_fit[0] >= fit[b]:
        pop[b], fit[b], fcs[b] = refined, r_fit[0], r_fc[0]
    return refiner.passes - before + len(_with_fixed(refined[None], fixed)[0]) * int(
        getattr(other_scorer, "copies", 1))


def optimise(site: Site, params: GAParams = GAParams(), n_images: int | None = None,
             progress: Callable[..., None] | None = None,
             min_clearance_m: float = 0.0, fixed_views: np.ndarray | None = None,
             seed_views: np.ndarray | None = None, scorer=None) -> GAResult:
    """Run the genetic algorithm on ``site``; ``progress(g, best, mean, stop_reason)`` per
    generation (``stop_reason`` "" until the last; a three-argument callback gets
    ``(g, best, mean)``).

    ``min_clearance_m``: the clean-up also drops images closer than this to the terrain.
    ``fixed_views`` (m, 5): photos already taken; each plan is scored together with them,
    so only what they leave uncovered earns fitness (a re-fly of the gaps). The result's
    scores are then the combined ones. ``seed_views``: replaces the grid in the seeding.
    ``scorer``: the population fitness (default ``site.objective()``; a
    :class:`planner.errormodel.RobustScorer` optimises under an execution error model).
    With another scorer than the site's own, the memetic moves are judged on the nominal
    score and the refined plan is kept only when ``scorer`` rates it at least as well.
    """
    t0 = time.perf_counter()
    rng = np.random.default_rng(params.seed)
    bounds = site.bounds()
    bounds[3] = (0.0, _AZ_MAX)
    n = n_images or site.survey.n_images or len(baselines.grid(site))
    scorer = site.objective() if scorer is None else scorer
    plain = type(scorer) is Scorer
    copies = int(getattr(scorer, "copies", 1))  # a robust scorer scores copies of a plan
    fixed = None if fixed_views is None else np.asarray(fixed_views, float).reshape(-1, 5)
    pop = initial_population(site, n, params, rng, bounds, seed_views)
    if getattr(scorer, "keep_seed", False):
        pop[0] = _unperturbed_seed(site, n, params, seed_views)
    cov, fcs, fit = scorer.score_population(_with_fixed(pop, fixed))
    P = params.population
    n_fixed = 0 if fixed is None else len(fixed)
    per_plan = n + n_fixed
    n_elite = max(1, int(round(params.elite_fraction * P)))
    best_hist, mean_hist = [float(fit.max())], [float(fit.mean())]
    fc_hist = [float(fcs[int(np.argmax(fit))])]
    sec_hist, pass_hist = [time.perf_counter() - t0], [P * per_plan * copies]
    refiner = None
    own = getattr(scorer, "refiner", None)  # a scorer with moves on its own fitness
    if params.method == "memetic" and own is not None:
        refiner = own(site, params.refine_step_m, params.refine_step_deg, fixed)
    elif params.method == "memetic":
        nominal = scorer if plain else getattr(scorer, "nominal", site.scorer())
        refiner = Refiner(site, nominal, params.refine_step_m, params.refine_step_deg,
                          nominal.image_lists(fixed) if n_fixed else None)
    if refiner is not None:
        refiner.passes = n_fixed
        # The refinement's own stream, so that the GA's draws stay the paper's.
        ref_rng = np.random.default_rng([params.seed, 1])
    reason = f"generation cap ({params.max_generations})"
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
        # One clip for the whole generation (it is per image, and draws nothing).
        children = _clip(site, children.reshape(-1, 5)).reshape(children.shape)
        child_cov, child_fc, child_fit = scorer.score_population(_with_fixed(children, fixed))
        passes = P * per_plan * copies
        # Elitism: the best parents (their fitness is known) replace the worst children.
        worst = np.argsort(child_fit)[:n_elite]
        elite = np.argsort(fit)[::-1][:n_elite]
        children[worst] = pop[elite]
        child_fit[worst] = fit[elite]
        child_fc[worst] = fcs[elite]
        pop, fit, fcs = children, child_fit, child_fc
        if refiner is not None and params.refine_rounds:
            passes += _refine_best(refiner, params.refine_rounds, ref_rng, pop, fit, fcs,
                                   None if plain or own is not None else scorer, fixed)
        b = int(np.argmax(fit))
        best_hist.append(float(fit[b]))
        mean_hist.append(float(fit.mean()))
        fc_hist.append(float(fcs[b]))
        sec_hist.append(time.perf_counter() - t0)
        pass_hist.append(pass_hist[-1] + passes)
        if params.stop == "paper" and converged(mean_hist[1:], params.tolerance, params.window):
            reason, done = "paper Eq. 8", True
        elif params.stop == "stall" and stalled(best_hist, params):
            reason = (f"stall: best rose <= {params.stall_tolerance:g} in "
                      f"{params.stall_generations} generations")
            done = True
        last = done or g == params.max_generations
        _call_progress(progress, g, best_hist[-1], mean_hist[-1], reason if last else "")
        if done:
            break
    best = pop[int(np.argmax(fit))]
    cleaned = clean_up(site, best, min_clearance_m, fixed)
    s = scorer.score(cleaned if fixed is None else np.concatenate([fixed, cleaned]))
    return GAResult(cleaned, s.fitness, s.coverage, s.functional_coverage,
                    np.array(best_hist), np.array(mean_hist), g, done,
                    time.perf_counter() - t0, len(best) - len(cleaned), reason,
                    np.array(fc_hist), np.array(sec_hist), np.array(pass_hist))
