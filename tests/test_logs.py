"""The log and photo readers on the layouts people really bring home (issue 15).

Every file here is written by tests/log_writers.py from the formats as PX4, ArduPilot and
the camera vendors define them; none is copied from a flight.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mission.logs import read_log, read_source
from tests import log_writers as lw
from tests.helpers import REPO, small_demo

LAT0, LON0, GROUND_M = 40.2676, -111.6296, 1460.0
T0 = 1.7e9  # UTC seconds of boot in the written logs


def cli(*args):
    return subprocess.run([sys.executable, "-m", "flyplan", *map(str, args)],
                          capture_output=True, text=True, cwd=REPO)


def wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


# --- photos -----------------------------------------------------------------------------
def photo_folder(tmp_path, n=3, **kw):
    folder = tmp_path / "photos"
    folder.mkdir(exist_ok=True)
    for k in range(n):
        lw.write_jpeg(folder / f"IMG_{k:04d}.jpg", LAT0 + 1e-5 * k, LON0, GROUND_M + 30.0,
                      offset="+00:00", **kw)
    return folder


def test_photo_with_position_but_no_altitude_is_skipped_by_name(tmp_path):
    folder = photo_folder(tmp_path)
    lw.write_jpeg(folder / "NOALT.jpg", LAT0, LON0 + 1e-5, None, offset="+00:00")
    r = cli("rescore", folder, "--site", small_demo(tmp_path), "--json", "--out",
            tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["photos_taken"] == 3
    assert any("NOALT.jpg" in n and "altitude" in n for n in doc["source"]["notes"])
    assert "NOALT.jpg" in r.stderr and "Traceback" not in r.stderr


def test_captures_without_any_altitude_are_one_clear_error(tmp_path):
    from mission.errors import MissionError
    from mission.rescore import captures_to_views
    from mission.site import load_site
    bundle = load_site(small_demo(tmp_path))
    rec = {"lat_deg": LAT0, "lon_deg": LON0, "alt_amsl_m": None, "alt_rel_m": None,
           "azimuth_deg": 0.0, "elevation_deg": -90.0, "name": "IMG_7.jpg"}
    with pytest.raises(MissionError, match="IMG_7.jpg.*altitude"):
        captures_to_views([rec], bundle)


def test_one_truncated_jpeg_does_not_sink_the_folder(tmp_path):
    folder = photo_folder(tmp_path, n=4)
    data = (folder / "IMG_0003.jpg").read_bytes()
    (folder / "IMG_0003.jpg").write_bytes(data[:len(data) // 2])
    (folder / "EMPTY.jpg").write_bytes(b"")
    r = cli("rescore", folder, "--site", small_demo(tmp_path), "--json", "--out",
            tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["photos_taken"] == 3
    assert "IMG_0003.jpg" in r.stderr and "EMPTY.jpg" in r.stderr
    notes = " ".join(doc["source"]["notes"])
    assert "IMG_0003.jpg" in notes and "EMPTY.jpg" in notes
    assert "5 photos read, 2 skipped" in r.stderr


def test_a_folder_of_only_broken_photos_is_exit_2(tmp_path):
    folder = tmp_path / "bad"
    folder.mkdir()
    (folder / "A.jpg").write_bytes(b"\xff\xd8\xff\xe1garbage")
    (folder / "B.jpg").write_bytes(b"")
    r = cli("rescore", folder, "--site", small_demo(tmp_path), "--out", tmp_path / "rs")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "A.jpg" in r.stderr and "B.jpg" in r.stderr
    assert not (tmp_path / "rs").exists()


def test_folder_summary_counts_attitude_from_tags_and_assumed_nadir(tmp_path):
    folder = photo_folder(tmp_path, n=2)  # no attitude tags: nadir assumed
    lw.write_jpeg(folder / "DJI.jpg", LAT0, LON0, GROUND_M + 30, offset="+00:00",
                  xmp='drone-dji:GimbalPitchDegree="-45.0" drone-dji:GimbalYawDegree="10.0"')
    r = cli("rescore", folder, "--site", small_demo(tmp_path), "--json", "--out",
            tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    assert "3 photos read, 0 skipped, 1 with attitude from tags, 2 assumed nadir" in r.stderr
    doc = json.loads(r.stdout)
    notes = doc["source"]["notes"]
    assert any("IMG_0000.jpg" in n and "nadir assumed" in n for n in notes)


# Vendor XMP as each documents it: Pix4D's Camera namespace (senseFly, MicaSense; pitch 0 =
# nadir), Parrot's drone-parrot (pitch -90 = nadir), Skydio's CameraOrientationNED.
VENDORS = {
    "sensefly": ('Camera:Yaw="123.5" Camera:Pitch="30.3" Camera:Roll="1.0"', "senseFly",
                 123.5, -59.7),
    "micasense": ('<Camera:Yaw>200.0</Camera:Yaw><Camera:Pitch>10.0</Camera:Pitch>'
                  '<Camera:Roll>0.5</Camera:Roll>', "MicaSense", 200.0, -80.0),
    "parrot": ('drone-parrot:CameraPitchDegree="-59.7" drone-parrot:CameraYawDegree="-20.0" '
               'drone-parrot:CameraRollDegree="0.0"', "Parrot", 340.0, -59.7),
    "skydio": ('<drone-skydio:CameraOrientationNED rdf:parseType="Resource">'
               '<drone-skydio:Pitch>-59.7</drone-skydio:Pitch>'
               '<drone-skydio:Roll>0.2</drone-skydio:Roll>'
               '<drone-skydio:Yaw>75.25</drone-skydio:Yaw></drone-skydio:CameraOrientationNED>'
               '<drone-skydio:FlightOrientationNED rdf:parseType="Resource">'
               '<drone-skydio:Pitch>-3.0</drone-skydio:Pitch>'
               '<drone-skydio:Roll>1.0</drone-skydio:Roll>'
               '<drone-skydio:Yaw>70.0</drone-skydio:Yaw></drone-skydio:FlightOrientationNED>',
               "Skydio", 75.25, -59.7),
}


@pytest.mark.parametrize("vendor", sorted(VENDORS))
def test_vendor_xmp_camera_attitude(vendor, tmp_path):
    xmp, make, az, el = VENDORS[vendor]
    img = lw.write_jpeg(tmp_path / f"{vendor}.jpg", LAT0, LON0, GROUND_M + 30.0,
                        offset="+00:00", xmp=xmp, make=make)
    pose = read_source(img).poses[0]
    assert wrap(pose.azimuth_deg - az) == pytest.approx(0, abs=1e-6)
    assert pose.elevation_deg == pytest.approx(el, abs=1e-6)
    assert "nadir assumed" not in pose.source


def test_micasense_dls_attitude_is_a_body_fixed_camera(tmp_path):
    xmp = 'DLS:Yaw="1.5707963" DLS:Pitch="0.0872665" DLS:Roll="0.0"'  # radians
    img = lw.write_jpeg(tmp_path / "m.jpg", LAT0, LON0, GROUND_M + 30.0, offset="+00:00",
                        xmp=xmp, make="MicaSense")
    pose = read_source(img).poses[0]
    assert pose.azimuth_deg == pytest.approx(90.0, abs=1e-4)
    assert pose.elevation_deg == pytest.approx(-85.0, abs=1e-4)


def test_camera_clock_without_offset_tag_says_utc_is_assumed(tmp_path):
    img = lw.write_jpeg(tmp_path / "local.jpg", LAT0, LON0, GROUND_M + 30.0, offset=None)
    log = read_source(img)
    assert any("local.jpg" in n and "UTC assumed" in n for n in log.notes)


# --- PX4 ULog ---------------------------------------------------------------------------
def px4_log(path, captures, vehicle_rpy=(0.0, 0.0, 0.0), gimbal=None, extra=None, n=40):
    """A ULog of ``n`` samples at 10 Hz; ``captures`` [(k, q)] at sample k; ``gimbal``
    ((roll, pitch, yaw), flags) logged at every sample, or None (topic absent)."""
    topics = dict(lw.PX4_TOPICS)
    if gimbal is None:
        del topics["gimbal_device_attitude_status"]
    w = lw.Ulog(path, topics)
    caps = dict(captures)
    for k in range(n):
        us = 1_000_000 + 100_000 * k
        lat, lon, alt = LAT0 + 1e-6 * k, LON0, GROUND_M + 30.0
        w.write("sensor_gps", us, lat, lon, alt, int((T0 + us / 1e6) * 1e6), 3)
        w.write("vehicle_global_position", us, lat, lon, alt)
        w.write("vehicle_attitude", us, lw.quaternion_ned(*vehicle_rpy))
        if gimbal is not None:
            w.write("gimbal_device_attitude_status", us, lw.quaternion_ned(*gimbal[0]),
                    gimbal[1])
        if k in caps:
            w.write("camera_capture", us, int((T0 + us / 1e6) * 1e6), lat, lon, alt, 30.0,
                    caps[k], k, 1)
        if extra and k == n // 2:
            extra(w)
    w.close()
    return path


def test_px4_follow_mode_gimbal_yaw_is_not_added_twice(tmp_path):
    heading, g_pitch, g_yaw = 253.86, -45.0, 30.0
    q = lw.quat_mul(lw.quaternion_ned(0, 0, heading), lw.quaternion_ned(0, g_pitch, g_yaw))
    path = px4_log(tmp_path / "follow.ulg", [(10, q)], (1.0, 2.0, heading),
                   ((0.0, g_pitch, g_yaw), 4 | 8))  # roll + pitch lock, yaw follows
    pose = read_log(path).poses[0]
    assert pose.azimuth_deg == pytest.approx(283.86, abs=0.01)
    assert pose.elevation_deg == pytest.approx(-45.0, abs=0.01)


def test_px4_capture_q_is_the_camera_when_no_gimbal_topic_is_logged(tmp_path):
    path = px4_log(tmp_path / "cam.ulg", [(5, lw.quaternion_ned(0.0, -80.0, 120.0))],
                   (2.0, 3.0, 250.0))
    pose = read_log(path).poses[0]
    assert pose.elevation_deg == pytest.approx(-80.0, abs=0.01)
    assert pose.azimuth_deg == pytest.approx(120.0, abs=0.01)


def test_px4_capture_q_of_the_vehicle_is_a_fixed_nadir_camera(tmp_path):
    path = px4_log(tmp_path / "veh.ulg", [(5, lw.quaternion_ned(5.0, 0.0, 250.0))],
                   (5.0, 0.0, 250.0))
    log = read_log(path)
    pose = log.poses[0]
    assert pose.elevation_deg == pytest.approx(-85.0, abs=0.01)
    assert pose.azimuth_deg == pytest.approx(250.0, abs=0.01)
    assert any("fixed" in n and "nadir" in n for n in log.notes)


def test_rescore_json_stays_json_when_pyulog_warns(tmp_path):
    path = px4_log(tmp_path / "warn.ulg", [(k, lw.quaternion_ned(0, -90, 0)) for k in
                                           (5, 15, 25)], extra=lambda w: w.write_unsubscribed())
    r = cli("rescore", path, "--site", small_demo(tmp_path), "--json", "--out", tmp_path / "rs")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)  # nothing but the JSON on stdout
    assert doc["photos_taken"] == 3
    assert "no subscription" in r.stderr
    assert any("no subscription" in n for n in doc["source"]["notes"])


def test_a_ulog_cut_short_says_where_it_ends(tmp_path):
    path = px4_log(tmp_path / "full.ulg", [(k, lw.quaternion_ned(0, -90, 0))
                                           for k in range(2, 40, 4)])
    data = path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:int(len(data) * 0.6) + 1])
    log = read_log(cut)
    assert 0 < len(log.poses) < 10
    note = next(n for n in log.notes if "log ends early" in n)
    t_end = float(note.split("t = ")[1].split(" s")[0])
    assert 2.0 < t_end < 4.0  # boot seconds of the last whole record
    assert not any("log ends early" in n for n in read_log(path).notes)


def test_a_log_without_capture_events_describes_its_track(tmp_path):
    path = px4_log(tmp_path / "none.ulg", [])
    r = cli("rescore", path, "--site", small_demo(tmp_path), "--out", tmp_path / "rs")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "no capture events" in r.stderr and "camera_capture" in r.stderr
    assert "track of 40 samples" in r.stderr and "3.9 s" in r.stderr


# --- MAVLink tlog -----------------------------------------------------------------------
def test_random_bytes_named_tlog_are_not_a_mavlink_log(tmp_path):
    bad = tmp_path / "noise.tlog"
    bad.write_bytes(np.random.default_rng(1).bytes(20000))
    r = cli("rescore", bad, "--site", small_demo(tmp_path), "--out", tmp_path / "rs")
    assert r.returncode == 2 and r.stderr.count("\n") == 1
    assert "not a MAVLink log" in r.stderr


def tlog(path, messages):
    """A tlog: each message after an 8-byte big-endian microsecond timestamp."""
    from pymavlink.dialects.v20 import ardupilotmega as M
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(path, "wb") as f:
        for t, msg in messages:
            f.write(int(t * 1e6).to_bytes(8, "big") + msg.pack(mav))
    return M


def test_px4_tlog_counts_one_photo_per_shutter(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as M
    msgs = []
    for k in range(30):
        t = T0 + 0.1 * k
        msgs.append((t, M.MAVLink_global_position_int_message(
            k * 100, int(LAT0 * 1e7), int(LON0 * 1e7), int((GROUND_M + 30) * 1e3), 30000,
            0, 0, 0, 0)))
        msgs.append((t, M.MAVLink_attitude_message(k * 100, 0.0, 0.0, 1.0, 0, 0, 0)))
        if k in (10, 20):  # PX4 sends both for one shutter
            msgs.append((t, M.MAVLink_camera_trigger_message(int(t * 1e6), k)))
            msgs.append((t + 0.05, M.MAVLink_camera_image_captured_message(
                k * 100, int(t * 1e6), 0, int(LAT0 * 1e7), int(LON0 * 1e7),
                int((GROUND_M + 30) * 1e3), 30000, lw.quaternion_ned(0, -60, 40), k, 1,
                b"")))
    tlog(tmp_path / "px4.tlog", msgs)
    log = read_log(tmp_path / "px4.tlog")
    assert len(log.poses) == 2
    assert all(p.elevation_deg == pytest.approx(-60, abs=0.01) for p in log.poses)


def test_ardupilot_camera_feedback_angles_are_the_vehicles(tmp_path):
    from pymavlink.dialects.v20 import ardupilotmega as M
    msgs = []
    for k in range(30):
        t = T0 + 0.1 * k
        msgs.append((t, M.MAVLink_global_position_int_message(
            k * 100, int(LAT0 * 1e7), int(LON0 * 1e7), int((GROUND_M + 30) * 1e3), 30000,
            0, 0, 0, 0)))
        msgs.append((t, M.MAVLink_attitude_message(k * 100, np.radians(2.0), np.radians(-3.0),
                                                   np.radians(100.0), 0, 0, 0)))
        msgs.append((t, M.MAVLink_mount_status_message(1, 1, -5000, 0, 2000)))  # body yaw
        if k == 15:
            msgs.append((t, M.MAVLink_camera_feedback_message(
                int(t * 1e6), 1, 0, 1, int(LAT0 * 1e7), int(LON0 * 1e7), GROUND_M + 30, 30.0,
                2.0, -3.0, 100.0, 0.0, 0, 1)))
    tlog(tmp_path / "ap.tlog", msgs)
    pose = read_log(tmp_path / "ap.tlog").poses[0]
    assert pose.elevation_deg == pytest.approx(-50.0, abs=0.01)
    assert pose.azimuth_deg == pytest.approx(120.0, abs=0.01)


# --- ArduPilot DataFlash, every layout since 3.2 ------------------------------------------
CAMS = [(10, -60.0, 30.0), (20, -45.0, 200.0), (30, -90.0, 90.0)]  # (sample, pitch, yaw E)


def df_log(path, vintage, mnt_before=None, trig=False):
    """A DataFlash log in ``vintage``'s layout: 40 samples at 10 Hz, a photo at each
    CAMS sample (and, where the vintage logs MNT, the mount right after it)."""
    layout = lw.DF_LAYOUTS[vintage]
    w = lw.Dataflash(path, layout)
    ms_field = "TimeMS" if "TimeMS" in layout["ATT"][1] else None
    cams = {k: (p, y) for k, p, y in CAMS}
    img = 0
    for k in range(40):
        boot = 1.0 + 0.1 * k
        week, ms = lw.gps_week_ms(T0 + boot)
        lat, lon, amsl = LAT0 + 1e-6 * k, LON0, GROUND_M + 30.0
        tf = {"TimeMS": int(boot * 1e3)} if ms_field else {"TimeUS": int(boot * 1e6)}
        if "T" in layout["GPS"][1].split(","):
            w.write("GPS", Status=3, TimeMS=ms, Week=week, NSats=12, Lat=lat, Lng=lon,
                    RelAlt=30.0, Alt=amsl, T=int(boot * 1e3))
        else:
            w.write("GPS", **tf, Status=3, GMS=ms, GWk=week, NSats=12, Lat=lat, Lng=lon,
                    Alt=amsl)
        if "POS" in layout:
            w.write("POS", **tf, Lat=lat, Lng=lon, Alt=amsl, RelAlt=30.0, RelHomeAlt=30.0)
        w.write("ATT", **tf, Roll=3.0, Pitch=4.0, Yaw=250.0)
        if k in cams:
            if "MNT" in layout and mnt_before is not None:
                w.write("MNT", **tf, Pitch=mnt_before[0], YawE=mnt_before[1])
            img += 1
            if trig:  # with a feedback pin: TRIG at the trigger, CAM at the flash
                w.write("TRIG", **tf, GPSTime=ms - 20, GPSWeek=week, Lat=lat, Lng=lon,
                        Alt=amsl, RelAlt=30.0, Roll=3.0, Pitch=4.0, Yaw=250.0)
            w.write("CAM", **tf, I=0, Img=img, GPSTime=ms, GPSWeek=week, Lat=lat, Lng=lon,
                    Alt=amsl, RelAlt=30.0, GPSAlt=amsl, R=3.0, P=4.0, Y=250.0, Roll=3.0,
                    Pitch=4.0, Yaw=250.0)
            if "MNT" in layout:  # ArduPilot logs the photo's mount right after its CAM
                p, y = cams[k]
                w.write("MNT", **tf, Pitch=p, YawE=y, DesPitch=p, DPitch=p)
    w.close()
    return path


@pytest.mark.parametrize("vintage", sorted(lw.DF_LAYOUTS))
def test_dataflash_layouts_of_every_vintage(vintage, tmp_path):
    log = read_log(df_log(tmp_path / f"{vintage}.bin", vintage))
    assert len(log.poses) == 3
    assert log.track is not None and len(log.track) >= 39
    has_mnt = "MNT" in lw.DF_LAYOUTS[vintage]
    tilt = np.degrees(np.arccos(np.cos(np.radians(3.0)) * np.cos(np.radians(4.0))))
    for p, (k, pitch, yaw) in zip(log.poses, CAMS):
        assert p.t_unix_s == pytest.approx(T0 + 1.0 + 0.1 * k, abs=2e-3)
        assert p.lat_deg == pytest.approx(LAT0 + 1e-6 * k, abs=1e-7)
        assert p.alt_amsl_m == pytest.approx(GROUND_M + 30.0, abs=0.01)
        assert p.alt_rel_m == pytest.approx(30.0, abs=0.01)
        if has_mnt:
            assert (p.elevation_deg, wrap(p.azimuth_deg - yaw)) == pytest.approx((pitch, 0),
                                                                                abs=0.01)
        else:  # no gimbal logged: the camera is fixed to the body, looking down
            assert p.elevation_deg == pytest.approx(-90 + tilt, abs=0.01)
            assert wrap(p.azimuth_deg - 250.0) == pytest.approx(0, abs=0.01)
    if not has_mnt:
        assert any("fixed" in n and "nadir" in n for n in log.notes)


def test_dataflash_trig_and_cam_of_one_shutter_are_one_photo(tmp_path):
    log = read_log(df_log(tmp_path / "t.bin", "plane-3.8", trig=True))
    assert len(log.poses) == 3 and {p.source.split()[1] for p in log.poses} == {"CAM"}


def test_dataflash_takes_the_mount_logged_right_after_each_photo(tmp_path):
    log = read_log(df_log(tmp_path / "m.bin", "copter-4.5", mnt_before=(-10.0, 5.0)))
    assert [round(p.elevation_deg, 2) for p in log.poses] == [c[1] for c in CAMS]


def test_px4_local_offsets_map_to_wgs84_by_azimuthal_equidistance():
    """PX4's map projection keeps distance and bearing from the reference exact."""
    from pyproj import Geod

    from mission.frames import local_offset_to_lonlat_deg
    east, north = np.array([0.0, 800.0, -1500.0]), np.array([0.0, 600.0, 2000.0])
    lon, lat = local_offset_to_lonlat_deg(LON0, LAT0, east, north)
    az, _, dist = Geod(ellps="WGS84").inv(np.full(3, LON0), np.full(3, LAT0), lon, lat)
    assert dist == pytest.approx(np.hypot(east, north), abs=1e-3)
    assert wrap(az[1] - np.degrees(np.arctan2(800, 600))) == pytest.approx(0, abs=1e-6)


def test_a_dataflash_log_cut_short_says_where_it_ends(tmp_path):
    path = df_log(tmp_path / "full.bin", "copter-4.5")
    data = path.read_bytes()
    cut = tmp_path / "cut.bin"
    cut.write_bytes(data[:int(len(data) * 0.6) + 1])
    log = read_log(cut)
    assert len(log.poses) == 2
    note = next(n for n in log.notes if "log ends early" in n)
    assert 2.5 < float(note.split("t = ")[1].split(" s")[0]) < 4.0
    assert not any("log ends early" in n for n in read_log(path).notes)
