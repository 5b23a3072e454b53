"""Does the objective predict the reconstruction? Predicted against measured, per plan.

    python benchmarks/stereo_fit.py --time configs/case1_spillway.yaml
    python benchmarks/stereo_fit.py --runs configs/case1_spillway.yaml=out/v/case1 \\
        --runs configs/case2_levee_scaled.yaml=out/v/case2 ... \\
        [--fit case1_spillway,case2_levee_scaled] [--json]

Each ``--runs SITE.yaml=DIR`` names a site and the folder where ``fly-plan plan SITE.yaml
--out DIR`` wrote plan.json and ``fly-plan simulate`` its results: ``DIR/sim/report.json``
(every plan in one run) and/or ``DIR/sim_<plan>/sim/report.json`` (one plan a run, with a
copy of plan.json in ``DIR/sim_<plan>``). Per plan it computes functional coverage Fc and
the stereo objective's predictions (planner.stereo: completeness S, steep-face S, mean
error) and reads the measured dense completeness, steep-face completeness and mean error.

The stereo model's free parameters (gamma, tau, m_best, k_best) are chosen on the
``--fit`` sites only (the best Spearman rho of S against measured dense completeness over
those sites' plans; ties to the simpler model); the report then gives Spearman rho per
metric over the other sites (validation) and over all, for S and for Fc beside it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402

GRID = {"gamma": (0.0, 1.0, 2.0, 4.0), "tau": (0.1, 0.25, 0.5, 1.0, 2.0),
        "m_best": (8, 12), "k_best": (4, 8)}
# (measured, the stereo prediction of it, the sign that makes Fc's rho read "predicts
# well" when positive: Fc is a quality score, so against an error it counts negated)
METRICS = (("dense_completeness", "stereo_completeness", 1),
           ("dense_completeness_steep", "stereo_completeness_steep", 1),
           ("dense_mean_error_m", "stereo_mean_error_m", -1))


def _measured(out: Path) -> dict:
    """{plan: metrics} from every simulation report under ``out``."""
    found = {}
    for rep in [out / "sim" / "report.json", *sorted(out.glob("sim_*/sim/report.json"))]:
        if rep.is_file():
            found.update(json.loads(rep.read_text())["plans"])
    return found


def _site_rows(site_file: str, out: Path) -> tuple[str, list[dict], object, dict]:
    from mission.files.planfile import read_plans
    from mission.site import load_site
    bundle = load_site(site_file)
    plans = read_plans(out / "plan.json", bundle.frame)
    measured = _measured(out)
    key = Path(site_file).stem
    rows = []
    for name, m in measured.items():
        if name not in plans or m.get("dense_completeness") is None:
            continue
        rows.append({"site": key, "plan": name, "n_images": len(plans[name]),
                     **{k: m.get(k) for k, _, _ in METRICS}, "_views": plans[name]})
    return key, rows, bundle, plans


def _predict(rows: list[dict], sites: dict, params) -> None:
    """Fills each row's Fc and stereo predictions under ``params``."""
    from planner.stereo import StereoScorer
    for key, bundle in sites.items():
        nominal = bundle.site.scorer()
        sc = StereoScorer(nominal, params)
        for r in rows:
            if r["site"] == key:
                v = r["_views"]
                if "functional_coverage" not in r:
                    r["functional_coverage"] = nominal.score(v).functional_coverage
                r.update(sc.stereo(v).summary())


def _rho(rows: list[dict], measured: str, predicted: str, sign: int = 1) -> float | None:
    from scipy.stats import spearmanr
    pairs = [(r[measured], r[predicted]) for r in rows
             if r.get(measured) is not None and r.get(predicted) is not None]
    if len(pairs) < 3:
        return None
    a, b = zip(*pairs)
    rho = spearmanr(a, b).statistic
    return None if rho != rho else round(sign * float(rho), 3)


def _fit(rows: list[dict], sites: dict, fit_sites: list[str]):
    from planner.stereo import StereoParams
    fit_rows = [r for r in rows if r["site"] in fit_sites]
    best, best_p = -2.0, StereoParams()
    for g, t, m, k in itertools.product(*GRID.values()):
        p = StereoParams(gamma=g, tau=t, m_best=m, k_best=k)
        _predict(fit_rows, {s: sites[s] for s in fit_sites}, p)
        rho = _rho(fit_rows, "dense_completeness", "stereo_completeness")
        if rho is not None and rho > best + 1e-9:
            best, best_p = rho, p
    return best_p, best


