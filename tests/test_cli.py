"""The fly-plan CLI: score output and the one-line errors for bad input."""

import json

import pytest
import yaml

from tests.helpers import CASE1, fly_plan, small_site


run = fly_plan


def test_score_json_has_table4_keys(tmp_path):
    r = run("score", str(small_site(tmp_path)), "--json")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert set(doc["plans"]) == {"grid", "noisy_grid", "arc", "double_grid", "five_way"}
    for p in doc["plans"].values():
        assert set(p) == {"n_images", "coverage", "functional_coverage", "fitness"}
        assert 0 <= p["functional_coverage"] <= p["coverage"] <= 1
        assert p["fitness"] == pytest.approx(p["coverage"] + p["functional_coverage"])
    assert len({p["n_images"] for p in doc["plans"].values()}) == 1  # equal budgets


def test_score_table_and_plan_file(tmp_path):
    plan = tmp_path / "mine.json"
    plan.write_text(json.dumps({"images": [
        {"east_m": 0, "north_m": 0, "up_m": 1500, "azimuth_deg": 0, "elevation_deg": -90}]}))
    r = run("score", str(small_site(tmp_path)), "--plan", "grid", "--plan", str(plan))
    assert r.returncode == 0, r.stderr
    assert "grid" in r.stdout and "mine" in r.stdout and "reconstructable" in r.stdout


BAD = [
    ({"survey.front_overlap": 1.0}, "survey.front_overlap = 1.0"),
    ({"survey.gsd_m": 0}, "survey.gsd_m = 0"),
    ({"survey.gsd": 0.01}, "unknown key 'survey.gsd'"),
    ({"camera.preset": None, "camera.focal_length_mm": -5, "camera.sensor_width_mm": 6.17,
      "camera.image_width_px": 4608, "camera.image_height_px": 3456},
     "camera.focal_length_mm = -5"),
    ({"camera.preset": "hasselblad"}, "camera.preset = 'hasselblad'"),
    ({"survey.n_images": "many"}, "survey.n_images = 'many'"),
    ({"survey.agl_m": [50, 10]}, "survey.agl_m"),
    ({"terrain.synthetic.kind": "volcano"}, "terrain.synthetic.kind = 'volcano'"),
    ({"roi.polygon_lonlat_deg": [[1, 2], [3, 4]]}, "roi.polygon_lonlat_deg"),
    ({"roi.polygon_lonlat_deg": [[-111.0, 95.0], [-111.0, 40.0], [-110.9, 40.0]]},
     "roi.polygon_lonlat_deg[0]"),
    ({"terrain.crs": "EPSG:nope"}, "terrain.crs = 'EPSG:nope'"),
    ({"optimizer.population": 2.5}, "optimizer.population = 2.5"),
    ({"bogus": 1}, "unknown key 'bogus'"),
]


@pytest.mark.parametrize("changes,needle", BAD)
def test_bad_site_values_give_one_line(tmp_path, changes, needle):
    r = run("score", str(small_site(tmp_path, **changes)))
    assert r.returncode == 2
    assert needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert "site.yaml" in r.stderr


def test_malformed_yaml_and_missing_files(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nterrain: [unclosed\n")
    for args, needle in [(("score", str(bad)), "malformed YAML at line"),
                         (("score", str(tmp_path / "none.yaml")), "site file not found")]:
        r = run(*args)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr


def test_dem_errors(tmp_path):
    from tests.helpers import shared
    asc = shared("dem", "landlab_small", "kootenai_side_channel_1m.asc")
    site = small_site(tmp_path, **{"terrain.synthetic": None, "terrain.dem": str(asc)})
    r = run("score", str(site))
    assert r.returncode == 2 and "has no CRS" in r.stderr and "Traceback" not in r.stderr
    site = small_site(tmp_path, **{"terrain.synthetic": None, "terrain.dem": str(asc),
                                   "terrain.crs": "EPSG:26911"})
    r = run("score", str(site))  # the ROI is in Utah, the DEM in Idaho
    assert r.returncode == 2 and "outside the DEM" in r.stderr
    site = small_site(tmp_path, **{"terrain.synthetic": None, "terrain.dem": "nope.tif"})
    r = run("score", str(site))
    assert r.returncode == 2 and "terrain.dem = 'nope.tif'" in r.stderr


def test_roi_from_geojson_and_kml(tmp_path):
    doc = yaml.safe_load(CASE1.read_text())
    ring = doc["roi"]["polygon_lonlat_deg"]
    (tmp_path / "roi.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Polygon", "coordinates": [ring + ring[:1]]}}]}))
    coords = " ".join(f"{lon},{lat},0" for lon, lat in ring + ring[:1])
    (tmp_path / "roi.kml").write_text(
        '<kml xmlns="http://www.opengis.net/kml/2.2"><Placemark><Polygon><outerBoundaryIs>'
        f'<LinearRing><coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs>'
        '</Polygon></Placemark></kml>')
    results = []
    for name in ("roi.geojson", "roi.kml"):
        site = small_site(tmp_path, **{"roi.polygon_lonlat_deg": None, "roi.file": name})
        r = run("score", str(site), "--plan", "grid", "--json")
        assert r.returncode == 0, r.stderr
        results.append(json.loads(r.stdout)["plans"]["grid"])
    assert results[0] == results[1]
