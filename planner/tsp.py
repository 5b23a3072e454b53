"""Exact symmetric TSP (the paper's §2.1.5 binary program), with a heuristic fallback.

The exact solver is the Dantzig-Fulkerson-Johnson model: one binary variable per edge,
degree 2 at every node, and subtour-elimination cuts added lazily: HiGHS solves the
binary program, every connected component of the solution that is not the whole tour
gets the cut sum(x_e, e inside S) <= |S| - 1, and it solves again, each time
warm-started from the best tour known. A tour without subtours is optimal for the full
model. The first tour comes from the heuristic (nearest neighbour, then 2-opt and Or-opt
in an iterated local search with double-bridge kicks), so that a time limit always
leaves a tour, and the bound of the last relaxation gives its gap. After the subtour
cuts, blossom (2-matching) cuts close the half-integral gaps of odd lattices.

Above ``exact_max_nodes`` the tour comes from :func:`planner.tour_search.fast_tour` and
its bound from :func:`planner.tour_search.one_tree_bound`, both within the time limit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from planner.tour_search import (_check, _length, _nearest_neighbour, _rotate,  # noqa: F401
                                 fast_tour, one_tree_bound, tour_length)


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
    done, chunk = 0, 50
    while done < kicks and time.perf_counter() - t0 < time_limit_s:
        k = min(chunk, kicks - done)
        tour = _ils(dist, tour, k, int(seed) + done)
        done += k
    return _rotate(tour, start)


# --- exact ---------------------------------------------------------------------------


def _components(n: int, edges: np.ndarray) -> list[np.ndarray]:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    g = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    k, labels = connected_components(g, directed=False)
    return [np.nonzero(labels == c)[0] for c in range(k)]


def _order_from_edges(n: int, edges: np.ndarray, start: int) -> np.ndarray:
    nbr = [[] for _ in range(n)]
    for a, b in edges:
        nbr[a].append(b)
        nbr[b].append(a)
    order = [start]
    prev, cur = -1, start
    for _ in range(n - 1):
        nxt = nbr[cur][0] if nbr[cur][0] != prev else nbr[cur][1]
        order.append(nxt)
        prev, cur = cur, nxt
    return np.array(order)


def _new_highs():
    """A silent HiGHS instance. The core class is used because ``highspy.Highs`` logs
    HiGHS's banner while it sets up its callbacks, before any option can be set; with
    ``output_flag`` off first, HiGHS itself prints nothing (the planner prints nothing,
    and ``--json`` output must stay clean)."""
    from highspy import _core

    h = _core._Highs()
    h.setOptionValue("output_flag", False)
    return h


def solve_tsp(dist: np.ndarray, start: int = 0, time_limit_s: float = 60.0,
              exact_max_nodes: int = 300, integral: bool = False, seed: int = 0) -> Tour:
    """Shortest closed tour through all nodes of the symmetric matrix ``dist`` (n, n).

    Exact (DFJ + lazy subtour cuts, HiGHS) up to ``exact_max_nodes``; beyond, the
    neighbour-list heuristic (:func:`fast_tour`) with a Held-Karp bound. Everything,
    bounds included, runs within ``time_limit_s`` (beyond it: the best tour and the best
    bound found, plus at most one 1-tree of overrun). ``integral``: lengths are
    integers (TSPLIB), so a gap below 1 proves optimality.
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
    return _solve_exact(d, start, best, t0, time_limit_s, integral)


