"""Reconstruction simulation: time per stage and in total, and the Table 11 it gives.

    python benchmarks/simulate.py [--site configs/case1_spillway.yaml] [--out out/case1]
                                  [--plans grid,noisy_grid,arc,optimized] [--fast]
                                  [--render-repeats 5]

Plans the site first when ``OUT/plan.json`` is missing (not timed), then runs
``fly-plan simulate``'s pipeline on every plan and prints, per plan, the seconds of each
stage (render, features, matching, mapping, evaluation), the total, the per-image render
time (median of ``--render-repeats`` single-image renders) and the Table 11 row.
Target: the four-plan case-1 comparison (plan and simulate, dense on) in <= 20 min on a
2-core machine.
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


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--site", default=str(REPO / "configs" / "case1_spillway.yaml"))
    ap.add_argument("--out", default=str(REPO / "out" / "case1"))
    ap.add_argument("--plans", default="grid,noisy_grid,arc,optimized")
    ap.add_argument("--fast", action="store_true")
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--render-repeats", type=int, default=5)
    a = ap.parse_args()

    import numpy as np

    from mission.files.planfile import read_plans
    from flyplan.actions.plan import plan_site
    from flyplan.actions.simulate import simulate_site
    from reconstruction.options import SimOptions
    from reconstruction.photos import plan_poses
    from reconstruction.truth import make_truth
    from mission.site import load_site
    from reconstruction.render import intrinsics_for, render

    print(f"machine: {machine()}")
    bundle = load_site(a.site)
    out = Path(a.out)
    if not (out / "plan.json").is_file():
        t = time.perf_counter()
        plan_site(bundle, out)
        print(f"planned {a.site} in {time.perf_counter() - t:.1f} s (not counted)")
    opts = SimOptions(scale=a.scale, fast=a.fast)
    intr = intrinsics_for(bundle.site.camera, a.scale)
    # per-image render time on one image, after a warm-up (numba compilation)
    truth = make_truth(bundle, opts, intr)
    views = read_plans(out / "plan.json", bundle.frame)["grid"]
    p = plan_poses(bundle, views[:1], opts)[0]
    render(truth, intr, p.centre_enu_m[None], p.R[None])
    times = []
    for _ in range(a.render_repeats):
        t = time.perf_counter()
        render(truth, intr, p.centre_enu_m[None], p.R[None])
        times.append(time.perf_counter() - t)
    print(f"truth {truth.shape[1]}x{truth.shape[0]} cells at {truth.resolution_m:.3f} m; "
          f"one {intr.width_px}x{intr.height_px} image renders in "
          f"{statistics.median(times):.2f} s (median of {a.render_repeats}, one thread "
          f"per image)")
    t0 = time.perf_counter()
    report = simulate_site(bundle, out, a.plans.split(","), None, opts)
    total = time.perf_counter() - t0
    print(f"{'plan':<12}{'images':>7}{'reg':>5}{'render':>8}{'feat':>7}{'match':>7}"
          f"{'map':>7}{'eval':>6}{'total':>7}  mean/std/p95 cm   compl %  steep %")
    for name, m in report["plans"].items():
        t = m.get("timings_s", {})

        def cm(k):
            return f"{100 * m[k]:.2f}" if m.get(k) is not None else "-"
        print(f"{name:<12}{m['n_images']:>7}{m.get('registered_images', 0):>5}"
              + "".join(f"{t.get(k, float('nan')):>{w}.1f}" for k, w in
                        (("render_s", 8), ("features_s", 7), ("matching_s", 7),
                         ("mapping_s", 7), ("evaluation_s", 6), ("total_s", 7)))
              + f"  {cm('mean_error_m')}/{cm('std_error_m')}/{cm('p95_error_m')}"
              f"   {100 * (m.get('completeness') or 0):.2f}"
              f"   {100 * (m.get('completeness_steep') or np.nan):.2f}")
    print(f"total {total:.1f} s ({total / 60:.1f} min) for {len(report['plans'])} plans, "
          f"truth {report['truth_s']:.1f} s")


if __name__ == "__main__":
    main()
