"""Bad site files, ROI files and plan files: one line naming file, key, value and what is
allowed, exit 2, no traceback, nothing written (issue 18's table, one test a row)."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from mission.config import load_site_config
from mission.errors import ConfigError, InputFileError
from mission.files.planfile import read_plans
from mission.site import load_site

# A small valid site (the demo's spillway, a 40 m x 34 m ROI, 2 m cells), as text so
# that a test can change one line of it, anchors and duplicate keys included.
SITE = (Path(__file__).parent / "data" / "small_site.yaml").read_text().split("\n", 1)[1]
RING = [[-111.6298338, 40.2674456], [-111.6293634, 40.2674481],
        [-111.6293662, 40.2677544], [-111.6298366, 40.2677519]]


def site_text(replace: dict[str, str] | None = None, append: str = "") -> str:
    """SITE with whole lines replaced (old line -> new text) and text appended."""
    text = SITE
    for old, new in (replace or {}).items():
        assert old in text, old
        text = text.replace(old, new)
    return text + append


def write_site(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "site.yaml"
    path.write_text(text)
    return path


def cli(*args: str):
    """Run ``fly-plan ARGS`` in-process; the result with separate stdout and stderr."""
    from flyplan.cli import main
    return CliRunner().invoke(main, list(args))


def assert_one_line(result, *needles: str):
    """Exit 2, one line on stderr holding every needle, no traceback."""
    assert result.exit_code == 2, (result.exit_code, result.output, result.exception)
    err = result.stderr.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in err, (needle, err)


def assert_site_refused(tmp_path: Path, text: str, *needles: str, file: str = "site.yaml"):
    """The site is refused by ``fly-plan plan``, in one line naming ``file``, with
    nothing written."""
    site = write_site(tmp_path, text)
    out = tmp_path / "out"
    assert_one_line(cli("plan", str(site), "--out", str(out)), file, *needles)
    assert not out.exists()


def test_valid_site_loads():
    """The base of every other test is itself valid."""
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        bundle = load_site(write_site(Path(d), SITE))
    assert bundle.config.survey.gsd_m == 0.01 and bundle.config.optimizer.population == 6


# --- site files -----------------------------------------------------------------------


def test_gsd_as_a_5000_digit_integer(tmp_path):
    text = site_text({"gsd_m: 0.01": "gsd_m: " + "9" * 5000})
    assert_site_refused(tmp_path, text, "survey.gsd_m = <an integer of 5000 digits>",
                        "must be a number in (0, 10]")


def test_gsd_1e308_blames_gsd_not_max_gsd(tmp_path):
    text = site_text({"gsd_m: 0.01": "gsd_m: 1e308"})
    assert_site_refused(tmp_path, text, "survey.gsd_m = 1e+308", "must be a number in (0, 10]")
    text = site_text({"gsd_m: 0.01": "gsd_m: 1.0e+308"})
    assert_site_refused(tmp_path, text, "survey.gsd_m = 1e+308")


def test_yaml_alias_bomb_inside_agl_is_refused_fast(tmp_path):
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]" for k in range(1, 9)]
    bomb = "\n".join("  " + line for line in lines)
    text = site_text({"  gsd_m: 0.01": f"  x_anchors:\n{bomb}\n  gsd_m: 0.01",
                      "  agl_m: [15, 80]": "  agl_m: [*a8, *a8]"})
    # The anchors live under an unknown key: the bounded walk must stop it first.
    t0 = time.perf_counter()
    assert_site_refused(tmp_path, text, "survey.agl_m: its aliases (*name) expand to more "
                        "than 200000 values")
    assert time.perf_counter() - t0 < 5.0


def test_duplicate_name_key(tmp_path):
    text = site_text(append="name: another\n")
    assert_site_refused(tmp_path, text, "duplicate key 'name' (first at line 1)",
                        "at line 17")


@pytest.mark.parametrize("line,new,needles", [
    ("  gsd_m: 0.01", "  gsd_m: 0.01\n  n_images: 1000000000000",
     ("survey.n_images = 1e+12", "GiB of memory", "1000000000000 images")),
    ("optimizer: {population: 6,", "optimizer: {population: 1000000000,",
     ("optimizer.population = 1e+09", "GiB of memory", "population 1000000000")),
    ("  planning_resolution_m: 2.0", "  planning_resolution_m: 1e-4",
     ("terrain.planning_resolution_m = 0.0001", "GiB of memory")),
])
def test_resource_limits_checked_before_allocation(tmp_path, line, new, needles):
    t0 = time.perf_counter()
    assert_site_refused(tmp_path, site_text({line: new}), *needles, "this machine's")
    assert time.perf_counter() - t0 < 10.0


def test_self_intersecting_roi(tmp_path):
    bowtie = [RING[0], RING[2], RING[1], RING[3]]
    text = site_text({"    - [-111.6293634, 40.2674481]\n    - [-111.6293662, 40.2677544]":
                      "    - [-111.6293662, 40.2677544]\n    - [-111.6293634, 40.2674481]"})
    assert_site_refused(tmp_path, text, "roi.polygon_lonlat_deg", "edges 0-1 and 2-3 cross",
                        "must be simple")
    with pytest.raises(ConfigError, match="cross"):
        from mission.config import check_lonlat_polygon
        check_lonlat_polygon(bowtie, "roi")


def test_roi_smaller_than_one_cell(tmp_path):
    tiny = [[-111.6296, 40.26760], [-111.629599, 40.26760], [-111.629599, 40.267601]]
    poly = "\n".join(f"    - [{lon}, {lat}]" for lon, lat in tiny)
    text = SITE.split("roi:")[0] + "roi:\n  polygon_lonlat_deg:\n" + poly + "\n" + \
        "camera:" + SITE.split("camera:")[1]
    assert_site_refused(tmp_path, text, "roi.polygon_lonlat_deg: the ROI covers",
                        "less than 4 planning cells of 2 m")


@pytest.mark.parametrize("ring,needle", [
    ([RING[0], RING[1], RING[0]], "needs at least 3 distinct vertices"),
    ([RING[0], RING[1], [(RING[0][0] + RING[1][0]) / 2, (RING[0][1] + RING[1][1]) / 2]],
     "collinear"),
])
def test_degenerate_polygons(tmp_path, ring, needle):
    poly = "\n".join(f"    - [{lon}, {lat}]" for lon, lat in ring)
    text = SITE.split("roi:")[0] + "roi:\n  polygon_lonlat_deg:\n" + poly + "\n" + \
        "camera:" + SITE.split("camera:")[1]
    assert_site_refused(tmp_path, text, needle)


# --- ROI files ------------------------------------------------------------------------


def roi_site(tmp_path: Path, name: str, content: str) -> str:
    (tmp_path / name).write_text(content)
    text = SITE.split("roi:")[0] + f"roi:\n  file: {name}\n" + "camera:" + \
        SITE.split("camera:")[1]
    return text


def test_kml_with_abc_def_coordinates(tmp_path):
    kml = ('<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon><outerBoundaryIs>'
           '<LinearRing><coordinates>abc,def 1,2 3,4</coordinates></LinearRing>'
           '</outerBoundaryIs></Polygon></Placemark></kml>')
    text = roi_site(tmp_path, "roi.kml", kml)
    assert_site_refused(tmp_path, text, "roi.kml: Polygon coordinates: 'abc,def'",
                        "is not lon,lat[,alt]", file="roi.kml")


@pytest.mark.parametrize("geometry,needle", [
    ({"type": "Polygon", "coordinates": []}, "Polygon coordinates = []"),
    ({"type": "Polygon"}, "Polygon coordinates = None"),
    ({"type": "MultiPolygon", "coordinates": [[]]}, "MultiPolygon coordinates = [[]]"),
    ({"type": "Polygon", "coordinates": [[[1, 2], [3, "x"], [5, 6]]]},
     "Polygon coordinates[1] = [3, 'x']"),
])
def test_geojson_without_usable_coordinates(tmp_path, geometry, needle):
    doc = {"type": "FeatureCollection", "features": [{"type": "Feature", "geometry": geometry}]}
    text = roi_site(tmp_path, "roi.geojson", json.dumps(doc))
    assert_site_refused(tmp_path, text, needle, file="roi.geojson")


# --- plan files -----------------------------------------------------------------------


def plan_doc(**image) -> dict:
    im = {"east_m": 0.0, "north_m": 0.0, "up_m": 1500.0, "azimuth_deg": 0.0,
          "elevation_deg": -90.0}
    im.update(image)
    return {"plans": {"mine": {"images": [im]}}}


@pytest.mark.parametrize("doc,needle", [
    (plan_doc(elevation_deg=45.0), "plans.mine: images[0].elevation_deg = 45.0: must be a "
                                   "number in [-90, 0]"),
    (plan_doc(azimuth_deg=1e300), "images[0].azimuth_deg = 1e+300: must be a number in "
                                  "[-360, 360]"),
    (plan_doc(east_m="x"), "images[0].east_m = 'x'"),
    (plan_doc(up_m=True), "images[0].up_m = True"),
    ({"plans": {}}, "plans = {}: must name at least one plan"),
])
def test_bad_plan_files(tmp_path, doc, needle):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match=r"plan\.json"):
        read_plans(plan)
    site = write_site(tmp_path, SITE)
    assert_one_line(cli("score", str(site), "--plan", str(plan)), "plan.json", needle)
    out = tmp_path / "x.kml"
    assert_one_line(cli("export", str(plan), "--format", "kml", "-o", str(out), "--site",
                        str(site), "--plan-name", "mine"), "plan.json", needle)
    assert not out.exists()


def test_plan_file_with_a_5000_digit_number(tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text('{"images": [{"east_m": ' + "9" * 5000 + "}]}")
    with pytest.raises(ConfigError, match="not a readable JSON plan file"):
        read_plans(plan)


def test_export_of_a_missing_plan_file(tmp_path):
    with pytest.raises(InputFileError, match="plan file not found"):
        from mission.files.exports import export_plan_file
        export_plan_file(tmp_path / "nope.json", "kml", tmp_path / "x.kml")
    r = cli("export", str(tmp_path / "nope.json"), "--format", "kml", "-o",
            str(tmp_path / "x.kml"))
    assert_one_line(r, "nope.json: plan file not found")


def test_export_into_a_missing_folder(tmp_path):
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(plan_doc()))
    site = write_site(tmp_path, SITE)
    r = cli("export", str(plan), "--format", "kml", "-o", str(tmp_path / "none" / "x.kml"),
            "--site", str(site), "--plan-name", "mine")
    assert_one_line(r, str(tmp_path / "none"), "folder")


def test_loader_errors_are_the_mission_roots():
    """ConfigError is a ValueError, InputFileError an OSError (callers may catch either)."""
    assert issubclass(ConfigError, ValueError) and issubclass(InputFileError, OSError)
    with pytest.raises(InputFileError):
        load_site_config("/nonexistent/site.yaml")