def timing(site_file: str, population: int = 30, repeats: int = 5) -> dict:
    """Median seconds to score a population of perturbed grids (the GA's first
    population) with the nominal kernel and with the stereo objective, and of one
    stereo refinement round of the best plan."""
    import statistics
    import time

    import numpy as np

    from mission.site import load_site
    from planner import baselines, ga
    from planner.stereo import StereoScorer
    site = load_site(site_file).site
    params = ga.GAParams(population=population, seed=1)
    rng = np.random.default_rng(1)
    pop = ga.initial_population(site, len(baselines.grid(site)), params, rng, site.bounds())
    nominal, stereo = site.scorer(), StereoScorer(site.scorer())

    def med(f):
        f()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        return round(statistics.median(ts), 4)
    r = stereo.refiner(site, params.refine_step_m, params.refine_step_deg)
    return {"site": Path(site_file).stem, "population": population, "n_images": pop.shape[1],
            "nominal_s": med(lambda: nominal.score_population(pop)),
            "stereo_s": med(lambda: stereo.score_population(pop)),
            "stereo_refine_round_s": med(lambda: r.refine(pop[0], 1, rng))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--time", metavar="SITE.yaml",
                    help="only the population timing of one site (no --runs needed)")
    ap.add_argument("--runs", action="append", metavar="SITE.yaml=DIR")
    ap.add_argument("--extra", action="append", metavar="SITE.yaml=DIR",
                    help="more simulated plans of a site (another objective's run); counted "
                         "with the site in the validation unless --fit names it")
    ap.add_argument("--fit", default="case1_spillway,case2_levee_scaled")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if a.time:
        print(json.dumps({"machine": machine(), **timing(a.time)}))
        return
    if not a.runs:
        ap.error("--runs SITE.yaml=DIR is required (or --time SITE.yaml)")
    rows, sites = [], {}
    for spec in a.runs:
        site_file, _, out = spec.partition("=")
        key, site_rows, bundle, plans = _site_rows(site_file, Path(out))
        rows += site_rows
        sites[key] = bundle
    for spec in a.extra or []:  # plans of another run (another objective) of a site above
        site_file, _, out = spec.partition("=")
        key, extra_rows, bundle, _ = _site_rows(site_file, Path(out))
        tag = Path(out).parent.name
        for r in extra_rows:
            r["plan"] = f"{r['plan']}@{tag}"
        rows += extra_rows
        sites.setdefault(key, bundle)
    fit_sites = [s for s in a.fit.split(",") if s in sites]
    params, fit_rho = _fit(rows, sites, fit_sites)
    _predict(rows, sites, params)
    val = [r for r in rows if r["site"] not in fit_sites]
    table = {}
    for measured, predicted, sign in METRICS:
        table[measured] = {
            "stereo": {"validation": _rho(val, measured, predicted),
                       "all": _rho(rows, measured, predicted)},
            "fc": {"validation": _rho(val, measured, "functional_coverage", sign),
                   "all": _rho(rows, measured, "functional_coverage", sign)}}
    for r in rows:
        r.pop("_views")
    result = {"machine": machine(), "fit_sites": fit_sites,
              "validation_sites": sorted({r["site"] for r in val}),
              "params": params.__dict__, "fit_rho": fit_rho, "rho": table, "rows": rows}
    if a.json:
        print(json.dumps(result, indent=1, default=float))
        return
    print(f"machine: {result['machine']}")
    print(f"fitted on {', '.join(fit_sites)} (rho {fit_rho}); params {params.__dict__}")
    print(f"{'site':22s} {'plan':12s} {'n':>4s} {'Fc':>6s} {'S':>6s} {'S_st':>6s} "
          f"{'err_p':>6s} | {'dense':>6s} {'steep':>6s} {'err':>6s}")
    for r in rows:
        def f(x, s=100):
            return f"{s * x:6.1f}" if x is not None else "     -"
        print(f"{r['site'][:22]:22s} {r['plan'][:12]:12s} {r['n_images']:4d} "
              f"{f(r['functional_coverage'])} {f(r['stereo_completeness'])} "
              f"{f(r['stereo_completeness_steep'])} {f(r['stereo_mean_error_m'])} | "
              f"{f(r['dense_completeness'])} {f(r['dense_completeness_steep'])} "
              f"{f(r['dense_mean_error_m'])}")
    print("Spearman rho (validation sites / all), oriented so that +1 predicts perfectly "
          "(Fc against the error: negated):")
    for measured, d in table.items():
        print(f"  {measured:26s} S {d['stereo']['validation']} / {d['stereo']['all']}   "
              f"Fc {d['fc']['validation']} / {d['fc']['all']}")


if __name__ == "__main__":
    main()
