"""Branch-and-cut for the symmetric TSP: a proof of optimality, or the gap at a deadline.

The LP has one variable per edge in [0, 1] and degree 2 at every node (HiGHS, dual
simplex without presolve, warm-started from node to node). At every node of the search
tree, violated subtour cuts (exact separation, :func:`planner.tsp_cuts.subtour_cuts`)
and blossom cuts (the Padberg-Hong heuristic, :func:`planner.tsp_cuts.blossom_cuts`;
at the root also the exact separation, :func:`planner.tsp_cuts.exact_blossom_cuts`,
which lifts the bound of survey lattices most) are added until none is found or the
bound stops moving. Then the node branches on one of the fractional edges nearest 1/2,
the one whose two children's LP bounds rise most (strong branching; with ``sets`` > 0
also among node sets S with x(delta(S)) near 3, children x(delta(S)) = 2 | >= 4), best
bound first. All cuts are valid for every tour, so they stay in the LP for the rest of
the search. Edges whose reduced cost proves they cannot be in a tour shorter than the
best are fixed (at the root for good, and dropped from the LP; at a node for its
subtree). The incumbent is the heuristic tour (replaced by ``improve``'s tour, when
shorter, once ``improve_after`` nodes are solved); an integral LP solution that passes the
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

from planner.tsp_cuts import (_phase_cuts, blossom_cuts, components, exact_blossom_cuts,
                              subtour_cuts)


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
        self.branch: list[bool] = []  # whether that row is a branching row of one node

    def purge(self, most: int) -> None:
        """Delete the cut rows slack at the last LP solution once there are more than
        ``most``: a smaller LP to re-solve at every node. The current bound is unchanged;
        a deleted cut comes back when it is violated again."""
        if len(self.rhs) <= most:
            return
        act = np.asarray(self.h.getSolution().row_value)[self.n:]
        if len(act) != len(self.rhs):  # cuts added since the last solve
            return
        self._delete_rows((act < np.asarray(self.rhs) - 1e-6) & ~np.asarray(self.branch))

    def _delete_rows(self, mask: np.ndarray) -> None:
        """Delete the cut rows where ``mask`` (one flag per cut row) is set."""
        drop = (self.n + np.nonzero(mask)[0]).astype(np.int32)
        if len(drop):
            self.h.deleteRows(len(drop), drop)
            self.rhs = [r for r, k in zip(self.rhs, mask) if not k]
            self.branch = [b for b, k in zip(self.branch, mask) if not k]

    def set_branch_rows(self, rows: list) -> None:
        """Replace the branching rows by a node's ``rows``: (edge ids of E(S), lower,
        upper) each, bounds on x(E(S))."""
        self._delete_rows(np.asarray(self.branch, dtype=bool))
        for ids, lo, hi in rows:
            self.add_row(ids, hi, lo, branch=True)

    def pop_row(self) -> None:
        """Delete the last row (a trial branching row of strong branching)."""
        mask = np.zeros(len(self.rhs), dtype=bool)
        mask[-1] = True
        self._delete_rows(mask)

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

    def add_row(self, ids: np.ndarray, rhs: float, lower: float | None = None,
                branch: bool = False) -> None:
        """lower <= sum(x_e, e in ids) <= rhs (dropped edges, at 0, left out)."""
        import highspy
        c = self.col_of[ids]
        c = c[c >= 0].astype(np.int32)
        lo = -highspy.kHighsInf if lower is None else float(lower)
        self.h.addRow(lo, float(rhs), len(c), c, np.ones(len(c)))
        self.cuts += not branch
        self.rhs.append(float(rhs))
        self.branch.append(branch)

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
                   strong: int = 4, exact_depth: int = 0, sets: int = 0,
                   improve=None, improve_after: int = 10) -> BranchCutResult:
    """Prove ``incumbent`` (a tour from ``start``) optimal for ``d``, or find a shorter
    one and prove that, before ``deadline`` (``time.perf_counter()``). ``improve(tour)``,
    when given, is asked once, after ``improve_after`` nodes (a search that did not finish
    at once), for a better tour than the best so far."""
    model = _Model(d)
    best = np.asarray(incumbent, dtype=np.int64)
    best_len = float(d[best, np.roll(best, -1)].sum())

    def tol() -> float:
        return 1.0 - 1e-6 if integral else 1e-9 * max(1.0, best_len)

    lo0, hi0 = np.zeros(model.m), np.ones(model.m)
    # Each open node: (parent bound, fixings [(edge, value), ...], depth).
    stack = _Open()
    stack.append((-math.inf, [], 0, []))
    leaf_min, nodes, root, root_bound = math.inf, 0, True, -math.inf
    while stack:
        if improve is not None and nodes == improve_after:  # a hard one: a better incumbent
            tour = np.asarray(improve(best), dtype=np.int64)
            length = float(d[tour, np.roll(tour, -1)].sum())
            if length < best_len and sorted(tour.tolist()) == list(range(model.n)):
                best, best_len = np.roll(tour, -int(np.nonzero(tour == start)[0][0])), length
        parent_bound, fixes, depth, rows = stack.pop()
        if parent_bound >= best_len - tol():
            leaf_min = min(leaf_min, parent_bound)
            continue
        lo, hi = lo0.copy(), hi0.copy()
        for e, v in fixes:
            lo[e] = hi[e] = v
        model.set_bounds(lo, hi)
        model.set_branch_rows(rows)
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
            stack.append((parent_bound, fixes, depth, rows))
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
            stack.append((bound, fixes, depth, rows))
            continue
        if strong:
            children = _strong_branch(model, frac, x, lo, hi, bound, best_len - tol(),
                                      deadline, strong, sets)
        else:
            e = int(frac[np.argmin(np.abs(x[frac] - 0.5))])
            children = [([(e, 0)], []), ([(e, 1)], [])]
        if len(children) == 1:  # the other child is pruned already: the node without it
            stack.append((bound, fixes + children[0][0], depth, rows + children[0][1]))
            continue
        for more_fixes, more_rows in children:
            stack.append((bound, fixes + more_fixes, depth + 1, rows + more_rows))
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


def _branch_sets(model: _Model, x: np.ndarray, k: int) -> list[np.ndarray]:
    """Up to ``k`` node sets S with x(delta(S)) between 2 and 4, nearest 3 first: the
    Stoer-Wagner phase cuts of the support graph (each side the smaller one)."""
    n = model.n
    sup = np.nonzero(x > 1e-9)[0]
    w = np.zeros((n, n))
    w[model.iu[sup], model.ju[sup]] = x[sup]
    w[model.ju[sup], model.iu[sup]] = x[sup]
    masks, values = _phase_cuts(w, 4.0 - 1e-3)
    out, seen = [], set()
    for j in np.argsort(np.abs(values - 3.0)):
        if values[j] <= 2.0 + 1e-3:
            continue
        side = masks[j] if 2 * masks[j].sum() <= n else ~masks[j]
        nodes_s = np.nonzero(side)[0]
        key = nodes_s.tobytes()
        if len(nodes_s) >= 2 and key not in seen:
            seen.add(key)
            out.append(nodes_s)
            if len(out) == k:
                break
    return out


def _strong_branch(model: _Model, frac: np.ndarray, x: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, bound: float, cutoff: float, deadline: float, k: int,
                   k_sets: int):
    """The branching whose two children's LP bounds (without new cuts) rise most
    (product rule), among the ``k`` most fractional edges (x_e = 0 | x_e = 1) and the
    ``k`` node sets S whose x(delta(S)) is nearest 3 (x(delta(S)) = 2 | >= 4, since
    every tour crosses delta(S) an even number of times: on lattices, whose LP is full
    of odd-parity fractions, these rise far more than an edge's children).

    Returns the children as (fixings [(edge, value)], rows [(E(S) ids, lower, upper)]),
    or one child alone when the other one's bound reaches ``cutoff`` already."""
    cand = frac[np.argsort(np.abs(x[frac] - 0.5))[:k]]
    options = [[([(int(e), 0)], []), ([(int(e), 1)], [])] for e in cand]
    for s in _branch_sets(model, x, k_sets) if k_sets else []:
        ids, size = model.inside(s), len(s)
        options.append([([], [(ids, None, size - 2.0)]),
                         ([], [(ids, size - 1.0, size - 1.0)])])
    best, best_score = options[0], -1.0
    cols = np.zeros(1, dtype=np.int32)
    for children in options:
        gains = []
        for fixes, rows in children:
            if fixes:
                cols[0] = model.col_of[fixes[0][0]]
                v = float(fixes[0][1])
                model.h.changeColsBounds(1, cols, np.array([v]), np.array([v]))
            else:
                model.add_row(rows[0][0], rows[0][2], rows[0][1], branch=True)
            status, z, _, _ = model.solve(deadline)
            gains.append(math.inf if status == "infeasible" else z if status == "ok"
                         else bound)
            if fixes:
                e = fixes[0][0]
                model.h.changeColsBounds(1, cols, np.array([lo[e]]), np.array([hi[e]]))
            else:
                model.pop_row()
        if gains[0] >= cutoff:
            return [children[1]]
        if gains[1] >= cutoff:
            return [children[0]]
        score = max(gains[0] - bound, 1e-6) * max(gains[1] - bound, 1e-6)
        if score > best_score:
            best, best_score = children, score
    return best