def _solve_exact(d: np.ndarray, start: int, best: np.ndarray, t0: float, time_limit_s: float,
                 integral: bool) -> Tour:
    """The DFJ binary program warm-started from the tour ``best``, within the limit."""
    import highspy

    n = len(d)
    deadline = t0 + time_limit_s
    best_len = tour_length(d, best)
    iu, ju = np.triu_indices(n, 1)
    m = len(iu)
    edge_id = -np.ones((n, n), dtype=np.int64)
    edge_id[iu, ju] = np.arange(m)
    edge_id[ju, iu] = np.arange(m)
    h = _new_highs()
    h.setOptionValue("mip_rel_gap", 0.0)
    h.setOptionValue("mip_abs_gap", 1.0 - 1e-6 if integral else 1e-9)
    h.setOptionValue("threads", 1)
    h.addCols(m, d[iu, ju], np.zeros(m), np.ones(m), 0, np.array([], np.int32),
              np.array([], np.int32), np.array([], np.float64))
    # Degree 2 at every node.
    rows = [edge_id[v][np.arange(n) != v] for v in range(n)]
    starts = np.arange(0, n * (n - 1), n - 1, dtype=np.int32)
    h.addRows(n, np.full(n, 2.0), np.full(n, 2.0), n * (n - 1), starts,
              np.concatenate(rows).astype(np.int32), np.ones(n * (n - 1)))
    lower = _lp_cut_phase(h, d, iu, ju, edge_id, t0 + 0.5 * time_limit_s)
    h.changeColsIntegrality(m, np.arange(m, dtype=np.int32),
                            np.full(m, highspy.HighsVarType.kInteger))
    # Leave a little time for the 1-tree bound after a MILP that times out.
    milp_end = deadline - min(0.05 * time_limit_s, 2.0)
    while True:
        remaining = milp_end - time.perf_counter()
        if remaining <= 0:
            break
        h.setOptionValue("time_limit", float(remaining))
        sol = highspy.HighsSolution()
        x0 = np.zeros(m)
        x0[edge_id[best, np.roll(best, -1)]] = 1.0
        sol.col_value = x0.tolist()
        h.setSolution(sol)
        h.run()
        status = h.getModelStatus()
        info = h.getInfo()
        if math.isfinite(info.mip_dual_bound):
            lower = max(lower, float(info.mip_dual_bound))
        if status != highspy.HighsModelStatus.kOptimal:
            break  # time limit (or worse): keep the best tour and the bound
        x = np.asarray(h.getSolution().col_value)
        chosen = np.nonzero(x > 0.5)[0]
        edges = np.stack([iu[chosen], ju[chosen]], axis=1)
        comps = _components(n, edges)
        if len(comps) == 1:
            order = _order_from_edges(n, edges, start)
            length = tour_length(d, order)
            if length <= best_len + 1e-9:
                best, best_len = order, length
            return Tour(best, best_len, True, best_len, time.perf_counter() - t0, "milp")
        for comp in comps:
            _add_subtour_cut(h, edge_id, comp)
        # Patch the subtours into a tour: an upper bound to warm-start the next solve.
        patched = _local_search(d, _patch(comps, d, start))
        pl = tour_length(d, patched)
        if pl < best_len - 1e-9:
            best, best_len = _rotate(patched, start), pl
    lower = max(lower, one_tree_bound(d, best_len, deadline))
    return Tour(best, best_len, best_len - lower <= (1.0 - 1e-6 if integral else 1e-9) * (
        1 if integral else max(1.0, best_len)), min(lower, best_len),
        time.perf_counter() - t0, "milp-timeout")


def _add_subtour_cut(h, edge_id: np.ndarray, comp: np.ndarray) -> None:
    """sum(x_e, e inside S) <= |S| - 1."""
    import highspy
    ids = edge_id[np.ix_(comp, comp)][np.triu_indices(len(comp), 1)]
    h.addRow(-highspy.kHighsInf, float(len(comp) - 1), len(ids), ids.astype(np.int32),
             np.ones(len(ids)))


