"""After the flight: poses from real logs and photos, re-scoring, and the re-fly of gaps."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mission.frames import angle_between_deg
import yaml

from mission.logs import (NoPoseError, camera_attitude_deg, gps_to_unix_s, read_log,
                           read_source)
from tests.helpers import REPO, shared, small_demo

DJI = ("photos", "tuniu_dji")
CUAV = ("logs", "cuav_tlog")


def cli(*args, cwd=REPO):
    return subprocess.run([sys.executable, "-m", "flyplan", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)


# --- real photos and logs ---------------------------------------------------------------
def test_dji_photos_give_their_exif_and_xmp_pose():
    folder = shared(*DJI)
    log = read_source(folder / "images")
    assert log.kind == "photos" and len(log.poses) == 4
    truth = {}
    with open(folder / "io" / "odm_lla_rpy.csv") as f:
        for row in csv.DictReader(f, delimiter=" "):
            truth[row["filename"]] = row
    for p in log.poses:
        t = truth[p.name]
        assert p.lat_deg == pytest.approx(float(t["latitude"]), abs=2e-7)
        assert p.lon_deg == pytest.approx(float(t["longitude"]), abs=2e-7)
        assert p.alt_amsl_m == pytest.approx(float(t["altitude"]), abs=0.01)
        assert (p.azimuth_deg - float(t["yaw"]) + 180) % 360 - 180 == pytest.approx(0, abs=0.01)
        # orthority's pitch is 0 at nadir; the gimbal's (and ours) is -90 at nadir
        assert p.elevation_deg == pytest.approx(float(t["pitch"]) - 90.0, abs=0.01)
        assert p.alt_rel_m == pytest.approx(100.0, abs=0.2)
        assert "gimbal" in p.source


def test_dji_photo_tags_hold_the_flight_angles():
    from mission.logs import read_photo_tags
    tags = read_photo_tags(shared(*DJI) / "images" / "100_0005_0018.tif")
    x = tags["xmp"]
    assert (float(x["FlightRollDegree"]), float(x["FlightPitchDegree"]),
            float(x["FlightYawDegree"])) == (2.30, 0.0, 92.80)
    assert float(x["RelativeAltitude"]) == 99.96 and tags["size_px"] == (1368, 912)
    assert tags["exif"]["DateTimeOriginal"] == "2019:04:11 11:01:21"


def test_dji_xmp_read_independently_with_gdal():
    """The XMP fields we parse equal what GDAL reports of the same packet."""
    import re
    import warnings

    import rasterio
    img = shared(*DJI) / "images" / "100_0005_0018.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(img) as ds:
            xmp = ds.tags(ns="xml:XMP")["xml:XMP"]
    gimbal_yaw = float(re.search(r'GimbalYawDegree="([^"]+)"', xmp).group(1))
    pose = read_source(img).poses[0]
    assert pose.azimuth_deg == pytest.approx(gimbal_yaw % 360)


def test_cuav_frames_matched_to_their_tlog_reproduce_upstream_positions():
    folder = shared(*CUAV)
    log = read_source(folder / "flight.tlog", photos=folder / "images")
    by_name = {p.name: p for p in log.poses}
    # cuav's own test (upstream_test_mav_position.py): the geotagged positions of two frames
    expected = {"exif2016111223464876Z.png": (-35.36233013408103, 149.16527170571393,
                                              1478994408.76),
                "exif2016111223465337Z.png": (-35.362217222827866, 149.16496808821856,
                                              1478994413.37)}
    for name, (lat, lon, t) in expected.items():
        p = by_name[name]
        assert p.t_unix_s == pytest.approx(t, abs=1e-6)
        north = (p.lat_deg - lat) * 111_000
        east = (p.lon_deg - lon) * 111_000 * math.cos(math.radians(lat))
        assert math.hypot(north, east) < 0.5
    # the three raw frames have no tags of their own: their pose comes from the log alone
    assert {"raw2016111223465120Z.png", "raw2016111223465160Z.png",
            "raw2016111223465213Z.png"} <= set(by_name)
    # the 2018 frames are not in this 2016 log, and say so
    assert sum("outside the log" in n for n in log.notes) == 2


@pytest.mark.parametrize("name", ["sample.ulg", "sample_log_small.ulg",
                                  "sample_logging_tagged_and_default_params.ulg",
                                  "sample_px4_events.ulg"])
def test_every_px4_ulog_reads_and_says_no_capture_events(name):
    log = read_log(shared("logs", "px4_ulog", name))
    assert log.poses == () and "no capture events" in log.notes
    if name != "sample.ulg":  # sample.ulg has local position only, no reference
        assert log.track is not None and len(log.track) > 10
        mid = log.track.pose_at(sum(log.track.span_s) / 2, "track")
        assert mid is None or -90 <= mid.lat_deg <= 90


def test_ardupilot_tlogs_read_with_their_track():
    for parts in (("logs", "ardupilot_sitl", "arduplane_quadplane_SITL_vtol.tlog"),
                  CUAV + ("flight.tlog",)):
        log = read_log(shared(*parts))
        assert log.poses == () and "no capture events" in log.notes
        assert len(log.track) > 500
        assert np.all(np.diff(log.track.t_unix_s) >= 0)


def test_a_log_without_poses_is_one_clear_error(tmp_path):
    site = small_demo(tmp_path)
    r = cli("rescore", shared("logs", "px4_ulog", "sample.ulg"), "--site", site,
            "--out", tmp_path / "rs")
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "no usable camera pose" in r.stderr
    assert "no capture events" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "rs").exists()


def test_rescore_dji_photos_on_the_real_dsm(tmp_path):
    """The four photos scored on the river-bank DSM they were taken over."""
    dsm = shared("dem", "tuniu_river_0p8m", "dsm.tif")
    lat0, lon0 = 24.68003, 120.95155
    d_lat, d_lon = 0.0007, 0.0008
    site = tmp_path / "tuniu.yaml"
    site.write_text(yaml.safe_dump({
        "name": "tuniu", "terrain": {"dem": str(dsm), "planning_resolution_m": 2.0},
        "roi": {"polygon_lonlat_deg": [[lon0 - d_lon, lat0 - d_lat], [lon0 + d_lon, lat0 - d_lat],
                                       [lon0 + d_lon, lat0 + d_lat], [lon0 - d_lon, lat0 + d_lat]]},
        "camera": {"preset": "dji_phantom4_pro"},
        "survey": {"gsd_m": 0.03, "max_gsd_m": 0.06, "agl_m": [60, 120]}}))
    r = cli("rescore", shared(*DJI) / "images", "--site", site, "--json", "--out",
            tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["photos_taken"] == 4 and len(doc["poses"]) == 4
    assert {"time_utc", "lat_deg", "lon_deg", "alt_amsl_m", "azimuth_deg", "elevation_deg",
            "roll_deg", "source"} <= set(doc["poses"][0])
    assert 0.05 < doc["executed"]["coverage"] < 1.0  # four oblique photos see part of it
    assert (tmp_path / "rs" / "coverage.png").read_bytes()[:4] == b"\x89PNG"


# --- conversions ------------------------------------------------------------------------
def test_gps_week_time_to_utc():
    # 2016-11-12 23:46:48.76 UTC = GPS week 1922, 604 026 760 ms of week (18 leap seconds)
    assert gps_to_unix_s(1922, 604026760) == pytest.approx(1478994408.76, abs=1e-3)


def test_camera_attitude_of_gimbal_and_fixed_camera():
    assert camera_attitude_deg(0, 0, 90, -45, 10) == (100.0, -45, 0.0)
    assert camera_attitude_deg(0, 0, 90, -45, 10, gimbal_yaw_earth=True) == (10.0, -45, 0.0)
    az, el, _ = camera_attitude_deg(5.0, 0.0, 270.0)  # fixed nadir camera, 5 deg bank
    assert az == 270.0 and el == pytest.approx(-85.0)


# --- logs written by the built-in SITL flights ------------------------------------------
@pytest.fixture(scope="module", params=["px4", "ardupilot"])
def flown(request, tmp_path_factory):
    from flyplan.actions.fly import run_flight
    tmp = tmp_path_factory.mktemp(request.param)
    site = small_demo(tmp, vehicle={"autopilot": request.param})
    out = tmp / "out"
    result = run_flight(str(site), str(out), speedup=40.0, rerun_mode="off")
    records = [json.loads(x) for x in (out / "flight" / "captures.jsonl").read_text()
               .splitlines()]
    return request.param, site, out, result, records


@pytest.mark.slow  # flies the built-in SITL (module fixture)
def test_sitl_logs_give_back_the_flight_records_captures(flown):
    autopilot, _, out, _, records = flown
    onboard = out / "flight" / ("onboard.ulg" if autopilot == "px4" else "onboard.bin")
    assert records
    for path in (out / "flight" / "mavlink.tlog", onboard):
        log = read_log(path)
        assert len(log.poses) == len(records), path
        for rec, p in zip(records, log.poses):
            assert p.name == f"image {rec['image_index']}"
            assert p.lat_deg == pytest.approx(rec["lat_deg"], abs=2e-7)
            assert p.lon_deg == pytest.approx(rec["lon_deg"], abs=2e-7)
            assert p.alt_amsl_m == pytest.approx(rec["alt_amsl_m"], abs=0.02)
            # the direction, not the azimuth: near nadir a servo camera's azimuth turns
            # with the DataFlash CAM's 0.01 deg attitude steps
            assert angle_between_deg(p.azimuth_deg, p.elevation_deg, rec["azimuth_deg"],
                                     rec["elevation_deg"]) == pytest.approx(0, abs=0.02)
            assert p.elevation_deg == pytest.approx(rec["elevation_deg"], abs=0.02)
        assert log.track is not None and len(log.track) > 20


@pytest.mark.slow  # flies the built-in SITL (module fixture)
def test_rescore_cli_on_each_sitl_source_agrees(flown, tmp_path):
    autopilot, site, out, result, _ = flown
    onboard = out / "flight" / ("onboard.ulg" if autopilot == "px4" else "onboard.bin")
    for src in (out / "flight" / "captures.jsonl", out / "flight" / "mavlink.tlog", onboard):
        r = cli("rescore", src, "--site", site, "--plan", out / "plan.json", "--json",
                "--out", tmp_path / src.stem)
        assert r.returncode == 0, r.stderr
        doc = json.loads(r.stdout)
        assert doc["photos_taken"] == result["photos_taken"]
        assert doc["executed"]["functional_coverage"] == pytest.approx(
            result["executed"]["functional_coverage"], abs=0.01)
        assert doc["pose_errors"]["matched"] == result["photos_taken"]
        assert doc["pose_errors"]["position_m"]["median"] < 3.0
        assert (tmp_path / src.stem / "rescore.json").is_file()


@pytest.mark.slow  # flies the built-in SITL (module fixture)
@pytest.mark.parametrize("flown", ["px4"], indirect=True)
def test_refly_restores_a_deliberately_incomplete_flight(flown, tmp_path):
    autopilot, site, out, result, records = flown
    partial = tmp_path / "captures.jsonl"
    partial.write_text("".join(json.dumps(r) + "\n" for k, r in enumerate(records) if k % 3 != 1))
    r = cli("refly", site, "--executed", partial, "--plan", out / "plan.json", "--out",
            tmp_path / "refly", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["executed"]["functional_coverage"] < rep["planned"]["functional_coverage"]
    # The re-fly restores the plan (within a point: the memetic optimiser's plan is hard
    # to beat with the same number of photos placed around the ones already taken).
    assert rep["combined"]["functional_coverage"] >= rep["planned"]["functional_coverage"] - 0.01
    assert rep["combined"]["functional_coverage"] > rep["executed"]["functional_coverage"] + 0.05
    assert rep["refly"]["mission"]["refused"] is None
    doc = json.loads((tmp_path / "refly" / "plan.json").read_text())
    assert len(doc["plans"]["refly"]["images"]) == rep["refly"]["n_images"] > 0
    assert (tmp_path / "refly" / "mission.plan").is_file()


def test_no_pose_error_is_a_value_error():
    assert issubclass(NoPoseError, ValueError)


@pytest.mark.slow  # flies the built-in SITL (module fixture)
def test_a_partial_log_yields_what_it_has(flown, tmp_path):
    """A log cut mid-flight (a crash, a full card): the captures before the cut."""
    autopilot, _, out, _, records = flown
    onboard = out / "flight" / ("onboard.ulg" if autopilot == "px4" else "onboard.bin")
    for path in (out / "flight" / "mavlink.tlog", onboard):
        data = path.read_bytes()
        cut = tmp_path / f"cut{path.suffix}"
        cut.write_bytes(data[:int(len(data) * 0.55)])
        log = read_log(cut)
        assert 0 < len(log.poses) < len(records), path
        assert [p.name for p in log.poses] == [f"image {r['image_index']}"
                                               for r in records[:len(log.poses)]]


def test_a_file_that_is_not_a_dataflash_log_is_one_line(tmp_path):
    bad = tmp_path / "flight.bin"
    bad.write_bytes(shared(*CUAV, "flight.tlog").read_bytes()[:5000])
    r = cli("rescore", bad, "--site", small_demo(tmp_path), "--out", tmp_path / "rs")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.count("\n") == 1 and "not an ArduPilot DataFlash log" in r.stderr


@pytest.mark.parametrize("autopilot,suffix", [("px4", ".ulg"), ("ardupilot", ".bin")])
def test_onboard_log_keeps_the_shutters_gimbal_when_telemetry_shares_its_instant(
        autopilot, suffix, tmp_path):
    from sitl.onboard_log import OnboardLog
    log = OnboardLog(tmp_path / f"o{suffix}", autopilot)
    t0 = 1.7e9
    for k in range(20):
        t = 0.1 * k
        if k == 10:  # a photo, then the telemetry sample of the same simulation step
            log.capture(t, t0 + t, 0, 47.0, 8.0, 500.0, 20.0, (0.0, 0.0, 30.0), 123.4, -44.4)
        log.state(t, t0 + t, 47.0, 8.0, 500.0, 20.0, 0.0, 0.0, 30.0, -45.0, 0.0, False)
    log.close()
    pose = read_log(tmp_path / f"o{suffix}").poses[0]
    assert pose.azimuth_deg == pytest.approx(123.4, abs=0.01)
    assert pose.elevation_deg == pytest.approx(-44.4, abs=0.01)


@pytest.mark.parametrize("yaw", [0.0, 30.0, 123.4, 250.0])
def test_euler_angles_of_a_nadir_camera_keep_its_yaw(yaw):
    """At exactly -90 deg pitch the quaternion's yaw and roll are one angle: it goes to yaw."""
    from mission.flight.record import quaternion_to_euler_deg
    from sitl.onboard_log import quaternion_ned
    roll, pitch, got = quaternion_to_euler_deg(np.float32(quaternion_ned(0.0, -90.0, yaw)))
    assert (roll, pitch) == (0.0, -90.0)
    assert (got - yaw + 180) % 360 - 180 == pytest.approx(0, abs=1e-3)
