"""Exact symmetric TSP (the paper's §2.1.5 binary program), with a heuristic fallback.

The exact solver is the Dantzig-Fulkerson-Johnson model: one binary variable per edge,
degree 2 at every node, and subtour-elimination cuts added lazily: HiGHS solves the
binary program, every connected component of the solution that is not the whole tour
gets the cut sum(x_e, e inside S) <= |S| - 1, and it solves again, each time
warm-started from the best tour known. A tour without subtours is optimal for the full
model. The first tour comes from the heuristic (nearest neighbour, then 2-opt and Or-opt
in an iterated local search with double-bridge kicks), so that a time limit always
leaves a tour, and the bound of the last relaxation gives its gap.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from planner.errors import PlanError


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
    def length(self) -> float:
        """``length_m`` under its old name, until callers move."""
        return self.length_m

    @property
    def gap(self) -> float:
        return 0.0 if self.length_m <= 0 else max(0.0, (self.length_m - self.lower_bound) /
                                                   self.length_m)


def euclidean_matrix(points: np.ndarray) -> np.ndarray:
    """(n, n) Euclidean distances between points (n, d)."""
    from scipy.spatial.distance import cdist
    p = np.asarray(points, float)
    return cdist(p, p)


def tour_length(dist: np.ndarray, order: np.ndarray) -> float:
    order = np.asarray(order)
    return float(dist[order, np.roll(order, -1)].sum())


# --- heuristic ---------------------------------------------------------------------


@nb.njit(cache=True)
def _nearest_neighbour(dist, start):
    n = dist.shape[0]
    order = np.empty(n, dtype=np.int64)
    used = np.zeros(n, dtype=np.bool_)
    order[0] = start
    used[start] = True
    for k in range(1, n):
        last = order[k - 1]
        best, bj = np.inf, -1
        for j in range(n):
            if not used[j] and dist[last, j] < best:
                best, bj = dist[last, j], j
        order[k] = bj
        used[bj] = True
    return order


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
def _length(dist, order):
    n = order.size
    s = 0.0
    for k in range(n):
        s += dist[order[k], order[(k + 1) % n]]
    return s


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


def _rotate(order: np.ndarray, start: int) -> np.ndarray:
    k = int(np.nonzero(order == start)[0][0])
    return np.roll(order, -k)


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


# --- large tours: neighbour lists, don't-look bits ------------------------------------

NEIGHBOURS = 10


@nb.njit(cache=True)
def _neighbour_lists(dist, k):
    """(n, k) the k nearest other nodes of each node, nearest first."""
    n = dist.shape[0]
    k = min(k, n - 1)
    out = np.empty((n, k), dtype=np.int64)
    best = np.empty(k)
    for a in range(n):
        m = 0  # insertion into a sorted list of the k best: O(n k) a row
        for c in range(n):
            if c == a:
                continue
            dc = dist[a, c]
            if m == k and dc >= best[k - 1]:
                continue
            j = m if m < k else k - 1
            while j > 0 and best[j - 1] > dc:
                best[j] = best[j - 1]
                out[a, j] = out[a, j - 1]
                j -= 1
            best[j] = dc
            out[a, j] = c
            if m < k:
                m += 1
    return out


@nb.njit(cache=True)
def _reverse(t, pos, i, j):
    """Reverse the cyclic stretch of positions i..j (forward), or its complement when
    shorter: the same cycle either way; updates ``pos``."""
    n = t.size
    m = (j - i) % n + 1
    if 2 * m > n:  # the complement j+1 .. i-1
        i, j = (j + 1) % n, (i - 1) % n
        m = n - m
    for k in range(m // 2):
        a, b = (i + k) % n, (j - k) % n
        ca, cb = t[a], t[b]
        t[a], t[b] = cb, ca
        pos[cb], pos[ca] = a, b


@nb.njit(cache=True)
def _move_segment(t, pos, i, m, j, rev):
    """Move the m nodes at positions i.. (cyclic) to just after position j (outside the
    segment), reversed when ``rev``, shifting the shorter stretch between."""
    n = t.size
    seg = np.empty(m, dtype=t.dtype)
    for k in range(m):
        seg[k] = t[(i + k) % n]
    if rev:
        seg = seg[::-1].copy()
    fwd = (j - (i + m - 1)) % n  # nodes after the segment up to j
    back = (i - 1 - j) % n       # nodes after j up to the segment
    if fwd <= back:
        for k in range(fwd):
            c = t[(i + m + k) % n]
            t[(i + k) % n] = c
            pos[c] = (i + k) % n
        base = i + fwd
    else:
        for k in range(back - 1, -1, -1):
            c = t[(j + 1 + k) % n]
            t[(j + 1 + k + m) % n] = c
            pos[c] = (j + 1 + k + m) % n
        base = j + 1
    for k in range(m):
        t[(base + k) % n] = seg[k]
        pos[seg[k]] = (base + k) % n


@nb.njit(cache=True)
def _improve_node(dist, t, pos, nbr, a):
    """The first improving 2-opt or Or-opt move around node ``a`` (applied); returns its
    gain and the nodes whose neighbourhood changed (-1 padded)."""
    n = t.size
    touched = -np.ones(8, dtype=np.int64)
    for direction in (1, -1):
        pa = pos[a]
        b = t[(pa + direction) % n]
        dab = dist[a, b]
        for c in nbr[a]:
            dac = dist[a, c]
            if dac >= dab:
                break
            pc = pos[c]
            d = t[(pc + direction) % n]
            if d == a or c == b:
                continue
            gain = dab + dist[c, d] - dac - dist[b, d]
            if gain > 1e-10:
                if direction == 1:
                    _reverse(t, pos, pos[b], pc)
                else:
                    _reverse(t, pos, pa, pos[d])
                touched[0], touched[1], touched[2], touched[3] = a, b, c, d
                return gain, touched
    # Or-opt: the segment of 1-3 nodes starting at a (forward), to beside a neighbour.
    for m in range(1, 4):
        if m + 3 > n:
            break
        i = pos[a]
        s0, s1 = t[i], t[(i + m - 1) % n]
        p, q = t[(i - 1) % n], t[(i + m) % n]
        remove = dist[p, s0] + dist[s1, q] - dist[p, q]
        if remove <= 1e-10:
            continue
        for end in (s0, s1):
            for c in nbr[end]:
                if dist[end, c] >= remove:
                    break
                pc = pos[c]
                if (pc - i) % n < m:
                    continue
                for side in (0, 1):  # the edge c -> next, or prev -> c
                    u = c if side == 0 else t[(pc - 1) % n]
                    pu = pos[u]
                    v = t[(pu + 1) % n]
                    if (pu - i) % n < m or (pos[v] - i) % n < m or u == p:
                        continue
                    duv = dist[u, v]
                    fwd = dist[u, s0] + dist[s1, v] - duv
                    rev = dist[u, s1] + dist[s0, v] - duv
                    add = min(fwd, rev)
                    if remove - add > 1e-10:
                        _move_segment(t, pos, i, m, pu, rev < fwd)
                        touched[0], touched[1], touched[2], touched[3] = p, q, s0, s1
                        touched[4], touched[5] = u, v
                        return remove - add, touched
    return 0.0, touched


@nb.njit(cache=True)
def _local_search_nl(dist, t, pos, nbr, queue, active, head, tail):
    """Don't-look-bit local search from the active nodes (a circular queue); returns
    the total gain. Each pass costs O(n k) evaluations plus the moves it applies."""
    n = t.size
    gain = 0.0
    count = (tail - head) % (n + 1)
    while count > 0:
        a = queue[head]
        head = (head + 1) % (n + 1)
        count -= 1
        active[a] = False
        while True:
            g, touched = _improve_node(dist, t, pos, nbr, a)
            if g <= 0.0:
                break
            gain += g
            for c in touched:
                if c >= 0 and not active[c]:
                    active[c] = True
                    queue[tail] = c
                    tail = (tail + 1) % (n + 1)
                    count += 1
    return gain


@nb.njit(cache=True)
def _optimise_nl(dist, t, nbr):
    """Local search of tour t (in place) from every node; returns t."""
    n = t.size
    pos = np.empty(n, dtype=np.int64)
    for k in range(n):
        pos[t[k]] = k
    queue = np.empty(n + 1, dtype=np.int64)
    queue[:n] = t
    active = np.ones(n, dtype=np.bool_)
    _local_search_nl(dist, t, pos, nbr, queue, active, 0, n)
    return t


@nb.njit(cache=True)
def _perturb_nl(dist, t, nbr, kicks, window, seed):
    """``kicks`` local double-bridge kicks (two adjacent stretches of at most ``window``
    nodes swapped), each followed by a local search from the nodes it touched; a kick
    is kept when the tour got shorter. Returns the tour (a copy) and its length."""
    np.random.seed(seed)
    n = t.size
    pos = np.empty(n, dtype=np.int64)
    for k in range(n):
        pos[t[k]] = k
    queue = np.empty(n + 1, dtype=np.int64)
    active = np.zeros(n, dtype=np.bool_)
    length = _length(dist, t)
    saved = t.copy()
    for _ in range(kicks):
        i = np.random.randint(0, n)
        la = np.random.randint(1, window + 1)
        lb = np.random.randint(1, window + 1)
        if la + lb + 2 > n:
            continue
        # ... t[i] | A (la) | B (lb) | t[i+la+lb+1] ...  ->  ... t[i] | B | A | ...
        p, a0, a1 = t[i], t[(i + 1) % n], t[(i + la) % n]
        b0, b1, q = t[(i + la + 1) % n], t[(i + la + lb) % n], t[(i + la + lb + 1) % n]
        delta = (dist[p, b0] + dist[b1, a0] + dist[a1, q]
                 - dist[p, a0] - dist[a1, b0] - dist[b1, q])
        saved[:] = t
        _move_segment(t, pos, (i + la + 1) % n, lb, i, False)
        tail = 0
        for c in (p, a0, a1, b0, b1, q):
            if not active[c]:
                active[c] = True
                queue[tail] = c
                tail += 1
        gain = _local_search_nl(dist, t, pos, nbr, queue, active, 0, tail)
        if delta - gain < -1e-10:
            length += delta - gain
        else:
            t[:] = saved
            for k in range(n):
                pos[t[k]] = k
    return t, length


def fast_tour(dist: np.ndarray, start: int = 0, time_limit_s: float = 10.0, seed: int = 0,
              neighbours: int = NEIGHBOURS) -> np.ndarray:
    """A good closed tour (n,) from ``start`` for large n, within ``time_limit_s``.

    Stops early when 5 n kicks (at least 5,000) in a row shorten nothing.
    Nearest neighbour, then 2-opt and Or-opt (segments of 1-3 nodes, either way round)
    over each node's ``neighbours`` nearest nodes with don't-look bits, so a pass costs
    O(n k) move evaluations (the array tour makes an applied move O(n) at worst); then,
    while time is left, local double-bridge kicks each repaired by the same search from
    the nodes it touched.
    """
    t0 = time.perf_counter()
    d = _check(dist)
    n = len(d)
    if n <= 3:
        return np.roll(np.arange(n), -start)
    nbr = _neighbour_lists(d, neighbours)
    tour = _optimise_nl(d, _nearest_neighbour(d, int(start)), nbr)
    length, k, stalled = _length(d, tour), 0, 0
    # Kicks until the time is up or 5 n of them (at least 5,000) in a row found nothing.
    while time.perf_counter() - t0 < time_limit_s and n >= 8 and stalled < max(5 * n, 5000):
        tour, new = _perturb_nl(d, tour, nbr, 100, max(2, min(50, n // 8)), int(seed) + k)
        stalled = 0 if new < length - 1e-9 else stalled + 100
        length, k = min(length, new), k + 1
    return _rotate(tour, start)


@nb.njit(cache=True)
def _one_tree(d, pi):
    """(value, degrees) of the minimum 1-tree of the weights d_ij + pi_i + pi_j (made on
    the fly: no n x n copy): a spanning tree of nodes 1..n-1 (Prim, O(n^2)) plus node
    0's two cheapest edges."""
    n = d.shape[0]
    deg = np.zeros(n, dtype=np.int64)
    in_tree = np.zeros(n, dtype=np.bool_)
    key = np.full(n, np.inf)
    parent = -np.ones(n, dtype=np.int64)
    key[1] = 0.0
    total = 0.0
    for _ in range(n - 1):
        u, best = -1, np.inf
        for v in range(1, n):
            if not in_tree[v] and key[v] < best:
                best, u = key[v], v
        in_tree[u] = True
        total += best
        if parent[u] >= 0:
            deg[u] += 1
            deg[parent[u]] += 1
        for v in range(1, n):
            wv = d[u, v] + pi[u] + pi[v]
            if not in_tree[v] and wv < key[v]:
                key[v] = wv
                parent[v] = u
    a, b = -1, -1
    for v in range(1, n):
        wv = d[0, v] + pi[v]
        if a < 0 or wv < d[0, a] + pi[a]:
            a, b = v, a
        elif b < 0 or wv < d[0, b] + pi[b]:
            b = v
    total += d[0, a] + d[0, b] + 2 * pi[0] + pi[a] + pi[b]
    deg[0] = 2
    deg[a] += 1
    deg[b] += 1
    return total, deg


