"""Cut separation for the exact TSP (:mod:`planner.tsp`): subtour and blossom cuts.

Every function takes the LP's edge values ``x`` (m,) over the edges ``iu[k] < ju[k]`` of
the complete graph on n nodes and returns node sets (subtour cuts) or (handle, teeth)
pairs (blossom cuts) that ``x`` violates; none of them touches the LP.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def _phase_cuts(w, limit):
    """Stoer-Wagner on the dense symmetric capacities ``w`` (n, n): every cut of a phase
    lighter than ``limit`` (the global minimum cut is one of them).

    Returns (masks (k, n) of one side of each cut, values (k,)). O(n^3) in all.
    """
    n = w.shape[0]
    cap = w.copy()
    group = np.arange(n)  # the merged vertex each original vertex belongs to
    alive = np.ones(n, dtype=np.bool_)
    masks = np.zeros((n, n), dtype=np.bool_)
    values = np.empty(n)
    found = 0
    key = np.empty(n)
    added = np.empty(n, dtype=np.bool_)
    for phase in range(n - 1):
        key[:] = 0.0
        added[:] = False
        prev, last = -1, -1
        for _ in range(n - phase):
            sel, best = -1, -1.0
            for v in range(n):
                if alive[v] and not added[v] and key[v] > best:
                    best, sel = key[v], v
            added[sel] = True
            prev, last = last, sel
            for v in range(n):
                if alive[v] and not added[v]:
                    key[v] += cap[sel, v]
        if key[last] < limit:
            for v in range(n):
                masks[found, v] = group[v] == last
            values[found] = key[last]
            found += 1
        for v in range(n):  # merge last into prev
            cap[prev, v] += cap[last, v]
            cap[v, prev] = cap[prev, v]
            if group[v] == last:
                group[v] = prev
        cap[prev, prev] = 0.0
        alive[last] = False
    return masks[:found], values[:found]


@nb.njit(cache=True)
def _labels(n, a, b):
    """Component label (its smallest node) of every node of the graph of edges a-b."""
    root = np.arange(n)
    for k in range(a.size):
        u, v = a[k], b[k]
        while root[u] != u:
            u = root[u]
        while root[v] != v:
            v = root[v]
        if u != v:
            root[max(u, v)] = min(u, v)
    for v in range(n):
        r = v
        while root[r] != r:
            r = root[r]
        root[v] = r
    return root


def components(n: int, iu: np.ndarray, ju: np.ndarray, sel: np.ndarray) -> list[np.ndarray]:
    """Connected components of the graph of the edges ``sel`` (indices into iu, ju)."""
    labels = _labels(n, iu[sel], ju[sel])
    return [np.nonzero(labels == c)[0] for c in np.unique(labels)]


@nb.njit(cache=True)
def _arcs(n, a, b, w):
    """CSR residual graph of the undirected edges a-b of capacity w: (start (n+1,),
    head, reverse arc, capacity)."""
    deg = np.zeros(n + 1, dtype=np.int64)
    for k in range(a.size):
        deg[a[k] + 1] += 1
        deg[b[k] + 1] += 1
    start = np.cumsum(deg)
    fill = start[:-1].copy()
    head = np.empty(2 * a.size, dtype=np.int64)
    rev = np.empty(2 * a.size, dtype=np.int64)
    cap = np.empty(2 * a.size)
    for k in range(a.size):
        i, j = fill[a[k]], fill[b[k]]
        head[i], head[j] = b[k], a[k]
        rev[i], rev[j] = j, i
        cap[i], cap[j] = w[k], w[k]
        fill[a[k]] += 1
        fill[b[k]] += 1
    return start, head, rev, cap


@nb.njit(cache=True)
def _min_cut(start, head, rev, cap0, s, t, limit):
    """Maximum s-t flow (Edmonds-Karp) and the source side of a minimum cut (the nodes
    reachable in the residual graph); stopped at ``limit`` (the side is then no cut)."""
    n = start.size - 1
    cap = cap0.copy()
    flow = 0.0
    pred = np.empty(n, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    while flow < limit:
        pred[:] = -1
        pred[s] = -2
        queue[0], qh, qt = s, 0, 1
        while qh < qt and pred[t] == -1:
            u = queue[qh]
            qh += 1
            for k in range(start[u], start[u + 1]):
                v = head[k]
                if pred[v] == -1 and cap[k] > 1e-12:
                    pred[v] = k
                    queue[qt] = v
                    qt += 1
        if pred[t] == -1:
            break
        push, v = np.inf, t
        while v != s:
            k = pred[v]
            push = min(push, cap[k])
            v = head[rev[k]]
        v = t
        while v != s:
            k = pred[v]
            cap[k] -= push
            cap[rev[k]] += push
            v = head[rev[k]]
        flow += push
    side = pred != -1
    return flow, side


def subtour_cuts(x: np.ndarray, iu: np.ndarray, ju: np.ndarray, n: int,
                 eps: float = 1e-6) -> list[np.ndarray]:
    """Node sets S (the smaller side, 2 <= |S| <= n/2) with x(delta(S)) < 2 - eps.

    Exact: the components of the support graph when it falls apart, else every
    Stoer-Wagner phase cut below 2 (the minimum cut among them), so no violated subtour
    cut is left when this returns nothing.
    """
    support = np.nonzero(x > 1e-9)[0]
    comps = components(n, iu, ju, support)
    if len(comps) > 1:
        sets = comps
    else:
        w = np.zeros((n, n))
        w[iu[support], ju[support]] = x[support]
        w[ju[support], iu[support]] = x[support]
        masks, _ = _phase_cuts(w, 2.0 - eps)
        sets = [np.nonzero(m)[0] for m in masks]
    out, seen = [], set()
    for s in sets:
        if 2 * len(s) > n:
            s = np.setdiff1d(np.arange(n), s)
        key = s.tobytes()
        if len(s) >= 2 and key not in seen:
            seen.add(key)
            out.append(s)
    return out


def blossom_cuts(x: np.ndarray, iu: np.ndarray, ju: np.ndarray, n: int,
                 eps: float = 1e-6) -> list[tuple[np.ndarray, np.ndarray]]:
    """Violated 2-matching (blossom) inequalities by the Padberg-Hong heuristic, as
    (handle nodes, tooth edge indices).

    Handles are the connected components of the fractional edges (0 < x < 1), grown by
    outside nodes that two teeth share; teeth are the edges at 1 leaving a handle. With
    an odd number k >= 3 of them, x(E(H)) + x(teeth) <= |H| + (k - 1) / 2 holds for
    every tour: the cut that closes the half-integral gaps that subtour cuts cannot.
    """
    frac = np.nonzero((x > eps) & (x < 1 - eps))[0]
    ones = np.nonzero(x >= 1 - eps)[0]
    out = []
    if not len(frac):
        return out
    a, b = iu[ones], ju[ones]
    for handle in components(n, iu, ju, frac):
        if len(handle) < 3:
            continue
        inside = np.zeros(n, bool)
        inside[handle] = True
        while True:  # an outside node on two teeth joins the handle (teeth stay disjoint)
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
        inner = inside[iu] & inside[ju]
        lhs = x[inner].sum() + x[ones[cross]].sum()
        if lhs > len(members) + (k - 1) / 2 + eps:
            out.append((members, ones[cross]))
    return out


def exact_blossom_cuts(x: np.ndarray, iu: np.ndarray, ju: np.ndarray, n: int,
                       eps: float = 1e-6) -> list[tuple[np.ndarray, np.ndarray]]:
    """Violated blossom inequalities by Letchford, Reinelt and Theis's separation
    (2008, "Odd minimum cut sets and b-matchings revisited"), as (handle, teeth).

    Edge weights min(x_e, 1 - x_e). For every minimum cut delta(H) of the Gomory-Hu
    tree of those weights (Gusfield: n - 1 maximum flows), the teeth are the edges of
    delta(H) above 1/2, and when they are even in number the one nearest 1/2 changes
    side; the inequality is violated when x(delta(H) \\ T) + sum(1 - x_e, T) < 1. Used
    at the root, where it lifts the bound of survey lattices most (case 1's grid:
    521.75 -> 533.63 against a 542.61 m optimum).
    """
    support = np.nonzero(x > eps)[0]
    a, b, xs = iu[support], ju[support], x[support]
    heavy = xs > 0.5
    w = np.minimum(xs, 1 - xs)
    arcs = _arcs(n, a, b, w)
    parent = np.zeros(n, dtype=np.int64)
    out, seen = [], set()
    for s in range(1, n):
        t = int(parent[s])
        flow, inside = _min_cut(*arcs, s, t, np.inf)
        later = np.arange(s + 1, n)
        parent[later[inside[later] & (parent[later] == t)]] = s
        if flow >= 1 - eps or not 1 < inside.sum() < n - 1:
            continue  # no cut below 1 separates s and t
        cross = inside[a] != inside[b]
        teeth = heavy & cross
        value = w[cross].sum()
        if teeth.sum() % 2 == 0:
            k = np.nonzero(cross)[0]
            j = k[np.argmin(np.abs(1 - 2 * xs[k]))]
            value += abs(1 - 2 * xs[j])
            teeth[j] = not teeth[j]
        if value < 1 - eps:
            handle = np.nonzero(inside)[0]
            if 2 * len(handle) > n:
                handle = np.nonzero(~inside)[0]
            key = handle.tobytes()
            if key not in seen:
                seen.add(key)
                out.append((handle, support[teeth]))
    return out
