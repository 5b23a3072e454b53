"""A flight record written by another tool (issue 28, item 4): every reader of a
captures.jsonl takes what ``rescore`` takes, or says in one line which key is missing.

The record is the one a ground station that knows only AMSL writes: ``alt_rel_m`` null,
no roll, its own ``source``; the poses are a ring of convergent photos over a tiny site,
so that ``simulate --flight`` can rebuild it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime, timezone

import pytest
import yaml

from mission.logs.record import ALLOWED, RecordError, read_records
from mission.site import load_site
from tests.helpers import REPO, ring_views

T0 = datetime(2024, 5, 1, 10, 0, tzinfo=timezone.utc).timestamp()


def tiny_site(tmp_path):
    doc = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    doc["terrain"]["synthetic"]["size_m"] = 50
    doc["survey"]["agl_m"] = [15, 60]
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def foreign_records(bundle, n=6, **change) -> list[dict]:
    """A ring of photos as a ground station logs them: AMSL only, true azimuth."""
    ground = float(bundle.site.terrain.height_at(0.0, 0.0))
    v = ring_views(n, radius_m=12.0, height_m=ground + 28.0, elevation_deg=-65.0)
    lon, lat = bundle.frame.enu2lonlat(v[:, 0], v[:, 1])
    az = bundle.frame.grid2true_azimuth_deg(v[:, 3], v[:, 0], v[:, 1])
    recs = []
    for k in range(n):
        t = datetime.fromtimestamp(T0 + 4.0 * k, tz=timezone.utc)
        recs.append({"image_index": k, "time_utc": t.isoformat(), "lat_deg": float(lat[k]),
                     "lon_deg": float(lon[k]), "alt_amsl_m": float(v[k, 2]),
                     "alt_rel_m": None, "azimuth_deg": float(az[k] % 360.0),
                     "elevation_deg": float(v[k, 4]), "source": "ground station", **change})
    return recs


def write_flight(tmp_path, recs) -> object:
    flight = tmp_path / "flight"
    flight.mkdir(exist_ok=True)
    (flight / "captures.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return flight


def cli(*args):
    return subprocess.run([sys.executable, "-m", "flyplan", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)


@pytest.fixture
def site(tmp_path):
    path = tiny_site(tmp_path)
    return path, load_site(path)


def test_the_missing_altitude_is_derived_from_home(site, tmp_path):
    _, bundle = site
    recs = foreign_records(bundle)
    got = read_records(write_flight(tmp_path, recs) / "captures.jsonl", bundle.home_alt_amsl_m)
    for r, g in zip(recs, got):
        assert g["alt_rel_m"] == pytest.approx(r["alt_amsl_m"] - bundle.home_alt_amsl_m)
        assert g["roll_deg"] == 0.0 and g["source"] == "ground station"
    rel_only = [{**r, "alt_amsl_m": None, "alt_rel_m": 28.0} for r in recs]
    got = read_records(write_flight(tmp_path, rel_only) / "captures.jsonl",
                       bundle.home_alt_amsl_m)
    assert got[0]["alt_amsl_m"] == pytest.approx(28.0 + bundle.home_alt_amsl_m)


def test_flight_poses_of_a_foreign_record_carry_both_altitudes_into_the_tags(site, tmp_path):
    """Where simulate --flight died: the DJI RelativeAltitude tag of each photo."""
    from reconstruction.photos import flight_poses, photo_tags
    _, bundle = site
    flight = write_flight(tmp_path, foreign_records(bundle))
    poses = flight_poses(bundle, flight)
    rel = poses[0].alt_amsl_m - bundle.home_alt_amsl_m
    assert poses[0].alt_rel_m == pytest.approx(rel)
    assert poses[1].t_unix_s == pytest.approx(T0 + 4.0)
    _, xmp = photo_tags(poses[0], "cam", 8.8)
    assert f'drone-dji:RelativeAltitude="{rel:+.3f}"' in xmp.decode()


def test_rescore_and_simulate_take_a_record_without_alt_rel_m(site, tmp_path):
    path, bundle = site
    flight = write_flight(tmp_path, foreign_records(bundle))
    r = cli("rescore", flight / "captures.jsonl", "--site", path, "--json", "--out",
            tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["photos_taken"] == 6 and doc["executed"]["coverage"] > 0
    assert doc["poses"][0]["alt_rel_m"] == pytest.approx(
        doc["poses"][0]["alt_amsl_m"] - bundle.home_alt_amsl_m, abs=1e-3)
    out = tmp_path / "out"
    r = cli("simulate", path, "--out", out, "--flight", flight, "--fast", "--scale", "0.1",
            "--no-dense", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    m = json.loads((out / "sim" / "flight" / "metrics.json").read_text())
    assert m["registered_images"] == 6


BAD = {  # (change to the second record, the error's key part)
    "no_lat": ({"lat_deg": None}, "no lat_deg"),
    "no_azimuth": ({"azimuth_deg": None}, "no azimuth_deg"),
    "no_altitude": ({"alt_amsl_m": None}, "neither alt_amsl_m nor alt_rel_m"),
    "text_lat": ({"lat_deg": "40.1N"}, "lat_deg is '40.1N', not a number"),
    "bad_time": ({"time_utc": "yesterday"}, "time_utc is 'yesterday', not an ISO 8601 time"),
    "bad_index": ({"image_index": "2"}, "image_index is '2', not a whole number"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_record_missing_what_nothing_gives_is_refused_in_one_line(case, site, tmp_path):
    _, bundle = site
    change, why = BAD[case]
    recs = foreign_records(bundle, n=3)
    recs[1] = {k: v for k, v in {**recs[1], **change}.items() if v is not None}
    caps = write_flight(tmp_path, recs) / "captures.jsonl"
    with pytest.raises(RecordError) as got:
        read_records(caps, bundle.home_alt_amsl_m)
    assert str(got.value) == f"{caps}: line 2: {why} ({ALLOWED})"


def test_both_commands_refuse_the_same_record_with_the_same_line(site, tmp_path):
    path, bundle = site
    recs = foreign_records(bundle, n=3)
    del recs[2]["elevation_deg"]
    flight = write_flight(tmp_path, recs)
    caps = flight / "captures.jsonl"
    want = f"fly-plan: error: {caps}: line 3: no elevation_deg ({ALLOWED})\n"
    r = cli("rescore", caps, "--site", path, "--out", tmp_path / "rs")
    assert (r.returncode, r.stderr) == (2, want)
    r = cli("simulate", path, "--out", tmp_path / "out", "--flight", flight, "--fast")
    assert r.returncode == 2 and r.stderr.endswith(want) and "Traceback" not in r.stderr


def test_fly_plans_own_record_reads_as_it_is_written(site, tmp_path):
    """The recorder's own lines pass unchanged (its extra keys kept), both altitudes set."""
    from mission.flight.record import FlightRecord
    _, bundle = site
    rec = FlightRecord(tmp_path / "flight", bundle.frame, bundle.home_alt_amsl_m)
    written = [rec.capture(k, r["lat_deg"], r["lon_deg"], r["alt_amsl_m"], r["azimuth_deg"],
                           r["elevation_deg"], 1.5, "CAMERA_IMAGE_CAPTURED", T0 + k, k)
               for k, r in enumerate(foreign_records(bundle, n=3))]
    rec.close()
    got = read_records(tmp_path / "flight" / "captures.jsonl")
    assert got == written
