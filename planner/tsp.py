"""Exact symmetric TSP (the paper's §2.1.5 binary program), with a heuristic fallback.

The exact solver is a branch-and-cut on the Dantzig-Fulkerson-Johnson model
(:mod:`planner.tsp_branch`): one variable per edge, degree 2 at every node, subtour and
blossom cuts separated at every node of the search tree, branching on fractional edges.
The first tour comes from the heuristic (nearest neighbour, then 2-opt and Or-opt in an
iterated local search with double-bridge kicks), so that a time limit always leaves a
tour, and the open nodes' bounds give its gap. A tour is only called optimal when the
search finished: its bound then equals its length (within 1e-9 of it, or within 1 for
integral lengths).

Above ``exact_max_nodes`` the tour comes from :func:`planner.tour_search.fast_tour` and
its bound from :func:`planner.tour_search.one_tree_bound`, both within the time limit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from planner.tour_search import (_check, _length, _nearest_neighbour, _rotate,  # noqa: F401
                                 fast_tour, one_tree_bound, tour_length)
from planner.tsp_branch import branch_and_cut


@dataclass(frozen=True, eq=False)
class Tour:
    """A closed tour: ``order`` (n,) visits every node once, starting at the start node.

    ``length_m``: its length (in the matrix's unit: metres for flight tours);
    ``lower_bound`` is a proven bound on the optimum; ``gap`` = (length - bound) / length.
    """

    order: np.ndarray
    length_m: float
    optimal: bool
    lower_bound: float
    seconds: float
    method: str

    @property
    def gap(self) -> float:
        return 0.0 if self.length_m <= 0 else max(0.0, (self.length_m - self.lower_bound) /
                                                   self.length_m)


def euclidean_matrix(points: np.ndarray) -> np.ndarray:
    """(n, n) Euclidean distances between points (n, d)."""
    from scipy.spatial.distance import cdist
    p = np.asarray(points, float)
    return cdist(p, p)


# --- heuristic ---------------------------------------------------------------------


@nb.njit(cache=True)
def _two_opt(dist, order):
    """First-improvement 2-opt until no move shortens the tour (in place)."""
    n = order.size
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            a, b = order[i], order[i + 1]
            for j in range(i + 2, n if i > 0 else n - 1):
                c, d = order[j], order[(j + 1) % n]
                delta = dist[a, c] + dist[b, d] - dist[a, b] - dist[c, d]
                if delta < -1e-10:
                    order[i + 1:j + 1] = order[i + 1:j + 1][::-1].copy()
                    improved = True
                    a, b = order[i], order[i + 1]
    return order


@nb.njit(cache=True)
def _or_opt(dist, order):
    """Move segments of 1-3 nodes elsewhere (either way round) while that helps."""
    n = order.size
    improved_any = False
    improved = True
    while improved:
        improved = False
        for seg in range(1, 4):
            if seg >= n - 2:
                break
            for i in range(1, n - seg + 1):
                # segment order[i : i+seg], neighbours p (before) and q (after)
                p = order[i - 1]
                s0, s1 = order[i], order[i + seg - 1]
                q = order[(i + seg) % n]
                remove = dist[p, s0] + dist[s1, q] - dist[p, q]
                best, bj, brev = -1e-10, -1, False
                for j in range(n):
                    if i - 1 <= j <= i + seg - 1:
                        continue
                    u, v = order[j], order[(j + 1) % n]
                    if v == s0 or u == s1:
                        continue
                    fwd = dist[u, s0] + dist[s1, v] - dist[u, v]
                    rev = dist[u, s1] + dist[s0, v] - dist[u, v]
                    if fwd - remove < best:
                        best, bj, brev = fwd - remove, j, False
                    if rev - remove < best:
                        best, bj, brev = rev - remove, j, True
                if bj >= 0:
                    segment = order[i:i + seg].copy()
                    if brev:
                        segment = segment[::-1].copy()
                    rest = np.concatenate((order[:i], order[i + seg:]))
                    u = order[bj]
                    pos = 0
                    for k in range(rest.size):
                        if rest[k] == u:
                            pos = k
                            break
                    order[:] = np.concatenate((rest[:pos + 1], segment, rest[pos + 1:]))
                    improved = True
                    improved_any = True
                    break
            if improved:
                break
    return improved_any


@nb.njit(cache=True)
def _local_search(dist, order):
    while True:
        _two_opt(dist, order)
        if not _or_opt(dist, order):
            return order


@nb.njit(cache=True)
def _ils(dist, start_tour, kicks, seed):
    """Iterated local search from a locally optimal tour; returns the best tour found."""
    np.random.seed(seed)
    n = dist.shape[0]
    best = start_tour.copy()
    best_len = _length(dist, best)
    if n < 8:
        return best
    cur = best.copy()
    cur_len = best_len
    for _ in range(kicks):
        # Double bridge: cut into 4 parts A B C D (A keeps the start) -> A C B D.
        cuts = np.sort(np.random.choice(np.arange(1, n), 3, replace=False))
        i, j, k = cuts[0], cuts[1], cuts[2]
        cand = np.concatenate((cur[:i], cur[j:k], cur[i:j], cur[k:]))
        _local_search(dist, cand)
        cl = _length(dist, cand)
        if cl < cur_len - 1e-10:
            cur, cur_len = cand, cl
            if cl < best_len - 1e-10:
                best, best_len = cand.copy(), cl
    return best


def heuristic_tour(dist: np.ndarray, start: int = 0, kicks: int | None = None, seed: int = 0,
                   time_limit_s: float = 10.0) -> np.ndarray:
    """A good closed tour (n,) from ``start``: nearest neighbour + 2-opt + Or-opt, then an
    iterated local search (double-bridge kicks; ``kicks`` default 8 n, stopped after
    ``time_limit_s``)."""
    dist = _check(dist)
    n = len(dist)
    if n <= 3:
        return np.roll(np.arange(n), -start)
    t0 = time.perf_counter()
    kicks = 8 * n if kicks is None else kicks
    tour = _local_search(dist, _nearest_neighbour(dist, int(start)))
    return _rotate(_more_kicks(dist, tour, kicks, seed, t0 + time_limit_s), start)


def _more_kicks(dist, tour, kicks, seed, deadline):
    """The iterated local search from ``tour``: ``kicks`` kicks, stopped at ``deadline``
    (``time.perf_counter()``) between chunks of 50."""
    done, chunk = 0, 50
    while done < kicks and time.perf_counter() < deadline:
        k = min(chunk, kicks - done)
        tour = _ils(dist, tour, k, int(seed) + done)
        done += k
    return tour


# --- exact ---------------------------------------------------------------------------


def solve_tsp(dist: np.ndarray, start: int = 0, time_limit_s: float = 60.0,
              exact_max_nodes: int = 300, integral: bool = False, seed: int = 0) -> Tour:
    """Shortest closed tour through all nodes of the symmetric matrix ``dist`` (n, n).

    Exact (branch-and-cut, :func:`planner.tsp_branch.branch_and_cut`, from the heuristic
    tour) up to ``exact_max_nodes``; beyond, the neighbour-list heuristic
    (:func:`fast_tour`) with a Held-Karp bound. Everything, bounds included, runs within
    ``time_limit_s`` (beyond it: the best tour and the best bound found, plus at most one
    1-tree of overrun). ``integral``: lengths are integers (TSPLIB), so a gap below 1
    proves optimality. ``optimal`` is only ever set by a finished proof.
    """
    t0 = time.perf_counter()
    deadline = t0 + time_limit_s
    d = _check(dist)
    n = len(d)
    if n <= 3:
        order = np.roll(np.arange(n), -start)
        length = tour_length(d, order) if n > 1 else 0.0
        return Tour(order, length, True, length, time.perf_counter() - t0, "trivial")
    if n > exact_max_nodes:
        best = fast_tour(d, start, 0.7 * time_limit_s, seed)
        best_len = tour_length(d, best)
        lower = one_tree_bound(d, best_len, deadline)
        return Tour(best, best_len, False, min(lower, best_len), time.perf_counter() - t0,
                    "heuristic")
    best = heuristic_tour(d, start, kicks=2 * n, seed=seed, time_limit_s=0.25 * time_limit_s)
    # Leave a little time for a 1-tree bound should the search not finish.
    bc_end = deadline - min(0.05 * time_limit_s, 2.0)
    # A search that does not finish at once gets a longer local search for its incumbent
    # (on the 9x11 lattice, 2 n kicks leave the tour 1.1 m above the optimum).
    def improve(tour):
        return _more_kicks(d, np.asarray(tour, dtype=np.int64), 30 * n, seed + 1,
                           time.perf_counter() + 0.1 * time_limit_s)

    r = branch_and_cut(d, start, best, bc_end, integral, improve=improve)
    if r.optimal:
        return Tour(_rotate(r.order, start), r.length, True, r.lower_bound,
                    time.perf_counter() - t0, "branch-and-cut")
    lower = max(r.lower_bound, one_tree_bound(d, r.length, deadline))
    return Tour(_rotate(r.order, start), r.length, False, min(lower, r.length),
                time.perf_counter() - t0, "branch-and-cut-timeout")
