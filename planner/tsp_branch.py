"""Branch-and-cut for the symmetric TSP: a proof of optimality, or the gap at a deadline.

The LP has one variable per edge in [0, 1] and degree 2 at every node (HiGHS, dual
simplex without presolve, warm-started from node to node). At every node of the search
tree, violated subtour cuts (exact separation, :func:`planner.tsp_cuts.subtour_cuts`)
and blossom cuts (the Padberg-Hong heuristic, :func:`planner.tsp_cuts.blossom_cuts`;
at the root also the exact separation, :func:`planner.tsp_cuts.exact_blossom_cuts`,
which lifts the bound of survey lattices most) are added until none is found or the
bound stops moving. Then the node branches on one of the fractional edges nearest 1/2,
the one whose two children's LP bounds rise most (strong branching), x_e = 1 first,
depth first. All cuts are valid for every tour, so they stay in the LP for the rest of
the search. Edges whose reduced cost proves they cannot be in a tour shorter than the
best are fixed (at the root for good, and dropped from the LP; at a node for its
subtree). The incumbent is the heuristic tour; an integral LP solution that passes the
subtour separation is a tour and replaces it when shorter.

A node is pruned when its bound reaches the incumbent minus ``tol`` (1e-9 of the
length for metric instances; just under 1 for integral ones), so a finished search
proves that no tour is shorter than the incumbent by more than ``tol``. At the deadline
the bound is the smallest bound of an open node (or of a pruned leaf).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from planner.tsp_cuts import blossom_cuts, components, exact_blossom_cuts, subtour_cuts


@dataclass(frozen=True)
class BranchCutResult:
    """``order`` (n,) the best tour, its ``length``, the proven ``lower_bound``, whether
    the search finished (``optimal``) and how many tree ``nodes`` it solved."""

    order: np.ndarray
    length: float
    lower_bound: float
    optimal: bool
    nodes: int
    root_bound: float


def _new_lp():
    """A silent HiGHS instance (``highspy.Highs`` prints its banner before any option
    can be set; the planner prints nothing)."""
    from highspy import _core

    h = _core._Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("threads", 1)
    # Re-solves after a bound change or a new cut start from the last basis (dual
    # simplex); presolve would throw that basis away each time.
    h.setOptionValue("presolve", "off")
    h.setOptionValue("solver", "simplex")
    h.setOptionValue("simplex_strategy", 1)
    return h


class _Model:
    """The LP relaxation on the complete graph, with its growing pool of cuts."""

    def __init__(self, d: np.ndarray):
        n = len(d)
        self.n = n
        self.d = d
        self.iu, self.ju = np.triu_indices(n, 1)
        self.m = len(self.iu)
        self.edge_id = -np.ones((n, n), dtype=np.int64)
        self.edge_id[self.iu, self.ju] = np.arange(self.m)
        self.edge_id[self.ju, self.iu] = np.arange(self.m)
        self.cost = d[self.iu, self.ju]
        h = self.h = _new_lp()
        m = self.m
        h.addCols(m, self.cost, np.zeros(m), np.ones(m), 0, np.array([], np.int32),
                  np.array([], np.int32), np.array([], np.float64))
        rows = [self.edge_id[v][np.arange(n) != v] for v in range(n)]
        starts = np.arange(0, n * (n - 1), n - 1, dtype=np.int32)
        h.addRows(n, np.full(n, 2.0), np.full(n, 2.0), n * (n - 1), starts,
                  np.concatenate(rows).astype(np.int32), np.ones(n * (n - 1)))
        self.cols = np.arange(m)  # the edge of each LP column
        self.col_of = np.arange(m)  # the LP column of each edge, -1 once dropped
        self.cuts = 0  # cuts added in all
        self.rhs: list[float] = []  # right-hand side of each cut row (rows n, n+1, ...)

    def purge(self, most: int) -> None:
        """Delete the cut rows slack at the last LP solution once there are more than
        ``most``: a smaller LP to re-solve at every node. The current bound is unchanged;
        a deleted cut comes back when it is violated again."""
        if len(self.rhs) <= most:
            return
        act = np.asarray(self.h.getSolution().row_value)[self.n:]
        if len(act) != len(self.rhs):  # cuts added since the last solve
            return
        slack = act < np.asarray(self.rhs) - 1e-6
        drop = (self.n + np.nonzero(slack)[0]).astype(np.int32)
        if len(drop):
            self.h.deleteRows(len(drop), drop)
            self.rhs = [r for r, sl in zip(self.rhs, slack) if not sl]

    def restrict(self, keep: np.ndarray) -> None:
        """Drop the columns of the edges not in ``keep`` (m,) bool, which the caller has
        proven to be 0 in every tour it still looks for: a smaller LP, the same bound."""
        drop = np.nonzero(~keep[self.cols])[0].astype(np.int32)
        if not len(drop):
            return
        self.h.deleteCols(len(drop), drop)
        self.cols = self.cols[keep[self.cols]]
        self.col_of = -np.ones(self.m, dtype=np.int64)
        self.col_of[self.cols] = np.arange(len(self.cols))

    def inside(self, nodes: np.ndarray) -> np.ndarray:
        """Edge indices with both ends in ``nodes``."""
        return self.edge_id[np.ix_(nodes, nodes)][np.triu_indices(len(nodes), 1)]

    def add_row(self, ids: np.ndarray, rhs: float) -> None:
        """sum(x_e, e in ids) <= rhs (dropped edges, at 0, left out)."""
        import highspy
        c = self.col_of[ids]
        c = c[c >= 0].astype(np.int32)
        self.h.addRow(-highspy.kHighsInf, float(rhs), len(c), c, np.ones(len(c)))
        self.cuts += 1
        self.rhs.append(float(rhs))

    def set_bounds(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """Bounds (m,) of every edge (those of dropped edges are ignored)."""
        k = len(self.cols)
        self.h.changeColsBounds(k, np.arange(k, dtype=np.int32),
                                lo[self.cols].astype(np.float64),
                                hi[self.cols].astype(np.float64))

    def solve(self, deadline: float):
        """(status, bound, x, reduced costs): status 'ok', 'infeasible' or 'time'."""
        import highspy
        remaining = deadline - time.perf_counter()
        if remaining <= 0:
            return "time", -math.inf, None, None
        # HiGHS compares its time_limit with its run clock, which adds up over runs.
        self.h.setOptionValue("time_limit", float(self.h.getRunTime() + remaining))
        self.h.run()
        st = self.h.getModelStatus()
        if st == highspy.HighsModelStatus.kInfeasible:
            return "infeasible", math.inf, None, None
        if st != highspy.HighsModelStatus.kOptimal:
            return "time", -math.inf, None, None
        sol = self.h.getSolution()
        x, rc = np.zeros(self.m), np.full(self.m, math.inf)
        x[self.cols] = sol.col_value
        rc[self.cols] = sol.col_dual
        return "ok", float(self.h.getInfo().objective_function_value), x, rc

    def separate(self, x: np.ndarray, exact: bool = False) -> int:
        """Add the violated subtour cuts, else the violated blossom cuts (the heuristic's,
        then, when ``exact`` and it found none, the exact separation's); how many."""
        found = 0
        for s in subtour_cuts(x, self.iu, self.ju, self.n):
            self.add_row(self.inside(s), len(s) - 1)
            found += 1
        if found:
            return found
        blossoms = blossom_cuts(x, self.iu, self.ju, self.n)
        if not blossoms and exact:
            blossoms = exact_blossom_cuts(x, self.iu, self.ju, self.n)
        for handle, teeth in blossoms:
            self.add_row(np.concatenate([self.inside(handle), teeth]),
                         len(handle) + (len(teeth) - 1) / 2)
            found += 1
        return found


def _tour_from_x(model: _Model, x: np.ndarray, start: int) -> np.ndarray | None:
    """The tour of an integral x (degree 2, one component), else None."""
    if np.any(np.abs(x - np.round(x)) > 1e-6):
        return None
    chosen = np.nonzero(x > 0.5)[0]
    if len(components(model.n, model.iu, model.ju, chosen)) != 1:
        return None
    nbr = [[] for _ in range(model.n)]
    for a, b in zip(model.iu[chosen], model.ju[chosen]):
        nbr[a].append(b)
        nbr[b].append(a)
    order, prev, cur = [start], -1, start
    for _ in range(model.n - 1):
        nxt = nbr[cur][0] if nbr[cur][0] != prev else nbr[cur][1]
        order.append(nxt)
        prev, cur = cur, nxt
    return np.array(order, dtype=np.int64)


def branch_and_cut(d: np.ndarray, start: int, incumbent: np.ndarray, deadline: float,
                   integral: bool = False, max_rounds: int = 50,
                   strong: int = 4, exact_depth: int = 0) -> BranchCutResult:
    """Prove ``incumbent`` (a tour from ``start``) optimal for ``d``, or find a shorter
    one and prove that, before ``deadline`` (``time.perf_counter()``)."""
    model = _Model(d)
    best = np.asarray(incumbent, dtype=np.int64)
    best_len = float(d[best, np.roll(best, -1)].sum())

    def tol() -> float:
        return 1.0 - 1e-6 if integral else 1e-9 * max(1.0, best_len)

    lo0, hi0 = np.zeros(model.m), np.ones(model.m)
    # Each open node: (parent bound, fixings [(edge, value), ...], depth).
    stack = _Open()
    stack.append((-math.inf, [], 0))
    leaf_min, nodes, root, root_bound = math.inf, 0, True, -math.inf
    while stack:
        parent_bound, fixes, depth = stack.pop()
        if parent_bound >= best_len - tol():
            leaf_min = min(leaf_min, parent_bound)
            continue
        lo, hi = lo0.copy(), hi0.copy()
        for e, v in fixes:
            lo[e] = hi[e] = v
        model.set_bounds(lo, hi)
        nodes += 1
        status, bound, x, rc, history = "time", parent_bound, None, None, []
        for rnd in range(max_rounds if depth else 4 * max_rounds):
            status, z, x_new, rc_new = model.solve(deadline)
            if status != "ok":
                break
            lp, x, rc = z, x_new, rc_new  # the LP value that x and rc belong to
            bound = max(bound, z)
            # Tailing off: five rounds of cuts that raised the bound by almost nothing.
            if bound >= best_len - tol() or (
                    len(history) >= 5 and z - history[-5] < 1e-6 * abs(z) + 1e-9):
                break
            history.append(z)
            if not model.separate(x, exact=depth <= exact_depth):
                break
        if status == "time":
            stack.append((parent_bound, fixes, depth))
            break
        if status == "infeasible":  # no tour in this subtree
            continue
        if bound >= best_len - tol():
            leaf_min = min(leaf_min, bound)
            continue
        tour = _tour_from_x(model, x, start)
        if tour is not None:  # no subtour cut is violated: x is a tour
            length = float(d[tour, np.roll(tour, -1)].sum())
            if length < best_len:
                best, best_len = tour, length
            leaf_min = min(leaf_min, length)
            continue
        model.purge(most=6 * model.n)
        # Reduced-cost fixing: an edge whose change would push the LP's value past the
        # best (the LP's own value: the node's bound may be its parent's, cuts purged).
        slack = best_len - tol() - lp
        free = lo < hi
        off = free & (x < 1e-9) & (rc > slack)
        on = free & (x > 1 - 1e-9) & (-rc > slack)
        if root:
            hi0[off], lo0[on] = 0.0, 1.0
            model.restrict(hi0 > 0)
            root = False
        else:
            fixes = fixes + [(int(e), 0) for e in np.nonzero(off)[0]] + \
                [(int(e), 1) for e in np.nonzero(on)[0]]
        if nodes == 1:
            root_bound = bound
        frac = np.nonzero((x > 1e-6) & (x < 1 - 1e-6))[0]
        if not len(frac):  # integral subtours the cut loop stopped on: cut them again
            stack.append((bound, fixes, depth))
            continue
        if strong:
            e, fixed = _strong_branch(model, frac, x, lo, hi, bound, best_len - tol(),
                                      deadline, strong)
            if fixed is not None:  # a child is pruned already: the node without it
                stack.append((bound, fixes + [(e, fixed)], depth))
                continue
        else:
            e = int(frac[np.argmin(np.abs(x[frac] - 0.5))])
        stack.append((bound, fixes + [(e, 0)], depth + 1))
        stack.append((bound, fixes + [(e, 1)], depth + 1))
    lower = min([leaf_min] + stack.bounds())
    if integral and math.isfinite(lower):
        lower = math.ceil(lower - 1e-6)
    lower = min(lower, best_len)
    optimal = not stack
    return BranchCutResult(best, best_len, lower if optimal or math.isfinite(lower) else 0.0,
                           optimal, nodes, root_bound if nodes > 1 else lower)


class _Open:
    """The open nodes (bound, fixings, depth), best bound first (deepest, then newest,
    among equal bounds): the bound that a timeout reports rises as the search goes."""

    def __init__(self):
        self.heap: list = []
        self.count = 0

    def append(self, node: tuple[float, list, int]) -> None:
        import heapq
        self.count += 1
        heapq.heappush(self.heap, (node[0], -node[2], -self.count, node))

    def pop(self) -> tuple[float, list, int]:
        import heapq
        return heapq.heappop(self.heap)[3]

    def bounds(self) -> list[float]:
        return [item[0] for item in self.heap]

    def __len__(self) -> int:
        return len(self.heap)


def _strong_branch(model: _Model, frac: np.ndarray, x: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, bound: float, cutoff: float, deadline: float, k: int):
    """The edge to branch on among the ``k`` most fractional: the one whose two
    children's LP bounds (without new cuts) rise most (product rule). Returns (edge,
    None), or (edge, value) when the child with the other value is pruned already (the
    node then goes on with edge = value)."""
    cand = frac[np.argsort(np.abs(x[frac] - 0.5))[:k]]
    best_e, best_score = int(cand[0]), -1.0
    cols = np.zeros(1, dtype=np.int32)
    for e in cand:
        cols[0] = e
        gains = []
        for v in (0.0, 1.0):
            model.h.changeColsBounds(1, cols, np.array([v]), np.array([v]))
            status, z, _, _ = model.solve(deadline)
            gains.append(math.inf if status == "infeasible" else z if status == "ok"
                         else bound)
        model.h.changeColsBounds(1, cols, np.array([lo[e]]), np.array([hi[e]]))
        if gains[0] >= cutoff:
            return int(e), 1
        if gains[1] >= cutoff:
            return int(e), 0
        score = max(gains[0] - bound, 1e-6) * max(gains[1] - bound, 1e-6)
        if score > best_score:
            best_e, best_score = int(e), score
    return best_e, None
