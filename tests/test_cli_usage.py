"""The command line's own errors: one line, exit 2, no usage dump, no traceback; every
option documented; one spelling of the plan names; the main form in ``--help``."""

from __future__ import annotations

import json

import click
import pytest

from flyplan.cli import main
from flyplan.cli.exitcodes import EXIT_UNSAFE, EXIT_USAGE
from tests.helpers import REPO, fly_plan, small_site


run = fly_plan


def one_line_usage_error(r, needle: str) -> None:
    assert r.returncode == EXIT_USAGE, r.stdout + r.stderr
    assert r.stderr.count("\n") == 1 and r.stderr.startswith("fly-plan: error: "), r.stderr
    assert needle in r.stderr, r.stderr
    assert "Usage:" not in r.stderr and "Traceback" not in r.stderr and r.stdout == ""


@pytest.mark.parametrize("home,needle", [
    ("abc", "expected LAT,LON,ALT"),
    ("91,0,0", "latitude in [-90, 90]"),
    ("0,181,0", "longitude in [-180, 180]"),
    ("nan,nan,nan", "must be finite"),
    ("", "expected LAT,LON,ALT"),
    ("47.39,8.54,inf", "must be finite"),
    ("47.39,8.54", "expected LAT,LON,ALT"),
])
def test_sitl_home_errors_are_one_line(home, needle):
    one_line_usage_error(run("sitl", "--home", home, "--duration", "0"), needle)


def test_export_errors_are_one_line(tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"images": []}))
    one_line_usage_error(run("export", plan, "--format", "shp", "-o", tmp_path / "x.shp"),
                         "'shp' is not one of")
    one_line_usage_error(run("export", plan, "--format", "kml", "-o", "/nonexistent/x.kml"),
                         "folder /nonexistent does not exist")
    one_line_usage_error(run("export", tmp_path / "nope.json", "--format", "kml", "-o",
                             tmp_path / "x.kml"), "nope.json: plan file not found")


@pytest.mark.parametrize("limit", ["-1", "0", "soon"])
def test_tsp_time_limit_must_be_positive(tmp_path, limit):
    f = tmp_path / "t.tsp"
    f.write_text("NAME: t\nTYPE: TSP\nDIMENSION: 3\nEDGE_WEIGHT_TYPE: EUC_2D\n"
                 "NODE_COORD_SECTION\n1 0 0\n2 3 0\n3 0 4\nEOF\n")
    one_line_usage_error(run("tsp", f, "--time-limit", limit), "--time-limit")


def test_unknown_command_option_and_missing_argument():
    one_line_usage_error(run("bogus"), "No such command 'bogus'")
    one_line_usage_error(run("plan"), "Missing argument 'SITE.yaml'")
    one_line_usage_error(run("score", "x.yaml", "--bogus"), "No such option '--bogus'")


def test_help_shows_the_main_form():
    r = run("--help")
    assert r.returncode == 0
    assert "fly-plan SITE.yaml" in r.stdout.splitlines()[0]
    for command in ("fly", "plan", "score", "export", "tsp", "sitl", "rescore", "refly",
                    "simulate"):
        assert command in r.stdout


def test_every_option_has_help_text():
    undocumented = [f"{name} {opt.opts[0]}" for name, cmd in main.commands.items()
                    for opt in cmd.params
                    if isinstance(opt, click.Option) and not opt.help]
    assert undocumented == []


def test_tsp_help_names_every_distance_rule():
    from planner.tsplib import SUPPORTED
    text = main.commands["tsp"].help
    assert all(kind in text for kind in SUPPORTED)


def test_plan_names_have_one_spelling_and_accept_the_other(tmp_path):
    site = small_site(tmp_path)
    r = run("score", site, "--plan", "noisy-grid", "--plan", "noisy_grid", "--json")
    assert r.returncode == 0, r.stderr
    assert list(json.loads(r.stdout)["plans"]) == ["noisy_grid"]
    for name, cmd in main.commands.items():
        for opt in cmd.params:
            if opt.name == "plan_name":
                assert "noisy_grid" in opt.help and opt.default == "optimized", name


def test_plan_out_defaults_to_out_site_name(tmp_path):
    site = small_site(tmp_path, **{"optimizer.population": 8, "optimizer.max_generations": 2,
                                   "optimizer.tsp_time_limit_s": 2})
    r = run("plan", site, "--json", cwd=tmp_path)
    assert r.returncode in (0, EXIT_UNSAFE), r.stderr
    report = json.loads(r.stdout)
    out = tmp_path / "out" / report["site"]["name"]
    assert (out / "plan.json").is_file() and (out / "report.json").is_file()
    timings = report["timings_s"]
    assert set(timings) == {"load", "ga", "tours", "missions", "robustness", "figures"}
    assert all(t >= 0 for t in timings.values())
    assert json.loads((out / "report.json").read_text())["timings_s"] == timings


def test_an_unsafe_mission_exits_3_in_plan_and_in_the_main_job(tmp_path):
    site = small_site(tmp_path, **{"optimizer.population": 8, "optimizer.max_generations": 2,
                                   "optimizer.tsp_time_limit_s": 2,
                                   "vehicle.battery_minutes": 0.05})  # no photo fits
    r = run("plan", site, "--out", tmp_path / "p")
    assert r.returncode == EXIT_UNSAFE, r.stderr
    assert (tmp_path / "p" / "plan.json").is_file() and "refused" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    r = run(site, "--out", tmp_path / "f", "--rerun", "off")
    assert r.returncode == EXIT_UNSAFE, r.stderr
    assert (tmp_path / "f" / "plan.json").is_file() and not (tmp_path / "f" / "flight").exists()
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_max_agl_below_the_clearance_is_one_line_naming_the_keys(tmp_path):
    site = small_site(tmp_path, **{"vehicle.max_agl_m": 3.0})
    r = run("plan", site, "--out", tmp_path / "p")
    assert r.returncode == 2 and not (tmp_path / "p").exists()
    assert "vehicle.max_agl_m = 3" in r.stderr and "vehicle.min_clearance_m = 5" in r.stderr
    assert str(site) in r.stderr and r.stderr.count("\n") == 1


def test_readme_lists_every_option_of_every_command():
    text = (REPO / "README.md").read_text()
    section = text[text.index("### Every option"):text.index("## After the flight")]
    missing = []
    for name, cmd in main.commands.items():
        head = "#### `fly-plan SITE.yaml`" if name == "fly" else f"#### `fly-plan {name}"
        if head not in section:
            missing.append(name)
            continue
        part = section[section.index(head):].split("\n#### ")[0]
        missing += [f"{name} {opt.opts[-1]}" for opt in cmd.params
                    if isinstance(opt, click.Option) and f"`{opt.opts[-1]}`" not in part]
    assert missing == []