@nb.njit(cache=True)
def _two_shortest_sum(d):
    """Sum over nodes of their two shortest edges: twice a lower bound on any tour."""
    n = d.shape[0]
    total = 0.0
    for a in range(n):
        b1, b2 = np.inf, np.inf
        for c in range(n):
            if c != a:
                x = d[a, c]
                if x < b1:
                    b1, b2 = x, b1
                elif x < b2:
                    b2 = x
        total += b1 + b2
    return total


def one_tree_bound(d: np.ndarray, upper_m: float, deadline_s: float,
                   max_steps: int = 100) -> float:
    """Held-Karp 1-tree lower bound by subgradient steps, stopped at ``deadline_s``
    (``time.perf_counter()``); at least the first 1-tree (or, without time even for
    that, half the sum of each node's two shortest edges)."""
    n = len(d)
    best = 0.5 * float(_two_shortest_sum(d))
    pi = np.zeros(n)
    step = 2.0
    for _ in range(max_steps):
        if time.perf_counter() > deadline_s:
            break
        value, deg = _one_tree(d, pi)
        value -= 2.0 * pi.sum()
        best = max(best, float(value))
        g = (deg - 2).astype(np.float64)
        if not np.any(g):
            break
        pi += step * (upper_m - value) / max(float(g @ g), 1e-12) * g
        step *= 0.95
    return best


# --- exact ---------------------------------------------------------------------------


@nb.njit(cache=True)
def _matrix_fault(d):
    """0: fine; 1: negative or non-finite entry; 2: not symmetric (no n x n temporaries)."""
    n = d.shape[0]
    for i in range(n):
        for j in range(n):
            x = d[i, j]
            if not np.isfinite(x) or x < 0:
                return 1
            if j > i and abs(x - d[j, i]) > 1e-8 + 1e-5 * abs(d[j, i]):
                return 2
    return 0


def _check(dist: np.ndarray) -> np.ndarray:
    d = np.ascontiguousarray(dist, dtype=np.float64)
    if d.ndim != 2 or d.shape[0] != d.shape[1]:
        raise PlanError(f"distance matrix shape {d.shape}: expected (n, n)")
    fault = _matrix_fault(d)
    if fault == 1:
        raise PlanError("distance matrix has negative or non-finite entries")
    if fault == 2:
        raise PlanError("distance matrix is not symmetric")
    return d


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
