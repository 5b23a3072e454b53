"""Robust refinement: local moves on a plan judged on its expected fitness under an
execution error model.

The optimiser's memetic step (:class:`planner.ga.Refiner`) keeps a move when it raises the
*nominal* fitness, so a robust objective only reaches the population through the GA's
selection, which is far too slow to move 20-100 images by a metre each. Here every move is
judged on the plan's fitness averaged over M perturbed copies (common random numbers: copy
m of image slot i is always moved by the same measured offset, :meth:`ErrorModel.draws`),
with the same incremental bookkeeping as the nominal refiner: one plan state (per point,
images per angle bin) per copy, so a move of image i costs its M + 1 image passes and the
length of their point lists, not M plan passes.

The nominal plan is kept as copy 0 (zero offset, no weight in the objective) so that a
move may also be refused for what it costs nominally: ``max_nominal_loss`` bounds the fall
of the nominal functional coverage below the starting plan's (the robust plan is meant to
give up little when the drone flies exactly).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from planner import baselines
from planner import vislists as vl
from planner.errormodel import Draws, ErrorModel
from planner.errors import PlanError
from planner.scoring import ImageLists, Scorer
from planner.site import Site

_AZ_MAX = 360.0 - 1e-9  # the search space's azimuth is [0, 360)


@dataclass(frozen=True)
class RobustRefineParams:
    """``copies``: perturbed copies M in the objective; ``max_rounds``: rounds of moves (one
    candidate per image a round); the run stops earlier when the expected fitness has not
    risen by more than ``stall_tolerance`` in ``stall_rounds`` rounds. ``step_m`` /
    ``step_deg``: the moves' initial standard deviations (one-fifth success rule, as the
    nominal refiner); ``jump``: share of candidates re-drawn as a moved copy of another
    image of the plan; ``restart``: share re-drawn anywhere in the search space (so an
    image that adds little is not held where the plan put it). ``restarts``: times a
    stalled run widens its steps back to ``step_m`` / ``step_deg`` and goes on (the steps
    have shrunk onto a local optimum; a stall after the last restart ends the run).
    ``max_nominal_loss``: the most nominal functional coverage (a fraction) a move may
    cost below the starting plan's; None: no bound."""

    copies: int = 32
    max_rounds: int = 800
    stall_rounds: int = 25
    stall_tolerance: float = 1e-4
    step_m: float = 1.0
    step_deg: float = 3.0
    jump: float = 0.1
    restart: float = 0.05
    restarts: int = 2
    max_nominal_loss: float | None = 0.005
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.copies <= 256:
            raise PlanError(f"robust copies {self.copies!r}: use 1 to 256")
        for name in ("max_rounds", "stall_rounds", "restarts"):
            if not isinstance(getattr(self, name), (int, np.integer)) or getattr(self, name) < 0:
                raise PlanError(f"robust {name} = {getattr(self, name)!r}: an integer >= 0")
        for name in ("step_m", "step_deg"):
            if not getattr(self, name) > 0:
                raise PlanError(f"robust {name} = {getattr(self, name)!r}: must be > 0")
        for name in ("jump", "restart"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise PlanError(f"robust {name} = {getattr(self, name)!r}: must be between 0 "
                                f"and 1")
        if self.jump + self.restart > 1.0:
            raise PlanError(f"robust jump + restart = {self.jump + self.restart!r}: at most 1")
        if self.max_nominal_loss is not None and not self.max_nominal_loss >= 0:
            raise PlanError(f"robust max_nominal_loss = {self.max_nominal_loss!r}: >= 0 or None")


@dataclass(frozen=True, eq=False)
class RobustRefineResult:
    """The refined plan (n, 5), its expected fitness / functional coverage over the
    optimiser's copies before and after, its nominal functional coverage before and after,
    and the record: rounds run, why it stopped, image passes, seconds, expected fitness per
    round (``history``; index 0 = the starting plan)."""

    views: np.ndarray
    expected_fitness_start: float
    expected_fitness: float
    expected_fc_start: float
    expected_fc: float
    nominal_fc_start: float
    nominal_fc: float
    rounds: int
    stop_reason: str
    passes: int
    seconds: float
    copies: int
    history: np.ndarray


@nb.njit(cache=True)
def _accept_robust(order, n_img, o_idx, o_bits, o_off, o_len, n_idx, n_bits, n_off, n_len,
                   bins, seen, weight, w_cov, w_func, nom_func, floor_func):
    """Image by image in ``order``, move image i in every copy at once when that raises the
    weighted sum over copies of the fitness change and keeps copy 0's functional count at
    or above ``floor_func``. Lists are packed copy-major: copy c of image i is entry
    c * n_img + i. ``bins`` (C, T, 5), ``seen`` (C, T): one plan state per copy. Returns
    (accepted (n_img,) bool, change in points seen (C,), change in points functional (C,))."""
    n_copies = weight.size
    accepted = np.zeros(n_img, dtype=np.bool_)
    d_seen = np.zeros(n_copies, dtype=np.int64)
    d_func = np.zeros(n_copies, dtype=np.int64)
    ds = np.zeros(n_copies, dtype=np.int64)
    df = np.zeros(n_copies, dtype=np.int64)
    for i in order:
        total = 0.0
        for c in range(n_copies):
            e = c * n_img + i
            a0, a1 = o_off[e], o_off[e] + o_len[e]
            b0, b1 = n_off[e], n_off[e] + n_len[e]
            s1, f1 = vl._state_apply(o_idx[a0:a1], o_bits[a0:a1], -1, bins[c], seen[c])
            s2, f2 = vl._state_gain(n_idx[b0:b1], n_bits[b0:b1], bins[c], seen[c])
            ds[c] = s1 + s2
            df[c] = f1 + f2
            total += weight[c] * (w_cov * ds[c] + w_func * df[c])
        keep = total > 0.0 and nom_func + d_func[0] + df[0] >= floor_func
        for c in range(n_copies):
            e = c * n_img + i
            if keep:
                b0, b1 = n_off[e], n_off[e] + n_len[e]
                vl._state_apply(n_idx[b0:b1], n_bits[b0:b1], 1, bins[c], seen[c])
                d_seen[c] += ds[c]
                d_func[c] += df[c]
            else:
                a0, a1 = o_off[e], o_off[e] + o_len[e]
                vl._state_apply(o_idx[a0:a1], o_bits[a0:a1], 1, bins[c], seen[c])
        accepted[i] = keep
    return accepted, d_seen, d_func


@nb.njit(cache=True)
def _fill_states(idx, bits, off, length, n_img, bins, seen):
    """The plan state of each copy from its images' lists (copy-major packing)."""
    n_copies = bins.shape[0]
    n_seen = np.zeros(n_copies, dtype=np.int64)
    n_func = np.zeros(n_copies, dtype=np.int64)
    for c in range(n_copies):
        for i in range(n_img):
            e = c * n_img + i
            s, f = vl._state_apply(idx[off[e]:off[e] + length[e]],
                                   bits[off[e]:off[e] + length[e]], 1, bins[c], seen[c])
            n_seen[c] += s
            n_func[c] += f
    return n_seen, n_func


def clip_to_site(site: Site, views: np.ndarray) -> np.ndarray:
    """``site.clip_views`` with azimuth kept below 360 (the optimiser's search space)."""
    out = site.clip_views(views)
    out[..., 3] = np.minimum(out[..., 3], _AZ_MAX)
    return out


@dataclass(eq=False)
class _Copies:
    """Copy 0 (the plan itself) and the M perturbed copies of a plan: their views, lists
    and plan states, and the point counts of each copy."""

    scorer: Scorer
    offsets: np.ndarray  # (M, n, 5)
    lists: ImageLists | None = None
    bins: np.ndarray | None = None
    seen: np.ndarray | None = None
    n_seen: np.ndarray | None = None
    n_func: np.ndarray | None = None

    def perturbed(self, views: np.ndarray) -> np.ndarray:
        """(M + 1, n, 5): the plan, then its copies (the model's offsets, folded)."""
        return np.concatenate([views[None], Draws(self.offsets).apply(views)])

    def image_lists(self, views: np.ndarray) -> ImageLists:
        return self.scorer.image_lists(self.perturbed(views).reshape(-1, 5))

    def load(self, views: np.ndarray) -> None:
        self.lists = self.image_lists(views)
        T = self.scorer.terrain.n_points
        k = len(self.offsets) + 1
        self.bins = np.zeros((k, T, 5), np.int32)
        self.seen = np.zeros((k, T), np.int32)
        L = self.lists
        self.n_seen, self.n_func = _fill_states(L.idx, L.bits, L.offset, L.length, len(views),
                                                self.bins, self.seen)

    def fitness(self, weight: np.ndarray) -> tuple[float, float]:
        """(weighted fitness, weighted functional coverage) over the copies."""
        T = max(self.scorer.terrain.n_points, 1)
        cov, fc = self.n_seen / T, self.n_func / T
        fit = self.scorer.fitness_of(cov, fc)
        return float(weight @ fit), float(weight @ fc)


def refine_robust(site: Site, views: np.ndarray, model: ErrorModel,
                  params: RobustRefineParams = RobustRefineParams(),
                  scorer: Scorer | None = None, progress=None) -> RobustRefineResult:
    """``views`` (n, 5) refined on the expected fitness over ``params.copies`` copies
    perturbed by ``model`` (draws from ``params.seed``). ``progress(round, expected
    fitness, expected functional coverage)`` after each round (a place to cancel)."""
    t0 = time.perf_counter()
    scorer = site.scorer() if scorer is None else scorer
    views = clip_to_site(site, np.asarray(views, float).reshape(-1, 5))
    n = len(views)
    if n == 0:
        raise PlanError("robust refinement: the plan has no images")
    rng = np.random.default_rng([params.seed, 2])
    cp = _Copies(scorer, model.draws(n, params.copies, params.seed).offsets_m_deg)
    cp.load(views)
    weight = np.r_[0.0, np.full(params.copies, 1.0 / params.copies)]
    fit0, fc0 = cp.fitness(weight)
    T = max(scorer.terrain.n_points, 1)
    nom0 = int(cp.n_func[0])
    floor = -1 if params.max_nominal_loss is None else nom0 - params.max_nominal_loss * T
    step0 = np.array([params.step_m] * 3 + [params.step_deg] * 2)
    scale = step0.copy()
    hist = [fit0]
    passes = (params.copies + 1) * n
    w = scorer.weights
    reason = f"round cap ({params.max_rounds})"
    r, since, restarts = 0, 0, 0  # since: the round the current step schedule began
    for r in range(1, params.max_rounds + 1):
        cand = _candidates(site, views, scale, params.jump, params.restart, rng)
        new = cp.image_lists(cand)
        passes += (params.copies + 1) * n
        old = cp.lists
        kept, d_seen, d_func = _accept_robust(
            rng.permutation(n), n, old.idx, old.bits, old.offset, old.length, new.idx,
            new.bits, new.offset, new.length, cp.bins, cp.seen, weight, float(w.coverage),
            float(w.functional), int(cp.n_func[0]), float(floor))
        cp.n_seen = cp.n_seen + d_seen
        cp.n_func = cp.n_func + d_func
        views[kept] = cand[kept]
        cp.lists = ImageLists(*vl._take_lists(np.tile(kept, params.copies + 1), old.idx,
                                               old.bits, old.offset, old.length, new.idx,
                                               new.bits, new.offset, new.length))
        scale = np.clip(scale * (1.25 if kept.sum() > 0.2 * n else 0.85), 0.05 * step0,
                        4.0 * step0)
        fit, fc = cp.fitness(weight)
        hist.append(fit)
        if progress is not None:
            progress(r, fit, fc)
        k = params.stall_rounds
        if k and r - since >= k and hist[-1] - hist[-1 - k] <= params.stall_tolerance:
            if restarts < params.restarts:
                restarts, since, scale = restarts + 1, r, step0.copy()
                continue
            reason = (f"stall: expected fitness rose <= {params.stall_tolerance:g} in {k} "
                      f"rounds (after {restarts} restarts)")
            break
    fit, fc = cp.fitness(weight)
    return RobustRefineResult(views, fit0, fit, fc0, fc, nom0 / T, int(cp.n_func[0]) / T, r,
                              reason, passes, time.perf_counter() - t0, params.copies,
                              np.array(hist))


def _candidates(site: Site, views: np.ndarray, scale: np.ndarray, jump: float,
                restart: float, rng: np.random.Generator) -> np.ndarray:
    """One candidate move per image: a Gaussian step, or (share ``jump``) a moved copy of
    another image of the plan, so that an image that adds little can go where the plan
    is thin, or (share ``restart``) a view drawn anywhere in the search space."""
    n = len(views)
    cand = views + rng.normal(0.0, 1.0, (n, 5)) * scale
    u = rng.random(n)
    hop = u < jump
    if hop.any():
        src = views[rng.integers(0, n, int(hop.sum()))]
        cand[hop] = src + rng.normal(0.0, 1.0, src.shape) * scale
    anew = (u >= jump) & (u < jump + restart)
    if anew.any():
        cand[anew] = site.random_views(int(anew.sum()), rng)
    cand[:, 3] %= 360.0
    baselines.fold_elevation(cand)
    return clip_to_site(site, cand)
