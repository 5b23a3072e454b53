"""Time to a proven optimum on TSPLIB instances of 48-150 nodes, beside OR-Tools.

    python benchmarks/tsp.py [--repeats 3] [--ortools-limit 60]

For each instance: fly-plan's exact solver (median wall time of the repeats, and whether
it proved optimality), and, when OR-Tools is installed, the wall time its routing solver
(guided local search) needs to first reach the same length in the same run (it proves
nothing). Needs ../shared/data/tsp/.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402

INSTANCES = ["att48", "berlin52", "st70", "pr76", "kroA100", "lin105", "ch130", "ch150",
             "kroA150"]


def ortools_time_to(d, target: float, limit_s: float) -> float | None:
    """Seconds OR-Tools' routing solver needs to find a tour of length <= target."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(d)
    manager = pywrapcp.RoutingIndexManager(n, 1, 0)
    routing = pywrapcp.RoutingModel(manager)
    dm = [[int(x) for x in row] for row in d]

    def cost(i, j):
        return dm[manager.IndexToNode(i)][manager.IndexToNode(j)]

    routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitCallback(cost))
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = \
        routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(limit_s * 1000))
    t0 = time.perf_counter()
    found: list[float] = []

    def on_solution():
        if not found and routing.CostVar().Max() <= target:
            found.append(time.perf_counter() - t0)
            routing.solver().FinishCurrentSearch()

    routing.AddAtSolutionCallback(on_solution)
    routing.SolveWithParameters(params)
    return found[0] if found else None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--ortools-limit", type=float, default=60.0)
    args = ap.parse_args()
    from flyplan.actions.tsp import best_known, read_tsplib
    from planner.tsp import solve_tsp

    data = REPO.parent / "shared" / "data" / "tsp"
    if not data.is_dir():
        sys.exit(f"{data} is absent: the TSPLIB instances live in ../shared/data/tsp")
    best = best_known(data / "bestSolutions.txt")
    try:
        import ortools  # noqa: F401
        have_ortools = True
    except ImportError:
        have_ortools = False
    print(f"machine: {machine()}; OR-Tools: {'yes' if have_ortools else 'not installed'}")
    print(f"{'instance':<10}{'n':>5}{'optimum':>9}{'fly-plan s':>12}{'proved':>8}"
          f"{'OR-Tools s to same length':>28}")
    for name in INSTANCES:
        inst = read_tsplib(data / f"{name}.tsp")
        d = inst.distance_matrix()
        times, proved, length = [], True, None
        for _ in range(args.repeats):
            t = solve_tsp(d, time_limit_s=300, integral=True)
            times.append(t.seconds)
            proved &= t.optimal
            length = t.length
        ort = "-"
        if have_ortools:
            s = ortools_time_to(d, length, args.ortools_limit)
            ort = f"{s:.2f}" if s is not None else f"not in {args.ortools_limit:g}"
        flag = "yes" if proved and length == best[name] else "NO"
        print(f"{name:<10}{inst.n:>5}{best[name]:>9}{statistics.median(times):>12.2f}"
              f"{flag:>8}{ort:>28}", flush=True)


if __name__ == "__main__":
    main()
