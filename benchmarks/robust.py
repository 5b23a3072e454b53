"""Nominal vs robust optimum under a measured execution error model (issue 20).

    python benchmarks/robust.py --error-model out/demo-spillway/flight/error_model.json \
        [--configs demo case1_spillway] [--seeds 1 2 3 4 5] [--copies 8] [--statistic mean]

``--error-model`` takes an ``error_model.json`` or a ``rescore.json`` (its ``error_model``).
Per site and seed: the optimiser run twice at the grid's image count, once on the nominal
fitness and once on the robust one (expected fitness over ``--copies`` perturbed copies,
common random numbers); each optimum is then scored nominally and under the model (200
fresh draws, another seed than the optimiser's). Prints per seed and the median / spread
over the seeds, and the machine.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402


def load_model(path: Path):
    from planner.errormodel import ErrorModel
    doc = json.loads(Path(path).read_text())
    return ErrorModel.from_dict(doc.get("error_model", doc))


def under_model(scorer, views, model, draws=200, seed=12345) -> float:
    """Mean functional coverage of ``views`` over fresh draws of the model."""
    d = model.draws(len(views), draws, seed)
    return float(scorer.score_population(d.apply(views))[1].mean())


def run_site(config: str, seeds: list[int], model, copies: int, statistic: str) -> None:
    from dataclasses import replace

    from mission.site import load_site
    from planner import baselines, ga
    from planner.errormodel import RobustScorer

    bundle = load_site(REPO / "configs" / f"{config}.yaml")
    site = bundle.site
    sc = site.scorer()
    n = len(baselines.grid(site))
    print(f"\n{config}: {site.terrain.n_points} points, {n} images, model of "
          f"{model.n_samples} photos ({model.autopilot})", flush=True)
    rows = []
    for seed in seeds:
        params = replace(ga.GAParams(), seed=seed)
        t0 = time.perf_counter()
        nom = ga.optimise(site, params, n_images=n)
        t1 = time.perf_counter()
        rs = RobustScorer(sc, model, n_images=n, copies=copies, seed=seed, statistic=statistic)
        rob = ga.optimise(site, params, n_images=n, scorer=rs)
        t2 = time.perf_counter()
        r = (sc.score(nom.views).functional_coverage, under_model(sc, nom.views, model),
             sc.score(rob.views).functional_coverage, under_model(sc, rob.views, model))
        rows.append(r)
        print(f"  seed {seed}: nominal optimum Fc {100 * r[0]:6.2f} % nominal, "
              f"{100 * r[1]:6.2f} % under the model ({t1 - t0:5.1f} s); robust optimum "
              f"{100 * r[2]:6.2f} % / {100 * r[3]:6.2f} % ({t2 - t1:5.1f} s)", flush=True)
    cols = list(zip(*rows))
    med = [statistics.median(c) for c in cols]
    spread = [max(c) - min(c) for c in cols]
    gain = [b - a for a, b in zip(cols[1], cols[3])]
    loss = [a - b for a, b in zip(cols[0], cols[2])]
    print(f"  median over seeds {seeds} (spread max-min), percent:")
    print(f"    nominal optimum: nominal {100 * med[0]:.2f} ({100 * spread[0]:.2f}), "
          f"under model {100 * med[1]:.2f} ({100 * spread[1]:.2f})")
    print(f"    robust optimum:  nominal {100 * med[2]:.2f} ({100 * spread[2]:.2f}), "
          f"under model {100 * med[3]:.2f} ({100 * spread[3]:.2f})")
    print(f"    robust gain under the model: median {100 * statistics.median(gain):+.2f} points "
          f"(min {100 * min(gain):+.2f}); nominal loss median {100 * statistics.median(loss):.2f}"
          f" (max {100 * max(loss):.2f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--error-model", required=True, type=Path)
    ap.add_argument("--configs", nargs="+", default=["demo", "case1_spillway"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--copies", type=int, default=8)
    ap.add_argument("--statistic", choices=("mean", "p10"), default="mean")
    args = ap.parse_args()
    print(machine())
    model = load_model(args.error_model)
    for c in args.configs:
        run_site(c, args.seeds, model, args.copies, args.statistic)


if __name__ == "__main__":
    main()
