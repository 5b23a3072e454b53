"""Property-based fuzzing of what users hand fly-plan: site files, plan files and the
arguments of ``fly-plan score|plan|export``. Any mutation of a valid input gives either a
valid load or one error line (ConfigError / InputFileError; exit 2 through the CLI),
never another exception. The load/validate stage is fuzzed, not full planning, so that
500 examples each take seconds.

Examples are derandomised (the same 500 every run, so the default suite is
deterministic); FLYPLAN_FUZZ_EXAMPLES=N with FLYPLAN_FUZZ_RANDOM=1 explores further.
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from pathlib import Path

import yaml
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.config import load_site_config
from mission.errors import ConfigError, InputFileError
from mission.frames import LocalFrame, utm_crs_wkt
from mission.files.planfile import read_plans
from mission.site import place_site

FUZZ = settings(max_examples=int(os.environ.get("FLYPLAN_FUZZ_EXAMPLES", "500")),
                deadline=None, derandomize=os.environ.get("FLYPLAN_FUZZ_RANDOM") != "1",
                database=None, suppress_health_check=[HealthCheck.too_slow])
WORK = Path(tempfile.mkdtemp(prefix="flyplan-fuzz-"))
SITE = (Path(__file__).parent / "data" / "small_site.yaml").read_text()

# Values a careless hand or a broken tool writes: wrong types, edge numbers, huge ones.
EDGE_NUMBERS = [0, -1, 1, 2, 3, 0.5, -0.0, 1e-300, 1e-4, 1e300, 2 ** 53 + 1, 10 ** 30,
                10 ** 400, float("nan"), float("inf"), float("-inf"), 90, -90, 180, 360]
SCALARS = st.one_of(
    st.none(), st.booleans(), st.sampled_from(EDGE_NUMBERS),
    st.integers(min_value=-10 ** 6, max_value=10 ** 6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12), st.sampled_from(["auto", "", "px4", "spillway", "x" * 300]))
VALUES = st.one_of(
    SCALARS,
    st.lists(SCALARS, max_size=4),
    st.lists(st.lists(st.sampled_from(EDGE_NUMBERS + [-111.63, 40.27]), max_size=3),
             max_size=5),
    st.dictionaries(st.text(max_size=6), SCALARS, max_size=3))


def paths_of(node, prefix=()):
    """Every path (tuple of keys / indices) to a value inside ``node``."""
    out = []
    items = node.items() if isinstance(node, dict) else \
        enumerate(node) if isinstance(node, list) else ()
    for k, v in items:
        out.append(prefix + (k,))
        out.extend(paths_of(v, prefix + (k,)))
    return out


@st.composite
def mutated(draw, doc):
    """``doc`` with one to three mutations: a value replaced, a key or item removed,
    an unknown key added."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, 3))):
        paths = paths_of(doc)
        path = draw(st.sampled_from(paths))
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
        if op == "replace":
            parent[path[-1]] = draw(VALUES)
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(VALUES)
        else:
            parent.append(draw(VALUES))
        if not paths_of(doc):
            break
    return doc


@st.composite
def text_mutated(draw, text):
    """``text`` with a few characters inserted, deleted or replaced."""
    chars = list(text)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(chars)))
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        c = draw(st.sampled_from(list(":-[]{},&*!|>'\"#%@`\n\t 0123456789e.")))
        if op == "insert":
            chars.insert(i, c)
        elif chars:
            i = min(i, len(chars) - 1)
            if op == "delete":
                del chars[i]
            else:
                chars[i] = c
    return "".join(chars)


def safe_dump(doc) -> str | None:
    """YAML of ``doc``, or None where the dumper itself cannot write a value."""
    try:
        return yaml.safe_dump(doc, allow_unicode=True)
    except (ValueError, yaml.YAMLError):  # e.g. an integer past Python's str limit
        return None


def assert_one_line_error(exc: BaseException) -> None:
    msg = str(exc)
    assert msg and "\n" not in msg and len(msg) < 1000, msg


SITE_DOC = yaml.safe_load(SITE)
SITE_TEXTS = st.one_of(mutated(SITE_DOC).map(safe_dump), text_mutated(SITE))


@FUZZ
@given(SITE_TEXTS)
def test_any_mutated_site_file_loads_or_fails_in_one_line(text):
    if text is None:
        return
    path = WORK / "site.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        place_site(load_site_config(path))
    except (ConfigError, InputFileError) as exc:
        assert_one_line_error(exc)


FRAME = LocalFrame(utm_crs_wkt(-111.63, 40.27), 446467.73, 4457648.98)
PLAN_DOC = {"site": {"file": "site.yaml"}, "plans": {
    "grid": {"images": [
        {"index": 0, "east_m": 1.0, "north_m": -2.0, "up_m": 1500.0, "azimuth_deg": 10.0,
         "elevation_deg": -90.0},
        {"index": 1, "east_m": 3.0, "north_m": 4.0, "up_m": 1501.0, "azimuth_deg": 350.0,
         "elevation_deg": -45.0}]},
    "mine": {"images": [
        {"lat_deg": 40.2676, "lon_deg": -111.6296, "alt_amsl_m": 1500.0,
         "azimuth_true_deg": 90.0, "elevation_deg": -60.0}]}}}
