"""PX4 ULog (``.ulg``, pyulog): ``camera_capture`` events and the vehicle track.

``camera_capture.q`` is the camera's attitude when a gimbal reported one, else the
vehicle's (PX4 src/modules/camera_feedback: ``gimbal.q`` with yaw lock, heading x
``gimbal.q`` in follow mode, ``vehicle_attitude.q`` without a gimbal):
:func:`~mission.logs.common.reported_camera_attitude` tells them apart by comparing with
``vehicle_attitude`` at the capture instant, so the gimbal is never added twice.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from mission.errors import InputFileError
from mission.logs.common import (FIXED_CAMERA_NOTE, Attitudes, Captured, ExecutedPose,
                                 PoseLog, Track, ends_early_note, finish, make_track,
                                 reported_camera_attitude, resample)
from mission.flight.record import quaternion_to_euler_deg
from mission.mount import px4_mount, servo_camera

GIMBAL_YAW_LOCK = 16  # GimbalDeviceAttitudeStatus.DEVICE_FLAGS_YAW_LOCK
ULOG_HEADER_BYTES = 16


def read_ulog(path: Path) -> PoseLog:
    """Captures and track of a PX4 ULog; boot time -> UTC from the GPS topic."""
    from pyulog import ULog
    said = Captured("pyulog")
    try:
        with said.quiet():
            ulog = ULog(str(path))
    except Exception as exc:  # pyulog raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot read as a PX4 ULog ({exc})") from None
    topics = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    notes = []
    to_utc = _ulog_clock(topics)
    if to_utc is None:
        notes.append("no GPS time: times are seconds since boot")
        to_utc = _boot_s
    model = px4_mount(dict(ulog.initial_parameters))
    poses, hows = _captures(topics, to_utc, model)
    if model is not None and model.servo and poses:
        notes.append(f"AUX mount (MNT_MODE_OUT 0, MNT_DO_STAB "
                     f"{1 if model.stabilised else 0}): camera = vehicle attitude x the "
                     f"body-frame output angles camera_capture.q carries")
    if "vehicle, fixed camera" in hows:
        notes.append(FIXED_CAMERA_NOTE)
    cut = _cut_at_s(Path(path), topics)
    if cut is not None:
        notes.append(ends_early_note(cut))
    warnings = said.warnings()
    why = "" if "camera_capture" in topics else \
        "no camera_capture topic in the log (was the camera trigger on: TRIG_MODE?)"
    return finish(path, "ulog", poses, _ulog_track(topics, to_utc), notes + warnings,
                  no_capture_why=why, console=warnings)


def _captures(topics: dict, to_utc, model=None) -> tuple[list[ExecutedPose], set[str]]:
    """One pose per ``camera_capture`` sample, and how each attitude was read; on an AUX
    mount (``model``: mission.mount) the output angles composed with the vehicle's."""
    cap = topics.get("camera_capture")
    if cap is None:
        return [], set()
    gim = _ulog_gimbal(topics, to_utc)
    att = _attitudes(topics, to_utc)
    poses, hows = [], set()
    for k in range(len(cap["timestamp"])):
        t_log = float(to_utc(cap["timestamp"][k:k + 1])[0])
        t_utc = (cap["timestamp_utc"][k] / 1e6 if "timestamp_utc" in cap and
                 cap["timestamp_utc"][k] > 1e15 else t_log)
        rpy = quaternion_to_euler_deg([cap[f"q[{i}]"][k] for i in range(4)])
        g = (*_sample_at(gim, t_log), gim[3]) if gim is not None else None
        near = att.near(t_log) if att is not None and model is not None and model.servo \
            else []
        if near:  # the attitude camera_feedback read: the last one before the shutter
            cam = servo_camera(model, near[0], rpy)
            (az, el, cr), how = (cam.azimuth_deg, cam.elevation_deg, cam.roll_deg), \
                "vehicle + AUX mount"
        else:
            (az, el, cr), how = reported_camera_attitude(rpy, att, t_log, g,
                                                         default_is_vehicle=gim is None,
                                                         gimbal_first=True)
        hows.add(how)
        poses.append(ExecutedPose(t_utc, float(cap["lat"][k]), float(cap["lon"][k]),
                                  float(cap["alt"][k]), None, az, el, cr,
                                  f"ulog camera_capture ({how})", f"image {int(cap['seq'][k])}"))
    return poses, hows


def _boot_s(ts_us) -> np.ndarray:
    return np.asarray(ts_us, float) / 1e6


def _ulog_clock(topics: dict):
    """boot microseconds -> UTC seconds, interpolated through the GPS receiver's UTC."""
    for name in ("sensor_gps", "vehicle_gps_position"):
        g = topics.get(name)
        if g is not None and "time_utc_usec" in g:
            ok = g["time_utc_usec"] > 1e15
            if ok.any():
                boot, utc = g["timestamp"][ok] / 1e6, g["time_utc_usec"][ok] / 1e6
                off = float(np.median(utc - boot))
                return lambda ts, off=off: np.asarray(ts, float) / 1e6 + off
    return None


