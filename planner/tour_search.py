"""Tours for many nodes: neighbour-list local search and a Held-Karp bound, in time.

:func:`fast_tour`: nearest neighbour, then 2-opt and Or-opt over each node's nearest
neighbours with don't-look bits, then local double-bridge kicks while time is left.
:func:`one_tree_bound`: the Held-Karp 1-tree bound by subgradient steps, stopped at a
deadline. Shared helpers of :mod:`planner.tsp` (matrix check, lengths) live here too.
"""

from __future__ import annotations

import time

import numba as nb
import numpy as np

from planner.errors import PlanError

def tour_length(dist: np.ndarray, order: np.ndarray) -> float:
    order = np.asarray(order)
    return float(dist[order, np.roll(order, -1)].sum())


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
def _length(dist, order):
    n = order.size
    s = 0.0
    for k in range(n):
        s += dist[order[k], order[(k + 1) % n]]
    return s


def _rotate(order: np.ndarray, start: int) -> np.ndarray:
    k = int(np.nonzero(order == start)[0][0])
    return np.roll(order, -k)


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