PLAN_TEXTS = st.one_of(mutated(PLAN_DOC).map(json.dumps), text_mutated(json.dumps(PLAN_DOC)))


@FUZZ
@given(PLAN_TEXTS)
def test_any_mutated_plan_file_reads_or_fails_in_one_line(text):
    path = WORK / "plan.json"
    path.write_text(text, encoding="utf-8")
    try:
        plans = read_plans(path, FRAME)
    except (ConfigError, InputFileError) as exc:
        assert_one_line_error(exc)
        return
    for views in plans.values():  # what is accepted is usable
        assert views.ndim == 2 and views.shape[1] == 5 and len(views) > 0
        assert all(math.isfinite(v) for v in views.ravel())
        assert ((views[:, 4] >= -90) & (views[:, 4] <= 0)).all()


# --- CLI arguments ----------------------------------------------------------------------

def _cli_files() -> dict[str, str]:
    """Files for the CLI fuzz: a valid site and plan, broken ones, a folder, nothing."""
    (WORK / "cli").mkdir(exist_ok=True)
    d = WORK / "cli"
    (d / "good.yaml").write_text(SITE)
    (d / "bad.yaml").write_text(SITE.replace("gsd_m: 0.01", "gsd_m: -1"))
    (d / "broken.yaml").write_text("name: [unclosed\n")
    (d / "plan.json").write_text(json.dumps(PLAN_DOC | {"site": {"file": str(d / "good.yaml")}}))
    (d / "badplan.json").write_text(json.dumps({"plans": {}}))
    (d / "folder").mkdir(exist_ok=True)
    return {"good_site": str(d / "good.yaml"), "bad_site": str(d / "bad.yaml"),
            "broken_site": str(d / "broken.yaml"), "plan": str(d / "plan.json"),
            "bad_plan": str(d / "badplan.json"), "folder": str(d / "folder"),
            "missing": str(d / "missing.yaml"), "missing_json": str(d / "nope.json")}


FILES = _cli_files()
WORDS = st.sampled_from(["", "-1", "0", "nan", "inf", "1e308", "grid", "noisy-grid", "arc",
                         "optimized", "kml", "plan", "waypoints", "geojson", "shp",
                         "x" * 200, "--", "-", "--json", "\x7f", "é"])
FILE_ARGS = st.sampled_from(list(FILES.values()))
# argv cannot hold NUL (C strings), so the CLI is never given one.
ARG = st.one_of(WORDS, FILE_ARGS, st.text(st.characters(exclude_characters="\x00"), max_size=8))


@st.composite
def cli_args(draw):
    """Arguments of score / plan / export, each example with something wrong in it, so
    that no example runs a whole plan (the validate stage is what is fuzzed)."""
    cmd = draw(st.sampled_from(["score", "plan", "export"]))
    if cmd == "export":
        args = [cmd, draw(st.sampled_from([FILES["plan"], FILES["bad_plan"], FILES["missing_json"],
                                            FILES["folder"], FILES["good_site"]]))]
        fmt = st.sampled_from(["kml", "plan", "waypoints", "geojson"])
        out = st.sampled_from([str(WORK / "x.kml"), str(WORK / "folder"), "/nonexistent/x.kml"])
        options = {"--format": st.one_of(fmt, fmt, fmt, WORDS),
                   "-o": st.one_of(out, out, WORDS), "--plan-name": WORDS, "--site": FILE_ARGS}
    else:
        site = draw(st.sampled_from([FILES["bad_site"], FILES["broken_site"], FILES["missing"],
                                     FILES["folder"], FILES["plan"]]))
        args = [cmd, site]
        options = {"--plan": st.one_of(WORDS, FILE_ARGS), "--json": st.none()} \
            if cmd == "score" else {"--out": st.one_of(WORDS, st.just(str(WORK / "out"))),
                                    "--json": st.none()}
    required = {"export": ["--format", "-o"], "plan": ["--out"], "score": []}[cmd]
    names = [n for n in required if draw(st.sampled_from([True] * 9 + [False]))]
    for name in names + draw(st.lists(st.sampled_from(sorted(options)), max_size=3)):
        value = draw(options[name])
        args += [name] if value is None else [name, value]
    if draw(st.sampled_from([True, False, False, False])):  # a stray argument somewhere
        args.insert(draw(st.integers(1, len(args))), draw(ARG))
    return args


@FUZZ
@given(cli_args())
def test_any_cli_arguments_end_in_exit_0_or_2_without_traceback(args):
    from flyplan.cli import main
    result = CliRunner().invoke(main, args)
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        (args, repr(result.exception))
    assert result.exit_code in (0, 2), (args, result.exit_code, result.output)
    assert "Traceback" not in result.output
    if result.exit_code == 2:  # usage errors included: every error is one line
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("fly-plan: error: "), (args, lines)
