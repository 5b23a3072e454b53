"""Issue 25 items 3-4: the camera's true direction on an ArduPilot servo mount (the
vehicle's attitude composed with the body-frame servo angles AP_Mount_Servo reports,
clamped to its limits), in the live record, the tlog and the DataFlash readers; the
per-photo miss against the plan and why."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from mission.flight.record import quaternion_to_euler_deg
from mission.frames import angle_between_deg, camera_direction_deg
from mission.logs import read_log
from mission.mount import MountModel, ardupilot_mount, servo_camera
from mission.rescore import direction_miss_deg
from sitl.onboard_log import DataflashWriter, quaternion_ned

SERVO = MountModel("servo", -90.0, 10.0, roll_axis=False, pan_axis=False)
SHARED_PARAMS = {"MNT1_TYPE": 1.0, "MNT1_PITCH_MIN": -90.0, "MNT1_PITCH_MAX": 10.0,
                 "SERVO6_FUNCTION": 7.0, "SERVO7_FUNCTION": 10.0}  # ../shared mount_camera.parm


def test_the_direction_composes_vehicle_and_body_frame_tilt():
    # d = Rz(yaw) Ry(pitch) Rx(roll) (cos t, 0, -sin t): level, the tilt is the elevation
    assert camera_direction_deg(0, 0, 30, 0, -45, 0)[:2] == pytest.approx((30, -45))
    # nose 16 deg up with the servo at -90: the camera looks 16 deg forward of nadir
    assert camera_direction_deg(0, 16, 0, 0, -90, 0)[:2] == pytest.approx((0, -74))
    # 10 deg of roll (no roll servo) tips a nadir camera 10 deg to the left (west)
    az, el, roll = camera_direction_deg(10, 0, 0, 0, -90, 0)
    assert (az, el, roll) == pytest.approx((270, -80, 90))
    assert angle_between_deg(az, el, 0, -90) == pytest.approx(10)
    assert camera_direction_deg(0, 0, 37, 0, -90, 0)[0] == pytest.approx(37)  # image top


def test_a_servo_mount_is_clamped_at_its_limit_and_has_no_roll_axis():
    # AP_Mount_Servo demands target - lean (-90 - 16 = -106) and reports that demand,
    # which its quaternion turns into the other Euler triple (roll 180, pitch -74)
    reported = quaternion_to_euler_deg(quaternion_ned(0, -106, 0))
    assert abs(reported[0]) == pytest.approx(180)
    cam = servo_camera(SERVO, (0, 16, 0), reported)
    assert cam.elevation_deg == pytest.approx(-74) and "limit" in cam.why[0]
    # inside its limits the servo takes the lean out exactly: the plan's -60
    cam = servo_camera(SERVO, (0, 10, 45), (0, -70, 0))
    assert (cam.azimuth_deg, cam.elevation_deg) == pytest.approx((45, -60)) and cam.why == ()
    # the real ArduCopter SITL reports the clamped -90 (golden ardupilot_wind.json): the
    # same camera, and the limit is still named
    cam = servo_camera(SERVO, (0, 16, 0), (0, -90, 0))
    assert cam.elevation_deg == pytest.approx(-74) and "limit" in cam.why[0]
    cam = servo_camera(SERVO, (12, 0, 0), (-12, -90, 0))
    assert cam.elevation_deg == pytest.approx(-78) and "roll not stabilised" in cam.why[0]
    roll = MountModel("servo", -90, 10, roll_axis=True, pan_axis=False)
    assert servo_camera(roll, (12, 0, 0), (-12, -90, 0)).elevation_deg == pytest.approx(-90)


def test_the_mount_model_from_parameters():
    m = ardupilot_mount(SHARED_PARAMS)
    assert m.servo and not m.roll_axis and not m.pan_axis and m.pitch_min_deg == -90
    assert ardupilot_mount({**SHARED_PARAMS, "SERVO5_FUNCTION": 8.0}).roll_axis
    assert not ardupilot_mount({**SHARED_PARAMS, "MNT1_TYPE": 6.0}).servo  # Gremsy: a gimbal
    assert not ardupilot_mount({**SHARED_PARAMS, "MNT1_TYPE": 7.0}).servo  # BrushlessPWM
    assert ardupilot_mount({"MNT1_TYPE": 0.0}) is None


def test_the_miss_is_the_angle_between_directions_whatever_a_nadir_azimuth():
    miss = direction_miss_deg(np.array([[123.0, -90.0], [0.0, -74.0]]),
                              np.array([[0.0, -90.0], [180.0, -90.0]]))
    assert miss == pytest.approx([0.0, 16.0])


def _dataflash(path, params: dict):
    w = DataflashWriter(path, {
        "PARM": ("QNf", "TimeUS,Name,Value"),
        "GPS": ("QBBIHBcLLeffffB", "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,"
                "VZ,Yaw,U"),
        "MNT": ("QBffffffff", "TimeUS,I,DRoll,Roll,DPitch,Pitch,DYawB,YawB,DYawE,YawE"),
        "CAM": ("QBHIHLLeeeccC", "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,R,P,Y"),
    })
    for k, (name, v) in enumerate(params.items()):
        w.write("PARM", 1000 + k, name, v)
    for i, (pitch, tilt_demand) in enumerate(((0.0, -90.0), (16.0, -106.0), (18.0, -108.0))):
        us = 10_000_000 + i * 1_000_000
        w.write("GPS", us, 0, 3, 100_000 + i * 1000, 2300, 12, 0.8, 47.39 + i * 1e-4, 8.54,
                500.0, 5.0, 0.0, 0.0, 0.0, 1)
        w.write("CAM", us, 0, i + 1, 100_000 + i * 1000, 2300, 47.39 + i * 1e-4, 8.54, 550.0,
                50.0, 550.0, 0.0, pitch, 90.0)
        r, p, y = quaternion_to_euler_deg(quaternion_ned(0.0, tilt_demand, 0.0))
        w.write("MNT", us, 0, 0.0, r, -90.0, p, 0.0, y, 90.0, (90.0 + y) % 360)
    w.close()


def test_the_dataflash_reader_composes_a_servo_mount(tmp_path):
    path = tmp_path / "servo.bin"
    _dataflash(path, SHARED_PARAMS)
    log = read_log(path)
    assert [round(p.elevation_deg, 1) for p in log.poses] == [-90.0, -74.0, -72.0]
    assert [round(p.azimuth_deg) % 360 for p in log.poses[1:]] == [90, 90]
    assert any("servo mount" in n for n in log.notes)


def _tlog(path, params: dict | None):
    from pymavlink.dialects.v20 import ardupilotmega as M
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = time.time()
    out = []

    def put(msg, t):
        out.append(struct.pack(">Q", int(t * 1e6)) + msg.pack(mav))
    put(M.MAVLink_heartbeat_message(2, 3, 0, 3, 4, 3), t0)
    for k, (name, v) in enumerate((params or {}).items()):
        put(M.MAVLink_param_value_message(name.encode(), v, 9, 300, k), t0)
    for i, (pitch, roll, demand) in enumerate(((0.0, 0.0, (0, -90, 0)),
                                               (16.0, 0.0, (0, -106, 0)),
                                               (0.0, 11.0, (-11, -90, 0)))):
        t = t0 + 1 + i
        q = quaternion_ned(*demand)
        put(M.MAVLink_gimbal_device_attitude_status_message(0, 0, int(t * 1e3) & 0xFFFFFFFF,
                                                            4 | 8, q, 0, 0, 0, 0), t)
        put(M.MAVLink_camera_feedback_message(int(t * 1e6), 0, 0, i + 1, 473900000 + i * 1000,
                                              85400000, 550.0, 50.0, roll, pitch, 0.0, 35.0,
                                              0, 0), t)
    path.write_bytes(b"".join(out))


def test_the_tlog_reader_composes_a_servo_mount_and_a_gimbal_is_left_alone(tmp_path):
    _tlog(tmp_path / "servo.tlog", SHARED_PARAMS)
    poses = read_log(tmp_path / "servo.tlog").poses
    assert [round(p.elevation_deg, 1) for p in poses] == [-90.0, -74.0, -79.0]
    assert all("servo mount" in p.source for p in poses)
    _tlog(tmp_path / "gimbal.tlog", {**SHARED_PARAMS, "MNT1_TYPE": 6.0})
    poses = read_log(tmp_path / "gimbal.tlog").poses
    assert all("servo mount" not in p.source for p in poses)


def test_the_live_record_composes_a_servo_mount_and_says_what_limited_it(tmp_path,
                                                                         monkeypatch):
    monkeypatch.setenv("MAVLINK20", "1")  # GIMBAL_DEVICE_ATTITUDE_STATUS is MAVLink 2 only
    from pymavlink import mavutil
    from flyplan.actions.fly import free_udp_port
    from mission.flight.record import FlightRecord, LinkRecorder
    from mission.frames import LocalFrame, utm_crs_wkt
    from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, wait_for
    port = free_udp_port()
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    rec = LinkRecorder(f"udpin:127.0.0.1:{port}", FlightRecord(tmp_path, frame, HOME_ALT))
    rec.mount = ardupilot_mount(SHARED_PARAMS)  # as the checklist reads it
    rec.start()
    out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                     source_component=1, dialect="ardupilotmega")
    M = mavutil.mavlink
    try:
        out.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
        wait_for(lambda: rec.state.sysid == 1, 5, "the heartbeat")
        # downwind: nose 16 deg up, the servo asked for -106 (it stops at -90), 11 deg roll
        out.mav.gimbal_device_attitude_status_send(0, 0, 0, 4 | 8,
                                                   quaternion_ned(-11, -106, 0), 0, 0, 0, 0)
        wait_for(lambda: rec._mount_rpy is not None, 5, "the mount's status")
        out.mav.camera_feedback_send(int(time.time() * 1e6), 1, 0, 1, int(HOME_LAT * 1e7),
                                     int(HOME_LON * 1e7), HOME_ALT + 50, 50.0, 11.0, 16.0,
                                     0.0, 35.0, 0, 0)
        wait_for(lambda: rec.record.captures, 5, "the capture")
    finally:
        rec.stop()
        out.close()
    cap = rec.record.captures[0]
    want = camera_direction_deg(11, 16, 0, 0, -90, 0)
    assert (cap["azimuth_deg"], cap["elevation_deg"]) == pytest.approx(
        (round(want[0] % 360, 3), round(want[1], 3)), abs=1e-3)
    assert want[1] == pytest.approx(-70.7, abs=0.1)  # 16 deg nose up and 11 deg of roll
    assert any("limit" in x for x in cap["mount_limits"])
    assert any("roll not stabilised" in x for x in cap["mount_limits"])
    assert cap["vehicle_rpy_deg"] == [11.0, 16.0, 0.0]
    from mission.rescore import _miss_reasons
    assert _miss_reasons(cap, 19.0) == cap["mount_limits"]
    assert _miss_reasons({"vehicle_rpy_deg": [0, 15, 0]}, 15.0) == ["airframe tilt (15 deg)"]


def test_a_camera_with_roll_is_scored_as_the_nearest_camera_without():
    from mission.frames import roll_free_deg
    # a nadir camera tipped 10 deg sideways: its axis points west with 90 deg of Euler
    # roll, but the nearest roll-free camera is the nadir one whose image top is north
    assert roll_free_deg(*camera_direction_deg(10, 0, 0, 0, -90, 0)) == pytest.approx(
        (0, -90), abs=0.01)
    # a small lean keeps the image's heading; no roll, no change
    az, el = roll_free_deg(*camera_direction_deg(0.3, 0.2, 37, 0, -90, 0))
    assert az == pytest.approx(37, abs=0.01) and el == pytest.approx(-89.8, abs=0.05)
    assert roll_free_deg(123.0, -45.0, 0.0) == (123.0, -45.0)
