"""MAVLink telemetry logs (``.tlog``, pymavlink): capture messages and the vehicle track.

- CAMERA_IMAGE_CAPTURED: ``q`` is the camera's attitude when PX4 had a gimbal, else the
  vehicle's (the same rule as the ULog's ``camera_capture``);
- CAMERA_FEEDBACK: roll/pitch/yaw are the *vehicle's* (ArduPilot
  ``AP_Camera_Backend::prep_mavlink_msg_camera_feedback``), composed with the gimbal
  (GIMBAL_DEVICE_ATTITUDE_STATUS, else MOUNT_STATUS) at the shutter; for a servo mount
  (the log's PARAM_VALUE MNT1_TYPE 1) those are the demanded body-frame servo angles
  (:mod:`mission.mount`): the camera is the vehicle turned by them, clamped to the limits;
- CAMERA_TRIGGER: time only, looked up in the track. PX4 sends it *and*
  CAMERA_IMAGE_CAPTURED for one shutter, so a trigger within a second of a capture
  message is the same photo and is not counted again.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mission.errors import InputFileError
from mission.logs.common import (FIXED_CAMERA_NOTE, Attitudes, Captured, ExecutedPose,
                                 PoseLog, Track, camera_attitude_deg, finish, make_track,
                                 reported_camera_attitude)
from mission.flight.record import quaternion_to_euler_deg
from mission.mount import ardupilot_mount, px4_mount, servo_camera

SAME_SHUTTER_S = 1.0
GIMBAL_YAW_LOCK = 16          # GIMBAL_DEVICE_FLAGS_YAW_LOCK
GIMBAL_YAW_IN_VEHICLE = 32   # GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME
GIMBAL_YAW_IN_EARTH = 64     # GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME
WANTED = ("GLOBAL_POSITION_INT", "ATTITUDE", "GIMBAL_DEVICE_ATTITUDE_STATUS", "MOUNT_STATUS",
          "CAMERA_IMAGE_CAPTURED", "CAMERA_FEEDBACK", "CAMERA_TRIGGER", "PARAM_VALUE")


class _Scan:
    """Everything of interest in one pass over the log."""

    def __init__(self):
        self.pos, self.att, self.gdas, self.mount = [], [], [], []
        self.captured, self.feedback, self.trig = [], [], []
        self.earth = False
        self.n_messages = 0
        self.params: dict[str, float] = {}  # what the ground station read (PARAM_VALUE)

    def add(self, m) -> None:
        ts, typ = float(m._timestamp), m.get_type()
        if typ == "GLOBAL_POSITION_INT":
            if m.lat or m.lon:
                self.pos.append((ts, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, m.relative_alt / 1e3))
        elif typ == "ATTITUDE":
            self.att.append((ts, math.degrees(m.roll), math.degrees(m.pitch),
                             math.degrees(m.yaw) % 360.0))
        elif typ == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            gr, gp, gy = quaternion_to_euler_deg(m.q)
            f = int(m.flags)
            self.earth = bool(f & GIMBAL_YAW_IN_EARTH) or (
                bool(f & GIMBAL_YAW_LOCK) and not f & GIMBAL_YAW_IN_VEHICLE)
            self.gdas.append((ts, gp, gy, gr))
        elif typ == "MOUNT_STATUS":  # centidegrees; yaw from the nose
            self.mount.append((ts, m.pointing_a / 100.0, m.pointing_c / 100.0,
                               m.pointing_b / 100.0))
        elif typ == "PARAM_VALUE":
            name = m.param_id.rstrip("\x00") if isinstance(m.param_id, str) else \
                m.param_id.decode(errors="replace").rstrip("\x00")
            self.params[name] = float(m.param_value)
        elif typ == "CAMERA_IMAGE_CAPTURED":
            self.captured.append((ts, m))
        elif typ == "CAMERA_FEEDBACK":
            self.feedback.append((ts, m))
        elif typ == "CAMERA_TRIGGER":
            self.trig.append((ts, m.seq))

    def gimbal(self) -> tuple[np.ndarray | None, bool]:
        """(t, pitch, yaw) rows of the gimbal and whether its yaw is from north."""
        if self.gdas:
            return np.array(self.gdas), self.earth
        return (np.array(self.mount), False) if self.mount else (None, False)


def read_tlog(path: Path) -> PoseLog:
    """Captures and track of a MAVLink telemetry log (timestamps: the tlog's own, UTC)."""
    said = Captured("pymavlink")
    with said.quiet():
        scan = _scan(path)
    if scan.n_messages == 0:
        raise InputFileError(f"{path}: not a MAVLink log (no MAVLink packet in its "
                             f"{Path(path).stat().st_size} bytes)")
    gim, earth = scan.gimbal()
    track = _tlog_track(scan.pos, scan.att, gim, earth)
    att = Attitudes(np.array([a[0] for a in scan.att]), np.array([a[1:] for a in scan.att])) \
        if scan.att else None
    poses = _captured(scan, att) + _feedback(scan, att)
    hows = {p.source.rsplit("(", 1)[-1].rstrip(")") for p in poses}
    shutters = [ts for ts, _ in scan.captured + scan.feedback]  # the log's own clock
    poses += _triggers(scan, track, shutters)
    notes = [FIXED_CAMERA_NOTE] if "vehicle, fixed camera" in hows else []
    why = ("CAMERA_TRIGGER events outside the position track" if scan.trig else
           "no CAMERA_IMAGE_CAPTURED, CAMERA_FEEDBACK or CAMERA_TRIGGER message")
    warnings = said.warnings()
    return finish(path, "tlog", poses, track, notes + warnings, no_capture_why=why,
                  console=warnings)


def _scan(path: Path) -> _Scan:
    from pymavlink import mavutil
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    except Exception as exc:  # pymavlink raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot open as a MAVLink log ({exc})") from None
    scan = _Scan()
    while True:
        try:
            m = conn.recv_match()
        except Exception:  # a truncated last packet ends a partial log
            break
        if m is None:
            break
        if m.get_type() == "BAD_DATA" or m.get_type().startswith("UNKNOWN_"):
            continue  # noise: a packet of an unknown id has no checksum seed to verify
        scan.n_messages += 1
        if m.get_type() in WANTED:
            scan.add(m)
    return scan


def _gimbal_row(scan: _Scan, t: float):
    """(t, pitch, yaw, roll) of the gimbal report nearest ``t`` (within a second), or
    None. Nearest, not last before: gimbal telemetry comes at a few hertz, and during a
    photo hold the report just after the shutter is steadier than one from the slew."""
    gim, _ = scan.gimbal()
    if gim is None:
        return None
    k = int(np.argmin(np.abs(gim[:, 0] - t)))
    return None if abs(gim[k, 0] - t) > SAME_SHUTTER_S else gim[k]


def _gimbal_at(scan: _Scan, t: float):
    """(pitch, yaw, yaw_earth) of the gimbal report nearest ``t``, or None."""
    row = _gimbal_row(scan, t)
    return None if row is None else (float(row[1]), float(row[2]), scan.gimbal()[1])


def _captured(scan: _Scan, att) -> list[ExecutedPose]:
    poses, seen = [], set()
    model = px4_mount(scan.params)  # PX4's AUX mount: q is the body-frame output
    for ts, m in scan.captured:
        if m.image_index in seen:  # a capture re-sent on request is one photo
            continue
        seen.add(m.image_index)
        t = m.time_utc / 1e6 if m.time_utc > 1e15 else ts
        near = att.near(ts) if att is not None and model is not None and model.servo else []
        if near:
            cam = servo_camera(model, near[0], quaternion_to_euler_deg(m.q))
            (az, el, roll), how = (cam.azimuth_deg, cam.elevation_deg, cam.roll_deg), \
                "vehicle + AUX mount"
        else:
            (az, el, roll), how = reported_camera_attitude(
                quaternion_to_euler_deg(m.q), att, ts, _gimbal_at(scan, ts),
                default_is_vehicle=False)  # the MAVLink message is defined as the camera's
        poses.append(ExecutedPose(t, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3,
                                  m.relative_alt / 1e3, az, el, roll,
                                  f"tlog CAMERA_IMAGE_CAPTURED ({how})", f"image {m.image_index}"))
    return poses


def _feedback(scan: _Scan, att) -> list[ExecutedPose]:
    poses = []
    model = ardupilot_mount(scan.params)
    for ts, m in scan.feedback:
        t = m.time_usec / 1e6 if m.time_usec > 1e15 else ts
        # Always the vehicle's attitude (ArduPilot fills it from the AHRS, never the
        # mount's), composed with the gimbal report nearest the shutter.
        gimbal = _gimbal_at(scan, ts)
        row = _gimbal_row(scan, ts)
        if model is not None and model.servo and row is not None:
            cam = servo_camera(model, (m.roll, m.pitch, m.yaw), (row[3], row[1], row[2]))
            (az, el, roll), how = (cam.azimuth_deg, cam.elevation_deg, cam.roll_deg), \
                "vehicle + servo mount"
        elif gimbal is not None and math.isfinite(gimbal[0]):
            (az, el, roll), how = camera_attitude_deg(m.roll, m.pitch, m.yaw, *gimbal), \
                "vehicle + gimbal"
        else:
            (az, el, roll), how = camera_attitude_deg(m.roll, m.pitch, m.yaw), \
                "vehicle, fixed camera"
        poses.append(ExecutedPose(t, m.lat / 1e7, m.lng / 1e7, float(m.alt_msl),
                                  float(m.alt_rel), az, el, roll,
                                  f"tlog CAMERA_FEEDBACK ({how})", f"image {m.img_idx - 1}"))
    return poses


def _triggers(scan: _Scan, track, taken: list) -> list[ExecutedPose]:
    """Trigger events that are not the shutter of a capture message already read."""
    poses = []
    for ts, seq in scan.trig:
        if any(abs(t - ts) <= SAME_SHUTTER_S for t in taken):
            continue
        p = track.pose_at(ts, "tlog CAMERA_TRIGGER + track", f"image {seq}") if track else None
        if p is not None:
            poses.append(p)
    return poses


def _tlog_track(pos, att, gim, earth) -> Track | None:
    if not pos:
        return None
    p = np.array(pos)
    a = np.array(att) if att else np.zeros((0, 4))
    g = (gim[:, 0], gim[:, 1], gim[:, 2]) if gim is not None else (None,) * 3
    return make_track(p[:, 0], p[:, 1], p[:, 2], p[:, 3], p[:, 4], a[:, 0], a[:, 1], a[:, 2],
                      a[:, 3], *g, earth=earth)
