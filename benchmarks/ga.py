"""Genetic optimiser: wall time, generations and the four-plan table, over seeds.

    python benchmarks/ga.py [--configs case1_spillway alexandria_block case2_levee]
                            [--seeds 1 2 3 4 5]

Per site and seed: generations to convergence (Eq. 8) and wall time of the optimiser
(occlusion on), then per site the mean and worst over the seeds of the optimised plan's
coverage and functional coverage beside the grid, noisy grid (same seed) and arc plans.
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


def run_site(config: str, seeds: list[int]) -> None:
    from dataclasses import replace

    from flyplan.actions.plan import ga_params
    from mission.site import load_site
    from planner import baselines, ga

    bundle = load_site(REPO / "configs" / f"{config}.yaml")
    site = bundle.site
    sc = site.scorer()
    grid = sc.score(baselines.grid(site))
    arc = sc.score(baselines.arc(site))
    print(f"\n{config}: {site.terrain.n_points} points, grid {grid.n_images} images")
    rows = []
    for seed in seeds:
        params = replace(ga_params(bundle), seed=seed)
        noisy = sc.score(baselines.noisy_grid(site, seed))
        t0 = time.perf_counter()
        res = ga.optimise(site, params, n_images=grid.n_images)
        wall = time.perf_counter() - t0
        rows.append((seed, res, noisy, wall))
        print(f"  seed {seed}: {res.generations:3d} generations "
              f"({'converged' if res.converged else 'cap'}), {wall:7.1f} s; optimised "
              f"C {100 * res.coverage:6.2f} %  Fc {100 * res.functional_coverage:6.2f} % "
              f"({len(res.views)} images); noisy grid Fc {100 * noisy.functional_coverage:.2f} %",
              flush=True)
    fc = [r[1].functional_coverage for r in rows]
    cov = [r[1].coverage for r in rows]
    nfc = [r[2].functional_coverage for r in rows]
    print(f"  table (percent; optimised and noisy grid: mean / worst over seeds {seeds}):")
    print(f"    {'plan':<12}{'viewable':>18}{'reconstructable':>20}")
    print(f"    {'grid':<12}{100 * grid.coverage:>18.2f}{100 * grid.functional_coverage:>20.2f}")
    print(f"    {'noisy grid':<12}{'':>18}{100 * statistics.mean(nfc):>13.2f} / "
          f"{100 * min(nfc):.2f}")
    print(f"    {'arc':<12}{100 * arc.coverage:>18.2f}{100 * arc.functional_coverage:>20.2f}")
    print(f"    {'optimised':<12}{100 * statistics.mean(cov):>11.2f} / {100 * min(cov):.2f}"
          f"{100 * statistics.mean(fc):>13.2f} / {100 * min(fc):.2f}")
    print(f"    optimised - grid Fc: mean {100 * (statistics.mean(fc) - grid.functional_coverage):+.2f}"
          f" points, worst {100 * (min(fc) - grid.functional_coverage):+.2f} points; wall time "
          f"median {statistics.median(r[3] for r in rows):.1f} s, generations median "
          f"{statistics.median(r[1].generations for r in rows)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", nargs="+",
                    default=["case1_spillway", "alexandria_block", "case2_levee"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    args = ap.parse_args()
    print(f"machine: {machine()}")
    for c in args.configs:
        run_site(c, args.seeds)


if __name__ == "__main__":
    main()
