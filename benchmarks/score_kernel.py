"""Scoring-kernel speed on a case-1-size and a case-2-size site.

Prints, per site and with/without occlusion: the median wall time of scoring a whole
population (30 plans), plans scored per second, and point-camera tests per second
(terrain points x images of the population over the time: the rate an exhaustive test
would need to match). The first call in a fresh process is reported separately: with an
empty numba cache (compilation) and with the cache filled by an earlier process.

    python benchmarks/score_kernel.py [--repeats 7] [--skip-case2]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402


def population(bundle, size: int = 30, seed: int = 0) -> np.ndarray:
    """Half perturbed grids (+-5 m, +-5 deg), half uniform random images: a GA's start."""
    from planner import baselines
    site = bundle.site
    g = baselines.grid(site)
    rng = np.random.default_rng(seed)
    lo, hi = site.bounds().T
    pop = np.empty((size, len(g), 5))
    for k in range(size):
        if k < size // 2:
            pop[k] = baselines.perturb(g, rng, 5.0, 5.0)
        else:
            pop[k] = rng.uniform(lo, hi, (len(g), 5))
    return pop


def bench_site(config: str, repeats: int) -> None:
    from mission.site import load_site
    t0 = time.perf_counter()
    bundle = load_site(REPO / "configs" / config)
    build_s = time.perf_counter() - t0
    pop = population(bundle)
    n_pts, n_img = bundle.site.terrain.n_points, pop.shape[1]
    print(f"\n{config}: {n_pts} points, {n_img} images x {pop.shape[0]} plans "
          f"(site built in {build_s:.1f} s)")
    for occlusion in (True, False):
        sc = bundle.site.scorer(occlusion=occlusion)
        sc.score_population(pop)  # JIT / cache load outside the timing
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            sc.score_population(pop)
            times.append(time.perf_counter() - t)
        med = statistics.median(times)
        tests = n_pts * n_img * pop.shape[0]
        print(f"  occlusion {'on ' if occlusion else 'off'}: population {med * 1e3:8.1f} ms "
              f"(median of {repeats}, min {min(times) * 1e3:.1f}), "
              f"{pop.shape[0] / med:7.1f} plans/s, {tests / med / 1e9:6.2f} G point-camera "
              f"tests/s equivalent")


def cold_call() -> None:
    """First population score in a fresh process: empty cache, then filled cache."""
    code = ("import time,sys; sys.path.insert(0, %r); t=time.perf_counter();"
            "from mission.site import load_site; from benchmarks.score_kernel import population;"
            "b=load_site(%r); p=population(b); t1=time.perf_counter();"
            "b.site.scorer().score_population(p); t2=time.perf_counter();"
            "print(f'{t2-t1:.2f}')" % (str(REPO), str(REPO / "configs" / "case1_spillway.yaml")))
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("empty numba cache (compiles)", "filled numba cache"):
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True, check=True).stdout.strip()
            print(f"  first population score in a new process, {label}: {out} s")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--skip-case2", action="store_true")
    args = ap.parse_args()
    print(f"machine: {machine()}")
    print("cold start (case 1):")
    cold_call()
    bench_site("case1_spillway.yaml", args.repeats)
    if not args.skip_case2:
        bench_site("case2_levee.yaml", max(3, args.repeats // 2))


if __name__ == "__main__":
    main()
