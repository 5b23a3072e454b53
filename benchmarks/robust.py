"""Nominal vs robust optimum under a measured execution error model (issue 20).

    python benchmarks/robust.py --error-model out/demo-spillway/flight/error_model.json \
        [--configs demo case1_spillway] [--seeds 1 2 3 4 5] [--control]

``--error-model`` takes an ``error_model.json`` or a ``rescore.json`` (its ``error_model``).
Per site and seed, what ``fly-plan plan --error-model`` does: the optimiser on the nominal
fitness at the site's image count (the nominal optimum), then that plan refined on the
expected fitness over the copies perturbed by the model (the robust optimum,
:func:`flyplan.actions.plan.robust_optimum`'s settings); each is scored nominally and
under the model (200 fresh draws, another seed than the refinement's). ``--control``
also refines the nominal optimum as long on a zero error model (moves judged nominally):
what the extra moves alone give, so that the robust gain is not mistaken for more search.
Prints per seed, then the mean, sd and max-min spread over the seeds, and the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402


def load_model(path: Path):
    from planner.errormodel import ErrorModel
    doc = json.loads(Path(path).read_text())
    return ErrorModel.from_dict(doc.get("error_model", doc))


def _refined(bundle, views, model, seed):
    """The robust optimum's refinement of ``views`` (plan's settings, this seed)."""
    from dataclasses import replace

    from flyplan.actions.plan import ROBUST
    from planner import ga
    from planner.robustrefine import refine_robust
    rr = refine_robust(bundle.site, views, model, replace(ROBUST, seed=seed))
    return ga.clean_up(bundle.site, rr.views, bundle.config.vehicle.min_clearance_m), rr


def run_seed(bundle, model, seed: int, control: bool) -> dict:
    """One seed's figures (fractions) and seconds."""
    from dataclasses import replace

    from flyplan.actions.plan import under_model
    from planner import baselines, ga
    from planner.errormodel import ErrorModel
    site = bundle.site
    sc = site.scorer()
    n = site.survey.n_images or len(baselines.grid(site))
    t0 = time.perf_counter()
    nom = ga.optimise(site, replace(bundle.config.optimizer, seed=seed), n_images=n,
                      min_clearance_m=bundle.config.vehicle.min_clearance_m)
    t1 = time.perf_counter()
    rob, rr = _refined(bundle, nom.views, model, seed)
    t2 = time.perf_counter()

    def um(v):
        return under_model(sc, v, model, seed)["functional_coverage_mean"]
    row = {"seed": seed, "nom_nominal": sc.score(nom.views).functional_coverage,
           "nom_model": um(nom.views), "rob_nominal": sc.score(rob).functional_coverage,
           "rob_model": um(rob), "ga_s": t1 - t0, "refine_s": t2 - t1, "rounds": rr.rounds}
    if control:
        ctl, _ = _refined(bundle, nom.views, ErrorModel(np.zeros((3, 5))), seed)
        row.update(ctl_nominal=sc.score(ctl).functional_coverage, ctl_model=um(ctl))
    return row


def _stats(x) -> str:
    x = 100 * np.asarray(x)
    return f"{x.mean():6.2f} (sd {x.std(ddof=1):.2f}, spread {np.ptp(x):.2f})"


def run_site(config: str, seeds: list[int], model, control: bool) -> None:
    from mission.site import load_site
    bundle = load_site(REPO / "configs" / f"{config}.yaml")
    print(f"\n{config}: {bundle.site.terrain.n_points} points, model of {model.n_samples} "
          f"photos ({model.autopilot}); Fc %, nominal / under the model", flush=True)
    rows = []
    for seed in seeds:
        r = run_seed(bundle, model, seed, control)
        rows.append(r)
        ctl = (f"; control {100 * r['ctl_nominal']:.2f} / {100 * r['ctl_model']:.2f}"
               if control else "")
        print(f"  seed {seed}: nominal optimum {100 * r['nom_nominal']:.2f} / "
              f"{100 * r['nom_model']:.2f} ({r['ga_s']:.0f} s); robust optimum "
              f"{100 * r['rob_nominal']:.2f} / {100 * r['rob_model']:.2f} ({r['rounds']} "
              f"rounds, {r['refine_s']:.0f} s){ctl}", flush=True)
    col = {k: [r[k] for r in rows] for k in rows[0]}
    gain = np.subtract(col["rob_model"], col["nom_model"])
    loss = np.subtract(col["nom_nominal"], col["rob_nominal"])
    print(f"  over seeds {seeds}: mean (sd, max-min spread), percent")
    for k, label in (("nom_nominal", "nominal optimum, nominal"),
                     ("nom_model", "nominal optimum, under the model"),
                     ("rob_nominal", "robust optimum, nominal"),
                     ("rob_model", "robust optimum, under the model")):
        print(f"    {label:34s} {_stats(col[k])}")
    print(f"    {'gain under the model (paired)':34s} {_stats(gain)}, min {100 * gain.min():+.2f}")
    print(f"    {'nominal loss (paired)':34s} {_stats(loss)}, max {100 * loss.max():+.2f}")
    print(f"    worst robust {100 * min(col['rob_model']):.2f} vs best nominal "
          f"{100 * max(col['nom_model']):.2f} under the model")
    spread = 100 * max(np.ptp(col["nom_model"]), np.ptp(col["rob_model"]))
    print(f"    strict reading: smallest paired gain {100 * gain.min():+.2f} and mean gain "
          f"{100 * gain.mean():+.2f} vs the larger max-min spread under the model "
          f"(nominal or robust plans) {spread:.2f}: "
          f"{'beats it' if 100 * gain.min() > spread else 'does not beat it'}")
    if control:
        print(f"    {'control (nominal moves), model':34s} {_stats(col['ctl_model'])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--error-model", required=True, type=Path)
    ap.add_argument("--configs", nargs="+", default=["demo", "case1_spillway"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3, 4, 5])
    ap.add_argument("--control", action="store_true",
                    help="also refine as long on a zero error model (nominal moves)")
    args = ap.parse_args()
    print(machine())
    model = load_model(args.error_model)
    for c in args.configs:
        run_site(c, args.seeds, model, args.control)


if __name__ == "__main__":
    main()
