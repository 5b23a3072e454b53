"""What dense matching needs, per terrain point: pairs of views that triangulate it.

Functional coverage (>= 3 angle bins) counts *directions* a point is seen from; dense
stereo rebuilds a point from *pairs* of photos with a useful triangulation angle, similar
distance (similar GSD: the matcher's window sees the same patch) and a small incidence.
This module scores that, after Smith et al. 2018 ("Aerial path planning for urban scene
reconstruction", SIGGRAPH Asia; as in nmoehrle/uavmvs): the pair term

    v(i, j) = w1(alpha) * w2(d) * w3(alpha) * cos(theta) * s(d_i, d_j)

with ``alpha`` the angle between the two rays at the point, w1 = sigmoid(k1 (alpha -
alpha1)) (triangulation gain: k1 32, alpha1 pi/16), w3 = 1 - sigmoid(k3 (alpha - alpha3))
(matchability fall-off: k3 8, alpha3 pi/4), w2 = 1 - min(d / d_max, 1) with d the larger of
the two distances and d_max the site's max_gsd range, ``theta`` the larger of the two
incidence angles, and s = (min d / max d) ** gamma the scale similarity (ours: the
matcher's window is in pixels). Per point, its best ``m_best`` views (by cos(theta) * (1 -
d / d_max)) form the pairs and the ``k_best`` best pair terms add up to ``h``; the point's
predicted dense completeness is q = 1 - exp(-h / tau). A plan's score is the area-weighted
mean of q (all points, and the steep ones), and its predicted mean error is the q-weighted
mean of each point's inverse-variance pair error (the far photo's pixel footprint on
the surface, over sin(alpha)).

Visibility is the exact kernel's (:meth:`planner.scoring.Scorer.image_lists`): the same
points, range, field of view and occlusion as the coverage figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

from planner.errors import PlanError
from planner.scoring import PlanScore, Scorer, _check_views

STEEP_SLOPE_DEG = 45.0  # as reconstruction.evaluate: steep faces are slopes above 45 deg


@dataclass(frozen=True)
class StereoParams:
    """The pair model's parameters (angles in radians). ``gamma`` and ``tau`` are fitted
    (see benchmarks/stereo_fit.py); the logistic constants are Smith et al.'s."""

    k1: float = 32.0
    alpha1_rad: float = math.pi / 16
    k3: float = 8.0
    alpha3_rad: float = math.pi / 4
    gamma: float = 1.0
    tau: float = 0.5
    m_best: int = 12
    k_best: int = 8

    def __post_init__(self) -> None:
        for name in ("k1", "alpha1_rad", "k3", "alpha3_rad", "tau"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PlanError(f"stereo {name} = {v!r}: must be a number > 0")
        if not (math.isfinite(self.gamma) and self.gamma >= 0):
            raise PlanError(f"stereo gamma = {self.gamma!r}: must be a number >= 0")
        if not (2 <= self.m_best <= 64 and 1 <= self.k_best <= 2016):
            raise PlanError(f"stereo m_best {self.m_best}, k_best {self.k_best}: "
                            "m_best 2-64, k_best 1-2016")


@dataclass(frozen=True, eq=False)
class StereoScore:
    """One plan's stereo figures (fractions 0-1, error in metres) and per-point detail:
    ``h`` (T,) summed pair terms, ``q`` (T,) predicted completeness, ``sigma_m`` (T,) the
    point's predicted error (inf where no pair)."""

    n_images: int
    coverage: float
    completeness: float
    completeness_steep: float | None
    mean_error_m: float | None
    h: np.ndarray
    q: np.ndarray
    sigma_m: np.ndarray

    def summary(self) -> dict:
        return {"n_images": self.n_images, "coverage": self.coverage,
                "stereo_completeness": self.completeness,
                "stereo_completeness_steep": self.completeness_steep,
                "stereo_mean_error_m": self.mean_error_m}


@numba.njit(cache=True)
def _transpose(idx, offset, length, n_points):
    """Image lists -> per point its images: (ptr (T+1,), image (V,)) CSR."""
    count = np.zeros(n_points + 1, np.int64)
    for i in range(len(offset)):
        o = offset[i]
        for t in range(length[i]):
            count[idx[o + t] + 1] += 1
    ptr = np.cumsum(count)
    fill = ptr[:-1].copy()
    image = np.empty(ptr[-1], np.int32)
    for i in range(len(offset)):
        o = offset[i]
        for t in range(length[i]):
            p = idx[o + t]
            image[fill[p]] = i
            fill[p] += 1
    return ptr, image


@numba.njit(cache=True)
def _insert_top(vals, keys, n, v, key):
    """Keep ``vals[:n]`` the largest values seen, descending (``keys`` beside); returns n."""
    cap = len(vals)
    if n == cap and v <= vals[n - 1]:
        return n
    k = n if n < cap else cap - 1
    while k > 0 and vals[k - 1] < v:
        vals[k], keys[k] = vals[k - 1], keys[k - 1]
        k -= 1
    vals[k], keys[k] = v, key
    return min(n + 1, cap)


@numba.njit(cache=True)
def _one_point(p, pts, nrm, cams, ptr, image, d_max, ifov, w13, inv_sin, gamma,
               u, d, c, qsel, vsel, psel, perr):
    """The summed best pair terms of point ``p`` and its error (see :func:`_point_kernel`);
    the rest are per-thread scratch (``u`` (m_best, 3), ``d``, ``c``, ``qsel`` (m_best,),
    ``vsel`` (m_best,) int, ``psel`` (k_best,), ``perr`` (k_best,))."""
    m = 0
    for t in range(ptr[p], ptr[p + 1]):
        k = image[t]
        dx, dy, dz = cams[k, 0] - pts[p, 0], cams[k, 1] - pts[p, 1], cams[k, 2] - pts[p, 2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-9
        ci = max(0.0, (dx * nrm[p, 0] + dy * nrm[p, 1] + dz * nrm[p, 2]) / r)
        m = _insert_top(qsel, vsel, m, ci * max(0.0, 1.0 - r / d_max), t)
    for x in range(m):  # the selected views' rays, distances and incidences
        k = image[vsel[x]]
        dx, dy, dz = cams[k, 0] - pts[p, 0], cams[k, 1] - pts[p, 1], cams[k, 2] - pts[p, 2]
        r = math.sqrt(dx * dx + dy * dy + dz * dz) + 1e-9
        u[x, 0], u[x, 1], u[x, 2] = dx / r, dy / r, dz / r
        d[x] = r
        c[x] = max(0.0, (dx * nrm[p, 0] + dy * nrm[p, 1] + dz * nrm[p, 2]) / r)
    n = 0
    for i in range(m):
        for j in range(i + 1, m):
            dl, ds = max(d[i], d[j]), min(d[i], d[j])
            w2 = 1.0 - dl / d_max
            if w2 <= 0.0:
                continue
            cosa = u[i, 0] * u[j, 0] + u[i, 1] * u[j, 1] + u[i, 2] * u[j, 2]
            x = (min(1.0, max(-1.0, cosa)) + 1.0) * 0.5 * (len(w13) - 1)
            b = min(int(x), len(w13) - 2)
            f = x - b
            v = ((1.0 - f) * w13[b] + f * w13[b + 1]) * w2 * min(c[i], c[j])
            if gamma == 1.0:
                v *= ds / dl
            elif gamma != 0.0:
                v *= (ds / dl) ** gamma
            # Error of the pair: the far photo's pixel footprint on the surface (1 / cos
            # of the larger incidence) over sin(alpha).
            n = _insert_top(psel, perr, n, v, dl * ifov * ((1.0 - f) * inv_sin[b]
                                                            + f * inv_sin[b + 1])
                            / max(min(c[i], c[j]), 0.1))
    tot, inv = 0.0, 0.0
    for z in range(n):
        tot += psel[z]
        inv += psel[z] / (perr[z] * perr[z])
    return tot, (math.sqrt(tot / inv) if inv > 0.0 else np.inf)


@numba.njit(parallel=True, cache=True)
def _point_kernel(pts, nrm, cams, ptr, image, d_max, ifov, w13, inv_sin, gamma,
                  m_best, k_best):
    """Per point (T,) the summed best pair terms ``h`` and the predicted error (m).

    ``pts``, ``nrm`` (T, 3) points and unit normals, ``cams`` (n, 3) camera centres,
    ``ptr``/``image`` the CSR of :func:`_transpose`, ``ifov`` a pixel's angle (rad),
    ``w13`` and ``inv_sin`` w1 * w3 and 1 / sin(alpha) tabulated over cos(alpha) in [-1, 1]
    (:func:`angle_tables`: no acos or exp per pair). Per
    point its ``m_best`` best views make the pairs and the ``k_best`` best pairs count.
    Points go in chunks, each with its own scratch (no allocation per point)."""
    T = len(pts)
    h = np.zeros(T)
    sig = np.full(T, np.inf)
    n_chunks = max(1, min(T, 64))
    for ch in prange(n_chunks):
        u = np.empty((m_best, 3))
        d, c, qsel = np.empty(m_best), np.empty(m_best), np.empty(m_best)
        vsel = np.empty(m_best, np.int64)
        psel, perr = np.empty(k_best), np.empty(k_best)
        for p in range(ch * T // n_chunks, (ch + 1) * T // n_chunks):
            if ptr[p + 1] - ptr[p] >= 2:
                h[p], sig[p] = _one_point(p, pts, nrm, cams, ptr, image, d_max, ifov, w13,
                                          inv_sin, gamma, u, d, c, qsel, vsel, psel, perr)
    return h, sig


def angle_tables(params: StereoParams, size: int = 4097) -> tuple[np.ndarray, np.ndarray]:
    """w1(alpha) * w3(alpha) and 1 / sin(alpha) (floored at 1e-3) at ``size`` evenly spaced
    values of cos(alpha) from -1 to 1, for linear lookup in the kernel."""
    alpha = np.arccos(np.linspace(-1.0, 1.0, size))
    w1 = 1.0 / (1.0 + np.exp(-params.k1 * (alpha - params.alpha1_rad)))
    w3 = 1.0 - 1.0 / (1.0 + np.exp(-params.k3 * (alpha - params.alpha3_rad)))
    return w1 * w3, 1.0 / np.maximum(np.sin(alpha), 1e-3)


@dataclass(frozen=True, eq=False)
class StereoScorer:
    """Scores plans by predicted dense completeness S: fitness = the nominal scorer's
    (its weights' coverage * C + functional * Fc) + ``weights.stereo`` * S. Population
    scores return (coverage, functional coverage, fitness) as :class:`Scorer` does, so
    that the GA and the reports read them alike; :meth:`score` returns the nominal
    per-point detail with this fitness, and :meth:`stereo` the stereo figures."""

    nominal: Scorer
    params: StereoParams = StereoParams()

    def __post_init__(self) -> None:
        t, c = self.nominal.terrain, self.nominal.camera
        nz = np.clip(t.normal_enu[:, 2], 0.05, 1.0)
        area = 1.0 / nz  # a cell's true surface area over its plan area
        steep = t.normal_enu[:, 2] < math.cos(math.radians(STEEP_SLOPE_DEG))
        object.__setattr__(self, "_area", area / area.sum() if len(area) else area)
        object.__setattr__(self, "_steep", steep)
        ifov = 2.0 * math.tan(c.half_fov_width_rad) / c.image_width_px
        object.__setattr__(self, "_ifov", ifov)
        object.__setattr__(self, "_tables", angle_tables(self.params))

    def __getattr__(self, name):  # terrain, camera, weights, ... of the nominal scorer
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.nominal, name)

    def _terms(self, views: np.ndarray):
        lists = self.nominal.image_lists(views)
        t, pr = self.nominal.terrain, self.params
        ptr, image = _transpose(lists.idx, lists.offset, lists.length, t.n_points)
        cams = np.ascontiguousarray(np.where(np.isfinite(views[:, :3]), views[:, :3], 0.0))
        h, sig = _point_kernel(t.point_enu_m, t.normal_enu, cams, ptr, image,
                               float(self.nominal.max_range_m), self._ifov, *self._tables,
                               float(pr.gamma), pr.m_best, pr.k_best)
        return lists, ptr, h, sig

    def stereo(self, views: np.ndarray) -> StereoScore:
        views = _check_views(views)
        _, ptr, h, sig = self._terms(views)
        return self._figures(views, ptr, h, sig)

    def _figures(self, views, ptr, h, sig) -> StereoScore:
        q = 1.0 - np.exp(-h / self.params.tau)
        w = self._area
        n_seen = np.diff(ptr) > 0
        steep = self._steep
        ws = w[steep].sum()
        comp_steep = float((q[steep] * w[steep]).sum() / ws) if ws > 0 else None
        qw = q * w
        ok = np.isfinite(sig)
        err = float((qw[ok] * sig[ok]).sum() / qw[ok].sum()) if qw[ok].sum() > 0 else None
        return StereoScore(int(np.isfinite(views[:, 0]).sum()), float(n_seen.mean()),
                           float(qw.sum()), comp_steep, err, h, q, sig)

    def _one(self, views: np.ndarray) -> tuple[float, float, float]:
        lists, ptr, h, sig = self._terms(views)
        s = self._figures(views, ptr, h, sig)
        st = self.nominal.plan_state(lists)
        cov, fc = st.coverage, st.functional_coverage
        return cov, fc, float(self.nominal.fitness_of(cov, fc)
                              + self.nominal.weights.stereo * s.completeness)

    def score_population(self, population: np.ndarray):
        """(P, n, 5) -> (coverage, functional coverage, fitness) each (P,)."""
        population = np.asarray(population, dtype=np.float64)
        if population.ndim != 3 or population.shape[-1] != 5:
            raise PlanError(f"population shape {population.shape}: expected (P, n, 5)")
        out = np.array([self._one(p) for p in population]).reshape(-1, 3)
        return out[:, 0], out[:, 1], out[:, 2]

    def score(self, views: np.ndarray) -> PlanScore:
        s = self.nominal.score(views)
        _, _, fit = self._one(_check_views(views))
        return PlanScore(s.n_images, s.coverage, s.functional_coverage, float(fit), s.mask,
                         s.image_count)

    def points_seen_per_image(self, views: np.ndarray) -> np.ndarray:
        return self.nominal.points_seen_per_image(views)

    def refiner(self, site, step_m: float, step_deg: float,
                fixed_views: np.ndarray | None = None) -> "StereoRefiner":
        """The memetic refinement on this fitness (:class:`StereoRefiner`)."""
        return StereoRefiner(site, self, step_m, step_deg, fixed_views)

    def image_lists(self, views: np.ndarray, chunk: int = 64):
        return self.nominal.image_lists(views, chunk)


# --- incremental moves: the memetic refinement on the stereo fitness -----------------

@numba.njit(cache=True)
def _row_remove(pv, pc, idx, i):
    for e in range(idx.size):
        p = idx[e]
        for t in range(pc[p]):
            if pv[p, t] == i:
                pc[p] -= 1
                pv[p, t] = pv[p, pc[p]]
                break


@numba.njit(cache=True)
def _row_add(pv, pc, idx, i):
    for e in range(idx.size):
        p = idx[e]
        if pc[p] < pv.shape[1]:  # a point past the cap keeps the views it has
            pv[p, pc[p]] = i
            pc[p] += 1


@numba.njit(cache=True)
def _rows_h(points, pv, pc, pts, nrm, cams, d_max, ifov, w13, inv_sin, gamma, m_best,
            k_best, out):
    """h of ``points`` (k,) from the per-point view rows ``pv`` (T, cap), ``pc`` (T,)."""
    u = np.empty((m_best, 3))
    d, c, qsel = np.empty(m_best), np.empty(m_best), np.empty(m_best)
    vsel = np.empty(m_best, np.int64)
    psel, perr = np.empty(k_best), np.empty(k_best)
    ptr = np.zeros(2, np.int64)
    for e in range(points.size):
        p = points[e]
        if pc[p] < 2:
            out[e] = 0.0
            continue
        ptr[1] = pc[p]
        # _one_point reads views as image[ptr[p]:ptr[p + 1]]: the row of p, as a CSR of one
        out[e] = _one_point(0, pts[p:p + 1], nrm[p:p + 1], cams, ptr, pv[p], d_max, ifov,
                            w13, inv_sin, gamma, u, d, c, qsel, vsel, psel, perr)[0]


@numba.njit(cache=True)
def _q_sum(points, h, area, tau):
    s = 0.0
    for e in range(points.size):
        s += area[points[e]] * (1.0 - math.exp(-h[e] / tau))
    return s


@dataclass(eq=False)
class StereoRefiner:
    """:class:`planner.ga.Refiner` on the stereo fitness: the same candidate moves (one a
    round per image, Gaussian steps, one in ten a jump to another image, the one-fifth
    rule), each kept when it raises C + Fc + S (the scorer's weights) given the moves kept
    before it. A move re-scores only the points the image saw before or sees after it,
    from per-point view rows (at most ``cap`` views a point)."""

    site: object
    scorer: StereoScorer
    step_m: float
    step_deg: float
    fixed_views: np.ndarray | None = None
    cap: int = 64
    passes: int = 0
    scale: np.ndarray | None = None
    views: np.ndarray | None = None
    state: object = None

    def _load(self, views: np.ndarray) -> None:
        sc = self.scorer
        n_fixed = 0 if self.fixed_views is None else len(self.fixed_views)
        allv = views if not n_fixed else np.concatenate([self.fixed_views, views])
        lists = sc.nominal.image_lists(allv)
        self.passes += len(views)
        T = sc.terrain.n_points
        self._pv = np.zeros((T, self.cap), np.int32)
        self._pc = np.zeros(T, np.int32)
        for i in range(len(lists)):
            _row_add(self._pv, self._pc, lists.get(i)[0], i)
        self._lists = [lists.get(i) for i in range(len(lists))]
        self._cams = np.ascontiguousarray(np.where(np.isfinite(allv[:, :3]), allv[:, :3], 0.0))
        self._n_fixed = n_fixed
        self.views = views.copy()
        self.state = sc.nominal.plan_state(lists)
        every = np.arange(T, dtype=np.int64)
        self._h = np.zeros(T)
        self._rows_h(every, self._h)
        self._s = float(_q_sum(every, self._h, sc._area, sc.params.tau))

    def _rows_h(self, points: np.ndarray, out: np.ndarray) -> None:
        sc, t, pr = self.scorer, self.scorer.terrain, self.scorer.params
        _rows_h(points, self._pv, self._pc, t.point_enu_m, t.normal_enu, self._cams,
                float(sc.nominal.max_range_m), sc._ifov, *sc._tables, float(pr.gamma),
                pr.m_best, pr.k_best, out)

    @property
    def fitness(self) -> float:
        st = self.state
        return float(self.scorer.nominal.fitness_of(st.coverage, st.functional_coverage)
                     + self.scorer.nominal.weights.stereo * self._s)

    def _try(self, k: int, cand: np.ndarray, new) -> bool:
        """Move image ``k`` of the plan to ``cand`` (its lists ``new``) when that raises
        the fitness; returns whether it did."""
        sc, st = self.scorer, self.state
        i = self._n_fixed + k
        old = self._lists[i]
        before = self.fitness
        ds0, df0 = st.n_seen, st.n_functional
        st.remove(*old)
        st.add(*new)
        _row_remove(self._pv, self._pc, old[0], i)
        _row_add(self._pv, self._pc, new[0], i)
        cam0 = self._cams[i].copy()
        self._cams[i] = cand[:3]
        pts = np.unique(np.concatenate([old[0], new[0]])).astype(np.int64)
        h_new = np.empty(len(pts))
        self._rows_h(pts, h_new)
        area, tau = sc._area, sc.params.tau
        d_s = _q_sum(pts, h_new, area, tau) - _q_sum(pts, self._h[pts], area, tau)
        s_before = self._s
        self._s += d_s
        if self.fitness > before + 1e-12:
            self._h[pts] = h_new
            self._lists[i] = new
            self.views[k] = cand
            return True
        self._s = s_before  # undo
        _row_remove(self._pv, self._pc, new[0], i)
        _row_add(self._pv, self._pc, old[0], i)
        self._cams[i] = cam0
        st.remove(*new)
        st.add(*old)
        assert st.n_seen == ds0 and st.n_functional == df0
        return False

    def refine(self, views: np.ndarray, rounds: int, rng: np.random.Generator) -> np.ndarray:
        """``views`` (n, 5) after ``rounds`` rounds of moves; its fitness is
        :attr:`fitness` (and ``state`` the nominal per-point bins)."""
        from planner.ga import move_candidates, one_fifth_rule
        if self.views is None or not np.array_equal(self.views, views):
            self._load(views)
        n = len(self.views)
        step0 = np.array([self.step_m] * 3 + [self.step_deg] * 2)
        scale = step0.copy() if self.scale is None else self.scale
        for _ in range(rounds):
            cand = move_candidates(self.site, self.views, scale, rng)
            new = self.scorer.nominal.image_lists(cand)
            self.passes += n
            kept = sum(self._try(int(k), cand[k], new.get(int(k))) for k in rng.permutation(n))
            scale = one_fifth_rule(scale, kept, n, step0)
        self.scale = scale
        return self.views.copy()