def _euler(g: dict) -> np.ndarray:
    q = np.column_stack([g[f"q[{i}]"] for i in range(4)])
    return np.array([quaternion_to_euler_deg(r) for r in q]) if len(q) else np.zeros((0, 3))


def _attitudes(topics: dict, to_utc) -> Attitudes | None:
    att = topics.get("vehicle_attitude")
    if att is None or not len(att["timestamp"]):
        return None
    return Attitudes(to_utc(att["timestamp"]), _euler(att))


def _ulog_track(topics: dict, to_utc) -> Track | None:
    att = topics.get("vehicle_attitude")
    eul, at = (_euler(att), to_utc(att["timestamp"])) if att is not None else \
        (np.zeros((0, 3)), np.zeros(0))
    gim = _ulog_gimbal(topics, to_utc)
    rest = (at, eul[:, 0], eul[:, 1], eul[:, 2],
            *((gim[0], gim[1], gim[2]) if gim is not None else (None, None, None)))
    earth = gim is not None and gim[3]
    gp = topics.get("vehicle_global_position")
    if gp is not None and len(gp["timestamp"]):
        return make_track(to_utc(gp["timestamp"]), gp["lat"], gp["lon"], gp["alt"], None,
                          *rest, earth=earth)
    for name in ("vehicle_gps_position", "sensor_gps"):
        g = topics.get(name)
        if g is None or not len(g["timestamp"]):
            continue
        if "latitude_deg" in g:
            lat, lon, alt = g["latitude_deg"], g["longitude_deg"], g["altitude_msl_m"]
        else:  # older PX4: int32 degrees * 1e7, millimetres
            lat, lon, alt = g["lat"] / 1e7, g["lon"] / 1e7, g["alt"] / 1e3
        ok = (lat != 0) | (lon != 0)
        return make_track(to_utc(g["timestamp"][ok]), lat[ok], lon[ok], alt[ok], None, *rest,
                          earth=earth)
    return _local_track(topics.get("vehicle_local_position"), to_utc, rest, earth)


def _local_track(lp, to_utc, rest, earth) -> Track | None:
    """The track of ``vehicle_local_position`` (x north, y east of its reference)."""
    from mission.frames import local_offset_to_lonlat_deg
    if lp is None or "ref_lat" not in lp:
        return None
    ok = lp["xy_global"].astype(bool) if "xy_global" in lp else np.ones(len(lp["x"]), bool)
    if not ok.any():
        return None
    lat0, lon0 = float(lp["ref_lat"][ok][0]), float(lp["ref_lon"][ok][0])
    lon, lat = local_offset_to_lonlat_deg(lon0, lat0, lp["y"][ok], lp["x"][ok])
    amsl = lp["ref_alt"][ok] - lp["z"][ok] if "ref_alt" in lp else None
    return make_track(to_utc(lp["timestamp"][ok]), lat, lon, amsl, -lp["z"][ok], *rest,
                      earth=earth)


def _sample_at(gim, t: float) -> tuple[float, float]:
    """Gimbal (pitch, yaw) at ``t``: the sample logged at that instant (PX4 logs one with
    each capture), else interpolated."""
    gt = gim[0]
    k = int(np.argmin(np.abs(gt - t)))
    if abs(gt[k] - t) < 1e-4:
        ks = np.flatnonzero(np.abs(gt - t) < 1e-4)[-1]  # the last one written
        return float(gim[1][ks]), float(gim[2][ks])
    return (float(resample(gt, gim[1], np.array([t]), max_gap_s=1.0)[0]),
            float(resample(gt, gim[2], np.array([t]), angle=True, max_gap_s=1.0)[0]))


def _ulog_gimbal(topics: dict, to_utc):
    """(t, pitch, yaw, yaw_earth) of the gimbal, or None when none was logged."""
    g = topics.get("gimbal_device_attitude_status")
    if g is None or not len(g["timestamp"]):
        return None
    e = _euler(g)
    earth = bool(np.any(g["device_flags"].astype(int) & GIMBAL_YAW_LOCK)) \
        if "device_flags" in g else False
    return to_utc(g["timestamp"]), e[:, 1], e[:, 2], earth


def _cut_at_s(path: Path, topics: dict) -> float | None:
    """Boot seconds of the last data sample when the file stops inside a message (a log
    cut short by a crash or a full card), else None. ULog messages are (u16 size, u8 type,
    payload): walk their headers to the end of the file."""
    data = path.read_bytes()
    pos, n = ULOG_HEADER_BYTES, len(data)
    while pos + 3 <= n:
        (size,) = struct.unpack_from("<H", data, pos)
        pos += 3 + size
    if pos == n:
        return None
    last = [float(d["timestamp"][-1]) for d in topics.values()
            if "timestamp" in d and len(d["timestamp"])]
    return max(last) / 1e6 if last else 0.0
