"""Genetic optimiser: functional coverage against generations, seconds and image passes,
per method and stop rule, over seeds.

    python benchmarks/ga.py [--configs case1_spillway demo alexandria_block case2_levee]
                            [--seeds 1 2 3 4 5]
                            [--variants memetic/stall paper/paper paper/stall paper/cap]

A variant is method/stop: method ``memetic`` (default) or ``paper``; stop ``stall``
(default), ``paper`` (Eq. 8) or ``cap`` (run to ``max_generations``). Per site and
variant: each seed's generations, stop reason, wall time, image passes and optimised Fc;
then the median (and worst) Fc, wall and generations, the first generation that beats
the seeded population, and the curve of seed 1 (Fc against generation and seconds). The
last table compares the variants at equal evaluations: each variant's best Fc once it
has spent as many image passes as the default variant's median run (one image scored
once is one pass; a plan of n images scored is n passes). The machine's load average is
printed beside every site, as timings on a shared machine are only comparable within a
run; each run's CPU seconds (both threads) are printed too, which a busy machine
inflates far less than the wall time.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402

DEFAULT_VARIANTS = ["memetic/stall", "paper/paper", "paper/stall", "paper/cap"]
CHECKPOINTS = (0, 1, 2, 5, 10, 20, 50, 100, 150, 200)


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


def variant_params(base, variant: str):
    method, stop = variant.split("/")
    if stop == "cap":  # Eq. 8 with a zero tolerance never fires: the cap ends the run
        return replace(base, method=method, stop="paper", tolerance=0.0)
    return replace(base, method=method, stop=stop)


def fc_at_passes(res, budget: float) -> float:
    """The best plan's Fc once ``budget`` image passes are spent (the last generation
    within it; the run's end when it stopped earlier)."""
    k = int(np.searchsorted(res.history_passes, budget, side="right")) - 1
    return float(res.history_fc[max(k, 0)])


def run_site(config: str, seeds: list[int], variants: list[str]) -> None:
    from flyplan.actions.plan import ga_params
    from mission.site import load_site
    from planner import baselines, ga

    bundle = load_site(REPO / "configs" / f"{config}.yaml")
    site = bundle.site
    grid = site.scorer().score(baselines.grid(site))
    base = ga_params(bundle)
    print(f"\n{config}: {site.terrain.n_points} points, grid {grid.n_images} images, grid Fc "
          f"{100 * grid.functional_coverage:.2f} % ({load()})")
    ga.optimise(site, replace(base, max_generations=1), n_images=grid.n_images)  # JIT
    runs: dict[str, list] = {}
    for v in variants:
        params = variant_params(base, v)
        runs[v] = []
        for seed in seeds:
            t0, c0 = time.perf_counter(), time.process_time()
            res = ga.optimise(site, replace(params, seed=seed), n_images=grid.n_images)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            runs[v].append((res, wall))
            print(f"  {v:<14} seed {seed}: {res.generations:3d} generations ({res.stop_reason}), "
                  f"{wall:6.1f} s wall, {cpu:6.1f} s CPU, {int(res.history_passes[-1]):8d} "
                  f"passes, Fc "
                  f"{100 * res.functional_coverage:6.2f} %  C {100 * res.coverage:6.2f} %",
                  flush=True)
    print(f"  summary over seeds {seeds} ({load()}):")
    print(f"    {'variant':<14}{'Fc median':>10}{'worst':>8}{'wall s':>8}{'gens':>6}"
          f"{'passes':>10}{'1st gen > seeds':>17}")
    for v, rs in runs.items():
        fc = [r.functional_coverage for r, _ in rs]
        first = [next((g for g, b in enumerate(r.history_best) if b > r.history_best[0] + 1e-12),
                      None) for r, _ in rs]
        first_s = "/".join("-" if f is None else str(f) for f in first)
        print(f"    {v:<14}{100 * statistics.median(fc):>10.2f}{100 * min(fc):>8.2f}"
              f"{statistics.median(w for _, w in rs):>8.1f}"
              f"{statistics.median(r.generations for r, _ in rs):>6}"
              f"{int(statistics.median(r.history_passes[-1] for r, _ in rs)):>10}{first_s:>17}")
    print("  seed 1's curve: Fc % at generation (seconds)")
    for v, rs in runs.items():
        r = rs[0][0]
        pts = [f"g{g} {100 * r.history_fc[g]:.2f} ({r.history_seconds[g]:.1f} s)"
               for g in CHECKPOINTS if g < len(r.history_fc)]
        print(f"    {v:<14}" + ", ".join(pts))
    ref = variants[0]
    budget = statistics.median(r.history_passes[-1] for r, _ in runs[ref])
    print(f"  equal evaluations: Fc median once {int(budget)} image passes are spent "
          f"({ref}'s median run)")
    for v, rs in runs.items():
        fc = [fc_at_passes(r, budget) for r, _ in rs]
        print(f"    {v:<14}{100 * statistics.median(fc):>10.2f} %")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+",
                    default=["case1_spillway", "demo", "alexandria_block", "case2_levee"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    for c in args.configs:
        run_site(c, args.seeds, args.variants)


if __name__ == "__main__":
    main()
