"""fly-plan plan: the plans, reports, maps, GeoTIFF; nothing written on bad input."""

import json
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import REPO
from tests.helpers import small_site


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("plan")
    site = small_site(tmp, **{"optimizer.population": 10, "optimizer.max_generations": 6,
                                "optimizer.tsp_time_limit_s": 5})
    out = tmp / "out"
    r = subprocess.run([sys.executable, "-m", "flyplan", "plan", str(site), "--out", str(out),
                        "--json"], capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def test_report_json(planned):
    out, report = planned
    assert report == json.loads((out / "report.json").read_text())
    assert set(report["plans"]) == {"grid", "noisy_grid", "arc", "double_grid", "five_way",
                                    "optimized"}
    n = {p["n_images"] for p in report["plans"].values()}
    assert len(n) == 1 or report["optimizer"]["images_dropped"] > 0
    for p in report["plans"].values():
        assert 0 <= p["functional_coverage"] <= p["coverage"] <= 1
        assert p["tour_length_m"] > 0 and 0 <= p["tour_gap"] < 0.2
    opt = report["optimizer"]
    assert opt["generations"] >= 1 and isinstance(opt["converged"], bool) and opt["seconds"] > 0
    rob = report["robustness"]
    assert [r["noise_m"] for r in rob] == [0, 1, 2, 3, 4, 5]
    assert all(r["p5"] <= r["functional_coverage_mean"] <= r["p95"] for r in rob)
    assert rob[0]["functional_coverage_mean"] == pytest.approx(
        report["plans"]["optimized"]["functional_coverage"])


def test_plan_json_round_trips_and_rescores(planned, tmp_path):
    out, report = planned
    doc = json.loads((out / "plan.json").read_text())
    img = doc["plans"]["grid"]["images"][0]
    assert {"east_m", "north_m", "up_m", "lat_deg", "lon_deg", "alt_amsl_m", "azimuth_deg",
            "elevation_deg"} <= set(img)
    site = small_site(tmp_path)
    r = subprocess.run([sys.executable, "-m", "flyplan", "score", str(site), "--plan",
                        str(out / "plan.json"), "--json"], capture_output=True, text=True,
                       cwd=REPO)
    assert r.returncode == 0, r.stderr
    scored = json.loads(r.stdout)["plans"]
    for name in ("grid", "optimized"):
        assert scored[name]["functional_coverage"] == pytest.approx(
            report["plans"][name]["functional_coverage"], abs=1e-9)


def test_maps_and_terrain(planned):
    out, _ = planned
    for png in ("coverage.png", "robustness.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import rasterio
    with rasterio.open(out / "terrain.tif") as ds:
        assert ds.crs is not None and ds.crs.is_projected
        h = ds.read(1)
        assert np.isfinite(h).all() and h.shape[0] > 10
    md = (out / "report.md").read_text()
    assert "Percent reconstructable" in md and "Optimized" in md
    st = json.loads((out / "report.json").read_text())["optimizer"]["starts"]
    k = st["chosen"]
    assert f"Optimiser: best of {st['count']} runs (start {k}, seed {st['seeds'][k]}" in md


def test_bad_site_writes_nothing(tmp_path):
    site = small_site(tmp_path, **{"survey.side_overlap": 1.5})
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "flyplan", "plan", str(site), "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "survey.side_overlap = 1.5" in r.stderr
    assert not out.exists()
