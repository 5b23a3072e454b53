"""Scoring-kernel speed on a case-1-size and a case-2-size site.

Prints, per site and with/without occlusion: the median wall time of scoring a whole
population (30 plans) with the exact reference kernel (XDraw sweep per image, plan by
plan), plans scored per second, and point-camera tests per second (terrain points x
images of the population over the time: the rate an exhaustive test would need to
match). Then, in the same run, the incremental scoring the memetic optimiser uses: the
population's images as per-image point lists (ratio to the reference), a one-image
change of a plan scored through its :class:`planner.scoring.PlanState` against the
reference re-scoring the whole plan (ratio, and disagreement in points: zero, both are
the same visibility), and the reference's disagreement with the exact line-of-sight test
on sampled point-camera pairs (the accuracy bound is 3 %). The first call in a fresh
process is reported separately: with an empty numba cache (compilation) and with the
cache filled by an earlier process. The load average is printed beside each site.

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
          f"(site built in {build_s:.1f} s; {load()})")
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
    incremental(bundle, pop, repeats)
    horizon(bundle, pop, repeats)
    print(f"  line of sight: {los_disagreement(bundle.site)} ({load()})")


def _median_s(fn, repeats: int) -> float:
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def incremental(bundle, pop: np.ndarray, repeats: int) -> None:
    """Image lists and one-image changes against the reference kernel, same run."""
    sc = bundle.site.scorer()
    flat = pop.reshape(-1, 5)
    ref = _median_s(lambda: sc.score_population(pop), repeats)
    lists = _median_s(lambda: sc.image_lists(flat), repeats)
    print(f"  per-image point lists of the population's {len(flat)} images: "
          f"{lists * 1e3:8.1f} ms ({lists / ref:.2f} x the reference population score)")
    from planner import ga
    site = bundle.site
    plan = pop[0].copy()
    n = len(plan)
    refiner = ga.Refiner(site, sc, 2.0, 5.0)
    rng = np.random.default_rng(1)
    refiner.refine(plan, 1, rng)  # loads the plan's lists, compiles
    t_round = _median_s(lambda: refiner.refine(refiner.views, 1, rng), repeats)
    s = sc.score(refiner.views)
    disagree = (abs(refiner.state.n_seen - int(np.count_nonzero(s.seen)))
                + abs(refiner.state.n_functional - int(np.count_nonzero(s.functional))))
    # The reference judges one-image moves by scoring whole plans (16 of them suffice
    # for its time per move: it is the same plan pass each time).
    k = min(n, 16)
    cand = site.clip_views(plan + rng.normal(0, 1, plan.shape) * [2, 2, 2, 5, 5])
    pops = np.repeat(plan[None], k, axis=0)
    pops[np.arange(k), np.arange(k)] = cand[:k]
    t_ref = _median_s(lambda: sc.score_population(pops), repeats) / k
    t_move = t_round / n
    print(f"  one-image moves (a refinement round of {n}): incremental {t_move * 1e3:8.3f} ms a "
          f"move (its image pass + list updates) vs reference {t_ref * 1e3:8.3f} ms (a whole "
          f"plan): {t_ref / t_move:5.1f} x faster; disagreement {disagree} points")


def horizon(bundle, pop: np.ndarray, repeats: int) -> None:
    """The horizon-map kernel against the reference: speed, score and pair agreement."""
    site = bundle.site
    site.scorer().horizon()  # compiles
    sc = site.scorer()
    t = time.perf_counter()
    hmap = sc.horizon()[0]
    build = time.perf_counter() - t
    ref = _median_s(lambda: sc.score_population(pop), repeats)
    hz = _median_s(lambda: sc.score_population_horizon(pop), repeats)
    a, h = sc.score_population(pop), sc.score_population_horizon(pop)
    print(f"  horizon map ({hmap.shape[1]} sectors x {hmap.shape[2]} bands, "
          f"{hmap.nbytes / 2**20:.1f} MiB, built in {build:.2f} s): population {hz * 1e3:8.1f} "
          f"ms vs reference {ref * 1e3:8.1f} ms: {ref / hz:4.2f} x faster; Fc differs by at "
          f"most {100 * np.abs(a[1] - h[1]).max():.2f} points, C by "
          f"{100 * np.abs(a[0] - h[0]).max():.2f}")
    views = np.concatenate([pop[0][:12], pop[-1][:12]])  # perturbed grid and random images
    free = site.scorer(occlusion=False)
    masks = sc.horizon_masks(views)
    t_ = site.terrain
    rng = np.random.default_rng(5)
    pairs = differ = los_n = los_hz = los_ref = 0
    for k, v in enumerate(views):
        cand = free.score(v[None]).seen
        seen_ref = sc.score(v[None]).seen
        seen_hz = (masks[k] & 16) != 0
        pairs += int(cand.sum())
        differ += int((cand & (seen_ref != seen_hz)).sum())
        idx = np.nonzero(cand)[0]
        for p in rng.choice(idx, size=min(60, len(idx)), replace=False):
            los = t_.line_of_sight(v[:3], t_.point_enu_m[p], 0.05)
            los_n += 1
            los_hz += los != seen_hz[p]
            los_ref += los != seen_ref[p]
    print(f"  horizon vs reference: {differ}/{pairs} point-camera pairs differ "
          f"({100 * differ / max(pairs, 1):.2f} %); vs exact line of sight on {los_n} sampled "
          f"pairs: horizon {100 * los_hz / max(los_n, 1):.2f} %, reference "
          f"{100 * los_ref / max(los_n, 1):.2f} % differ")


def los_disagreement(site, cameras: int = 12, per_camera: int = 150, seed: int = 3) -> str:
    """The reference kernel's occlusion against the exact line-of-sight test on pairs
    sampled from what random grid-like cameras see without occlusion."""
    from planner import baselines
    rng = np.random.default_rng(seed)
    grid = baselines.grid(site)
    occ, free = site.scorer(occlusion=True), site.scorer(occlusion=False)
    t = site.terrain
    disagree = total = 0
    for _ in range(cameras):
        v = baselines.perturb(grid[rng.integers(0, len(grid))][None], rng, 10.0, 30.0)
        v = site.clip_views(v)
        seen_occ, seen_free = occ.score(v).seen, free.score(v).seen
        idx = np.nonzero(seen_free)[0]
        for p in rng.choice(idx, size=min(per_camera, len(idx)), replace=False):
            los = t.line_of_sight(v[0, :3], t.point_enu_m[p], 0.05)
            disagree += los != seen_occ[p]
            total += 1
    return (f"reference occlusion vs exact line of sight: {disagree}/{total} pairs differ "
            f"({100 * disagree / max(total, 1):.2f} %)")


def load() -> str:
    return "load average %.2f %.2f %.2f" % os.getloadavg()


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
