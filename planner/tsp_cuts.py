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


def components(n: int, iu: np.ndarray, ju: np.ndarray, sel: np.ndarray) -> list[np.ndarray]:
    """Connected components of the graph of the edges ``sel`` (indices into iu, ju)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    g = coo_matrix((np.ones(len(sel)), (iu[sel], ju[sel])), shape=(n, n))
    k, labels = connected_components(g, directed=False)
    return [np.nonzero(labels == c)[0] for c in range(k)]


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