def _lp_cut_phase(h, d, iu, ju, edge_id, deadline_s, max_rounds=200) -> float:
    """Solve the LP relaxation and add violated subtour cuts until none is left, then
    blossom cuts (:func:`_add_blossom_cuts`) while they are found.

    Subtour separation is exact: a set S with x(delta(S)) < 2 is found by max-flow from
    node 0 to every other node over the support graph (capacities x_e, scaled to
    integers).
    Returns the LP bound (a valid lower bound on the tour length).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order, maximum_flow

    import highspy

    n = len(d)
    bound = 0.0
    scale = 1_000_000
    for _ in range(max_rounds):
        remaining = deadline_s - time.perf_counter()
        if remaining <= 0:
            break
        h.setOptionValue("time_limit", float(remaining))
        h.run()
        if h.getModelStatus() != highspy.HighsModelStatus.kOptimal:
            break
        bound = max(bound, float(h.getInfo().objective_function_value))
        x = np.asarray(h.getSolution().col_value)
        sup = np.nonzero(x > 1e-7)[0]
        cap = np.round(x[sup] * scale).astype(np.int32)
        rows = np.concatenate([iu[sup], ju[sup]])
        cols = np.concatenate([ju[sup], iu[sup]])
        g = csr_matrix((np.concatenate([cap, cap]), (rows, cols)), shape=(n, n))
        cuts = []
        seen_sets = set()
        comps = _components(n, np.stack([iu[sup], ju[sup]], axis=1))
        if len(comps) > 1:
            cuts = comps
        else:
            for t in range(1, n):
                if time.perf_counter() > deadline_s:
                    break
                res = maximum_flow(g, 0, t)
                if res.flow_value >= 2 * scale - n:  # rounding slack
                    continue
                resid = g - res.flow
                resid.data[resid.data < 0] = 0
                resid.eliminate_zeros()
                side = np.sort(breadth_first_order(resid, 0, directed=True,
                                                   return_predecessors=False))
                key = side.tobytes()
                if 1 < len(side) < n and key not in seen_sets:
                    seen_sets.add(key)
                    cuts.append(side)
        for comp in cuts:
            if len(comp) > n // 2:  # the same cut, written on the smaller side
                comp = np.setdiff1d(np.arange(n), comp)
            _add_subtour_cut(h, edge_id, comp)
        if not cuts and not _add_blossom_cuts(h, x, iu, ju, edge_id, n):
            break
    return bound


def _add_blossom_cuts(h, x: np.ndarray, iu: np.ndarray, ju: np.ndarray, edge_id: np.ndarray,
                      n: int) -> int:
    """Add the violated 2-matching (blossom) inequalities the Padberg-Hong heuristic finds;
    returns how many.

    Handles are the connected components of the fractional edges (0 < x < 1); teeth the
    edges at 1 that leave a handle. With an odd number k >= 3 of disjoint teeth,
    x(E(H)) + sum x(teeth) <= |H| + (k - 1) / 2 holds for every tour but not for x (whose
    left side is |H| + k / 2): the cut that closes the half-integral gaps of lattice
    tours, which subtour cuts cannot.
    """
    import highspy

    frac = np.nonzero((x > 1e-6) & (x < 1 - 1e-6))[0]
    ones = np.nonzero(x >= 1 - 1e-6)[0]
    if not len(frac):
        return 0
    added = 0
    for handle in _components(n, np.stack([iu[frac], ju[frac]], axis=1)):
        if len(handle) < 3:
            continue
        inside = np.zeros(n, bool)
        inside[handle] = True
        while True:  # an outside node on two teeth joins the handle (teeth stay disjoint)
            a, b = iu[ones], ju[ones]
            cross = inside[a] != inside[b]
            outer = np.where(inside[a[cross]], b[cross], a[cross])
            shared = np.unique(outer[np.bincount(outer, minlength=n)[outer] > 1])
            if not len(shared):
                break
            inside[shared] = True
        k = int(cross.sum())
        if k < 3 or k % 2 == 0:
            continue
        members = np.nonzero(inside)[0]
        ids = np.concatenate([edge_id[np.ix_(members, members)][np.triu_indices(len(members), 1)],
                              ones[cross]])
        rhs = len(members) + (k - 1) / 2
        if x[ids].sum() > rhs + 1e-6:
            h.addRow(-highspy.kHighsInf, float(rhs), len(ids), ids.astype(np.int32),
                     np.ones(len(ids)))
            added += 1
    return added


def _patch(comps: list[np.ndarray], d: np.ndarray, start: int) -> np.ndarray:
    """Concatenate the subtours greedily by nearest entry: a feasible (poor) tour."""
    remaining = [list(c) for c in comps]
    order = [start]
    for c in remaining:
        if start in c:
            c.remove(start)
    pool = [v for c in remaining for v in c]
    while pool:
        last = order[-1]
        k = int(np.argmin(d[last, pool]))
        order.append(pool.pop(k))
    return np.array(order, dtype=np.int64)
