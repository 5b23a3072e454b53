"""fly-plan plan --error-model: the robust optimum beside the nominal one, every plan under
the measured error, the measured robustness curve; a bad model file is one line."""

from __future__ import annotations

import json

import numpy as np

from planner.multistart import DEFAULT_STARTS
from planner.errormodel import ErrorModel
from tests.helpers import fly_plan, small_demo


def _model_file(tmp_path, up_bias_m=-1.5):
    rng = np.random.default_rng(4)
    r = np.column_stack([rng.normal(0, 1.0, 24), rng.normal(0, 1.0, 24),
                         rng.normal(up_bias_m, 0.5, 24), rng.normal(0, 1.0, 24),
                         rng.normal(0, 1.0, 24)])
    path = tmp_path / "error_model.json"
    path.write_text(json.dumps(ErrorModel(r, "px4", ("test",)).as_dict()))
    return path


def test_plan_with_an_error_model_reports_nominal_and_robust(tmp_path):
    site = small_demo(tmp_path)
    out = tmp_path / "out"
    r = fly_plan("plan", site, "--out", out, "--error-model", _model_file(tmp_path), "--json")
    assert r.returncode in (0, 3), r.stderr
    report = json.loads(r.stdout)
    assert set(report["plans"]) == {"grid", "noisy_grid", "arc", "double_grid", "five_way",
                                    "optimized", "robust"}
    under = report["under_error_model"]
    assert set(under) == set(report["plans"])
    for name, u in under.items():
        # Perturbing a plan by the measured error cannot see more than it could in theory;
        # each figure is a share and the 10th percentile is below the mean.
        assert 0 <= u["p10"] <= u["functional_coverage_mean"] <= 1
    rv = report["robust_vs_nominal"]
    assert np.isclose(rv["gain_under_model"], under["robust"]["functional_coverage_mean"]
                      - under["optimized"]["functional_coverage_mean"], atol=1e-6)
    assert report["error_model"]["n_samples"] == 24
    curves = report["robustness_measured"]
    assert set(curves) == {"optimized", "robust"}
    assert [lv["scale"] for lv in curves["optimized"]] == [0.0, 0.5, 1.0, 2.0, 3.0]
    assert curves["optimized"][0]["functional_coverage_mean"] == \
        report["plans"]["optimized"]["functional_coverage"]
    assert (out / "robustness_measured.png").stat().st_size > 1000
    plans = json.loads((out / "plan.json").read_text())["plans"]
    assert "robust" in plans and len(plans["robust"]["images"]) > 0
    assert "Robust optimum" in (out / "report.md").read_text()
    # The optimised plan is the best of the optimiser's starts, and the robust optimum
    # refines that plan (the one shipped), not another start's.
    starts = report["optimizer"]["starts"]
    assert starts["count"] == DEFAULT_STARTS == len(starts["fitness"])
    assert starts["seeds"][0] == 1 and starts["chosen"] == int(np.argmax(starts["fitness"]))
    assert np.isclose(report["plans"]["optimized"]["fitness"],
                      starts["fitness"][starts["chosen"]], atol=1e-6)


def test_a_bad_error_model_is_one_line(tmp_path):
    site = small_demo(tmp_path)
    for text, why in (("{", "not JSON"), ('{"kind": "x"}', "not a fly-plan error model")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        r = fly_plan("plan", site, "--out", tmp_path / "o", "--error-model", bad)
        assert r.returncode == 2 and why in r.stderr and str(bad) in r.stderr
        assert r.stderr.count("\n") == 1 and not (tmp_path / "o").exists()
    r = fly_plan("plan", site, "--out", tmp_path / "o", "--error-model", tmp_path / "none.json")
    assert r.returncode == 2 and "no such file" in r.stderr
