"""Site files build the planner's own dataclasses; a new planner field is one rule."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from mission import config
from mission.config import build_dataclass, load_yaml, parse_site_config
from mission.errors import ConfigError
from planner.errors import PlanError
from planner.ga import GAParams
from planner.scoring import Weights
from planner.site import Survey

SITE = (Path(__file__).parent / "data" / "small_site.yaml").read_text()
FILE = Path("/sites/site.yaml")


def parse(text: str):
    return parse_site_config(load_yaml(text, FILE), FILE)


def test_site_config_holds_the_planners_dataclasses():
    c = parse(SITE)
    assert type(c.survey) is Survey and type(c.optimizer) is GAParams
    assert type(c.weights) is Weights and c.tsp_time_limit_s == 2.0
    # Keys the file leaves out take the planner's defaults, not copies of them.
    assert c.survey.front_overlap == Survey.front_overlap
    assert c.survey.elevation_deg == Survey.elevation_deg
    assert c.optimizer.crossover == GAParams.crossover
    assert c.optimizer.tolerance == GAParams.tolerance  # not a site-file key: untouched
    assert c.weights == Weights()
    assert c.survey.max_gsd_m == pytest.approx(1.5 * c.survey.gsd_m)


def test_yaml_1_2_numbers():
    c = parse(SITE.replace("planning_resolution_m: 2.0", "planning_resolution_m: 2e0")
              .replace("gsd_m: 0.01", "gsd_m: 1E-2"))
    assert c.terrain.planning_resolution_m == 2.0 and c.survey.gsd_m == 0.01


@dataclasses.dataclass(frozen=True)
class _Future:
    """A planner dataclass with a field added later, validated where it lives."""

    population: int = 30
    stop: str = "converged"

    def __post_init__(self):
        if self.stop == "never" and self.population > 100:
            raise PlanError("stop = 'never' needs population <= 100")


def test_a_new_planner_field_needs_one_rule():
    rules = {"population": lambda r, d, got: r.number("population", d, integer=True, lo=4),
             "stop": lambda r, d, got: r.string("stop", d, choices=("converged", "never"))}

    def build(section: dict):
        reader = config._Reader(FILE, section, "optimizer", tuple(rules))
        return build_dataclass(_Future, reader, rules)

    assert build({}) == _Future()
    assert build({"stop": "never"}).stop == "never"
    with pytest.raises(ConfigError, match=r"optimizer.stop = 'sometimes': must be one of"):
        build({"stop": "sometimes"})
    with pytest.raises(ConfigError, match=r"site.yaml: optimizer: stop = 'never' needs"):
        build({"stop": "never", "population": 500})
    with pytest.raises(ConfigError, match="unknown key 'optimizer.stp'.*did you mean 'stop'"):
        build({"stp": "never"})


def test_every_planner_default_is_valid_for_its_rule():
    """The planner's defaults pass the site file's checks (no rule is stricter)."""
    c = parse(SITE.replace("optimizer: {population: 6, max_generations: 2, seed: 1, "
                           "tsp_time_limit_s: 2}", ""))
    assert c.optimizer == GAParams()


def test_optimizer_starts_default_and_bounds():
    from planner.multistart import DEFAULT_STARTS
    assert parse(SITE).optimizer_starts == DEFAULT_STARTS
    c = parse(SITE.replace("tsp_time_limit_s: 2}", "tsp_time_limit_s: 2, starts: 1}"))
    assert c.optimizer_starts == 1
    for bad in ("0", "2.5", "65", "many"):
        with pytest.raises(ConfigError, match=rf"optimizer.starts = '?{bad}'?: must be"):
            parse(SITE.replace("tsp_time_limit_s: 2}", f"tsp_time_limit_s: 2, starts: {bad}}}"))


def test_flight_time_budget_and_stereo_weight():
    c = parse(SITE)
    assert c.flight_time_budget is None and c.weights.stereo == 0.0
    c = parse(SITE.replace("tsp_time_limit_s: 2}", "tsp_time_limit_s: 2, flight_time_budget: 1.1,"
                                                   " weights: {stereo: 2}}"))
    assert c.flight_time_budget == 1.1 and c.weights.stereo == 2.0
    for bad in ("0.9", "fast", "101"):
        with pytest.raises(ConfigError, match=rf"optimizer.flight_time_budget = '?{bad}'?: must be"):
            parse(SITE.replace("tsp_time_limit_s: 2}",
                               f"tsp_time_limit_s: 2, flight_time_budget: {bad}}}"))
    with pytest.raises(ConfigError, match="optimizer.weights.stereo = -1: must be"):
        parse(SITE.replace("tsp_time_limit_s: 2}", "tsp_time_limit_s: 2, weights: {stereo: -1}}"))
