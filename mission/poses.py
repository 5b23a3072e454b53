"""Executed camera poses from what a drone brings home: logs and photos.

Every reader returns a :class:`PoseLog`: the capture poses it found (one
:class:`ExecutedPose` per photo, in time order) and, where the source has one, the
vehicle's :class:`Track` (position, attitude, gimbal over time), which photos without
a position of their own are matched to.

Sources:

- PX4 ULog (``.ulg``, pyulog): ``camera_capture`` (position, vehicle attitude ``q``),
  composed with ``gimbal_device_attitude_status`` at the capture time where logged;
- MAVLink telemetry logs (``.tlog``, pymavlink): CAMERA_IMAGE_CAPTURED (camera
  quaternion), CAMERA_FEEDBACK (camera angles), CAMERA_TRIGGER (time only: the pose is
  interpolated from GLOBAL_POSITION_INT, ATTITUDE and the gimbal messages);
- ArduPilot DataFlash (``.bin``, pymavlink's DFReader): CAM or TRIG (position, vehicle
  attitude) with MNT (gimbal pitch and earth-frame yaw) at the capture time;
- photos (JPEG, TIFF, PNG, Pillow): GPS EXIF and DJI XMP (Gimbal*/Flight*Degree,
  AbsoluteAltitude, RelativeAltitude);
- photos + a log: each photo's time (+ a clock offset) is looked up in the log's track.

Camera attitude: azimuth compass degrees from true north, elevation -90 nadir, roll.
A camera with no gimbal information is taken to be fixed to the body looking straight
down (image top towards the nose): elevation -90 + the body's tilt, azimuth the heading.
Altitudes: ``alt_amsl_m`` where the source gives an altitude above mean sea level,
``alt_rel_m`` above home where it gives that; the caller fills one from the other with
the home altitude.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

from mission.errors import InputFileError, MissionError
from mission.flight.record import quaternion_to_euler_deg

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
GPS_UTC_LEAP_S = 18  # GPS time runs ahead of UTC by this since 2017
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".tif", ".tiff", ".png")
LOG_SUFFIXES = (".ulg", ".tlog", ".bin", ".log")


class NoPoseError(MissionError, ValueError):
    """A source that holds no usable camera pose."""


@dataclass(frozen=True)
class ExecutedPose:
    """One photo's camera pose. Times are UTC seconds since the epoch."""

    t_unix_s: float | None
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float | None
    alt_rel_m: float | None
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float
    source: str
    name: str = ""

    @property
    def time_utc(self) -> str | None:
        if self.t_unix_s is None:
            return None
        return datetime.fromtimestamp(self.t_unix_s, tz=timezone.utc).isoformat(
            timespec="milliseconds")

    def to_json(self) -> dict:
        """The pose as the re-score's JSON lists it."""
        return {"time_utc": self.time_utc, "lat_deg": self.lat_deg, "lon_deg": self.lon_deg,
                "alt_amsl_m": _round(self.alt_amsl_m, 3), "alt_rel_m": _round(self.alt_rel_m, 3),
                "azimuth_deg": round(self.azimuth_deg % 360.0, 3),
                "elevation_deg": round(self.elevation_deg, 3), "roll_deg": round(self.roll_deg, 3),
                "source": self.source, "name": self.name}


def _round(x, nd):
    return None if x is None else round(float(x), nd)


@dataclass(frozen=True, eq=False)
class Track:
    """The vehicle over time; every array (k,), sorted by ``t_unix_s``.

    Angles in degrees; ``gimbal_*`` are NaN where no gimbal was logged;
    ``gimbal_yaw_earth`` says whether the gimbal yaw is from true north (else from the nose).
    """

    t_unix_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    alt_rel_m: np.ndarray
    roll_deg: np.ndarray
    pitch_deg: np.ndarray
    yaw_deg: np.ndarray
    gimbal_pitch_deg: np.ndarray
    gimbal_yaw_deg: np.ndarray
    gimbal_yaw_earth: bool = False

    def __len__(self) -> int:
        return len(self.t_unix_s)

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.t_unix_s[0]), float(self.t_unix_s[-1])

    def pose_at(self, t_unix_s: float, source: str, name: str = "",
                max_gap_s: float = 2.0) -> ExecutedPose | None:
        """The interpolated pose at a time; None outside the track or across a gap in it."""
        t = self.t_unix_s
        if len(t) == 0 or not t[0] <= t_unix_s <= t[-1]:
            return None
        k = int(np.searchsorted(t, t_unix_s))
        lo, hi = max(k - 1, 0), min(k, len(t) - 1)
        if t[hi] - t[lo] > max_gap_s:
            return None

        def lin(a):
            return float(np.interp(t_unix_s, t[lo:hi + 1], a[lo:hi + 1]))

        def ang(a):  # interpolate along the shorter arc
            a0, a1 = a[lo], a[hi]
            if not (np.isfinite(a0) and np.isfinite(a1)):
                return float("nan")
            a1 = a0 + (a1 - a0 + 180.0) % 360.0 - 180.0
            return float(np.interp(t_unix_s, t[lo:hi + 1], [a0, a1])) % 360.0
        az, el, roll = camera_attitude_deg(lin(self.roll_deg), lin(self.pitch_deg),
                                           ang(self.yaw_deg), lin(self.gimbal_pitch_deg),
                                           ang(self.gimbal_yaw_deg), self.gimbal_yaw_earth)
        amsl, rel = lin(self.alt_amsl_m), lin(self.alt_rel_m)
        return ExecutedPose(t_unix_s, lin(self.lat_deg), lin(self.lon_deg),
                            amsl if math.isfinite(amsl) else None,
                            rel if math.isfinite(rel) else None, az, el, roll, source, name)


@dataclass(frozen=True, eq=False)
class PoseLog:
    """What one source gave: capture poses, the vehicle track (or None) and notes."""

    path: Path
    kind: str
    poses: tuple[ExecutedPose, ...]
    track: Track | None = None
    notes: tuple[str, ...] = field(default=())


# --- attitude ---------------------------------------------------------------------------
def camera_attitude_deg(roll_deg: float, pitch_deg: float, yaw_deg: float,
                        gimbal_pitch_deg: float = float("nan"),
                        gimbal_yaw_deg: float = float("nan"),
                        gimbal_yaw_earth: bool = False) -> tuple[float, float, float]:
    """(azimuth, elevation, roll) of the camera from the vehicle and gimbal attitudes.

    A gimbal stabilises pitch and roll (its pitch is the camera's elevation) and turns the
    camera's yaw from the nose, or from north when ``gimbal_yaw_earth``. Without a gimbal
    the camera is fixed looking down: elevation -90 + the body's tilt.
    """
    if math.isfinite(gimbal_pitch_deg):
        gy = 0.0 if not math.isfinite(gimbal_yaw_deg) else gimbal_yaw_deg
        az = gy if gimbal_yaw_earth else yaw_deg + gy
        return az % 360.0, gimbal_pitch_deg, 0.0
    r, p = math.radians(roll_deg), math.radians(pitch_deg)
    tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p)))))
    return yaw_deg % 360.0, -90.0 + tilt, 0.0


def _nan(k: int) -> np.ndarray:
    return np.full(k, np.nan)


def _resample(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, angle: bool = False,
              max_gap_s: float = 2.0) -> np.ndarray:
    """``values`` (at ``t_src``) at times ``t``; NaN where no sample lies within the gap."""
    out = _nan(len(t))
    if len(t_src) == 0:
        return out
    order = np.argsort(t_src, kind="stable")
    ts, v = np.asarray(t_src, float)[order], np.asarray(values, float)[order]
    if angle:
        v = np.degrees(np.unwrap(np.radians(v)))
    res = np.interp(t, ts, v)
    k = np.clip(np.searchsorted(ts, t), 1, max(len(ts) - 1, 1))
    near = np.minimum(np.abs(t - ts[k - 1]), np.abs(ts[np.minimum(k, len(ts) - 1)] - t))
    ok = (t >= ts[0] - max_gap_s) & (t <= ts[-1] + max_gap_s) & (near <= max_gap_s)
    out[ok] = (res[ok] % 360.0) if angle else res[ok]
    return out


def _track(t, lat, lon, amsl, rel, att_t, roll, pitch, yaw, gim_t=None, gim_pitch=None,
           gim_yaw=None, earth=False) -> Track | None:
    """A Track on the position samples' times with attitude and gimbal resampled onto it."""
    t = np.asarray(t, float)
    if len(t) == 0:
        return None
    order = np.argsort(t, kind="stable")
    t = t[order]

    def pick(a):
        return _nan(len(t)) if a is None else np.asarray(a, float)[order]
    att_t = np.asarray(att_t, float)
    g = (_resample(gim_t, gim_pitch, t), _resample(gim_t, gim_yaw, t, angle=True)) \
        if gim_t is not None and len(gim_t) else (_nan(len(t)), _nan(len(t)))
    return Track(t, pick(lat), pick(lon), pick(amsl), pick(rel),
                 _resample(att_t, roll, t), _resample(att_t, pitch, t),
                 _resample(att_t, yaw, t, angle=True), g[0], g[1], earth)


# --- MAVLink telemetry logs -------------------------------------------------------------
def read_tlog(path: Path) -> PoseLog:
    """Captures and track of a MAVLink telemetry log (timestamps: the tlog's own, UTC)."""
    from pymavlink import mavutil
    try:
        conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    except Exception as exc:  # pymavlink raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot open as a MAVLink log ({exc})") from None
    pos, att, gim, poses, trig = [], [], [], [], []
    earth = False
    want = ["GLOBAL_POSITION_INT", "ATTITUDE", "GIMBAL_DEVICE_ATTITUDE_STATUS", "MOUNT_STATUS",
            "CAMERA_IMAGE_CAPTURED", "CAMERA_FEEDBACK", "CAMERA_TRIGGER"]
    while True:
        try:
            m = conn.recv_match(type=want)
        except Exception:  # a truncated last packet ends a partial log
            break
        if m is None:
            break
        ts, typ = float(m._timestamp), m.get_type()
        if typ == "GLOBAL_POSITION_INT":
            if m.lat or m.lon:
                pos.append((ts, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, m.relative_alt / 1e3))
        elif typ == "ATTITUDE":
            att.append((ts, math.degrees(m.roll), math.degrees(m.pitch),
                        math.degrees(m.yaw) % 360.0))
        elif typ == "GIMBAL_DEVICE_ATTITUDE_STATUS":
            _, gp, gy = quaternion_to_euler_deg(m.q)
            earth = bool(m.flags & 16)  # GIMBAL_DEVICE_FLAGS_YAW_LOCK
            gim.append((ts, gp, gy))
        elif typ == "MOUNT_STATUS":
            gim.append((ts, m.pointing_a / 100.0, m.pointing_c / 100.0))
        elif typ == "CAMERA_IMAGE_CAPTURED":
            roll, pitch, yaw = quaternion_to_euler_deg(m.q)
            t = m.time_utc / 1e6 if m.time_utc > 1e15 else ts
            poses.append(ExecutedPose(t, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3,
                                      m.relative_alt / 1e3, yaw, pitch, roll,
                                      "tlog CAMERA_IMAGE_CAPTURED", f"image {m.image_index}"))
        elif typ == "CAMERA_FEEDBACK":
            t = m.time_usec / 1e6 if m.time_usec > 1e15 else ts
            poses.append(ExecutedPose(t, m.lat / 1e7, m.lng / 1e7, float(m.alt_msl),
                                      float(m.alt_rel), float(m.yaw), float(m.pitch),
                                      float(m.roll), "tlog CAMERA_FEEDBACK",
                                      f"image {m.img_idx - 1}"))
        elif typ == "CAMERA_TRIGGER":
            trig.append((ts, m.seq))
    track = _tlog_track(pos, att, gim, earth)
    for ts, seq in trig:  # trigger events carry no pose: look it up in the track
        p = track.pose_at(ts, "tlog CAMERA_TRIGGER + track", f"image {seq}") if track else None
        if p is not None:
            poses.append(p)
    return _finish(path, "tlog", poses, track, triggers_unmatched=bool(trig) and not poses)


def _tlog_track(pos, att, gim, earth) -> Track | None:
    if not pos:
        return None
    p = np.array(pos)
    a = np.array(att) if att else np.zeros((0, 4))
    g = np.array(gim) if gim else None
    return _track(p[:, 0], p[:, 1], p[:, 2], p[:, 3], p[:, 4], a[:, 0], a[:, 1], a[:, 2],
                  a[:, 3], *((g[:, 0], g[:, 1], g[:, 2]) if g is not None else (None,) * 3),
                  earth=earth)


def _finish(path: Path, kind: str, poses: list, track: Track | None, notes=(),
            triggers_unmatched: bool = False, track_expected: bool = True) -> PoseLog:
    """The PoseLog: poses in time order, the source's own ``notes`` after the general ones
    (no capture events; no position track, where a log should have had one)."""
    general = []
    if not poses:
        general.append("no capture events" + (" with a pose (triggers outside the track)"
                                              if triggers_unmatched else ""))
    if track is None and track_expected:
        general.append("no position track")
    poses = sorted(poses, key=lambda p: (p.t_unix_s is None, p.t_unix_s or 0.0))
    return PoseLog(Path(path), kind, tuple(poses), track, tuple(general) + tuple(notes))


# --- PX4 ULog ---------------------------------------------------------------------------
def read_ulog(path: Path) -> PoseLog:
    """Captures and track of a PX4 ULog; boot time -> UTC from the GPS topic."""
    from pyulog import ULog
    try:
        ulog = ULog(str(path))
    except Exception as exc:  # pyulog raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot read as a PX4 ULog ({exc})") from None
    topics = {}
    for d in ulog.data_list:
        if d.multi_id == 0:
            topics[d.name] = d.data
    notes = []
    to_utc = _ulog_clock(topics)
    if to_utc is None:
        notes.append("no GPS time: times are seconds since boot")
        to_utc = _boot_s
    track = _ulog_track(topics, to_utc)
    poses = []
    cap = topics.get("camera_capture")
    if cap is not None:
        gim = _ulog_gimbal(topics, to_utc)
        for k in range(len(cap["timestamp"])):
            t_log = float(to_utc(cap["timestamp"][k:k + 1])[0])
            t_utc = (cap["timestamp_utc"][k] / 1e6 if "timestamp_utc" in cap and
                     cap["timestamp_utc"][k] > 1e15 else t_log)
            roll, pitch, yaw = quaternion_to_euler_deg([cap[f"q[{i}]"][k] for i in range(4)])
            gp, gy = _sample_at(gim, t_log) if gim is not None else (float("nan"),) * 2
            az, el, cr = camera_attitude_deg(roll, pitch, yaw, gp, gy,
                                             gim is not None and gim[3])
            poses.append(ExecutedPose(t_utc, float(cap["lat"][k]), float(cap["lon"][k]),
                                      float(cap["alt"][k]), None, az, el, cr,
                                      "ulog camera_capture", f"image {int(cap['seq'][k])}"))
    return _finish(path, "ulog", poses, track, notes)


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


def _ulog_track(topics: dict, to_utc) -> Track | None:
    att = topics.get("vehicle_attitude")
    if att is not None:
        q = np.column_stack([att[f"q[{i}]"] for i in range(4)])
        eul = np.array([quaternion_to_euler_deg(r) for r in q]) if len(q) else np.zeros((0, 3))
        at = to_utc(att["timestamp"])
    else:
        eul, at = np.zeros((0, 3)), np.zeros(0)
    gim = _ulog_gimbal(topics, to_utc)
    gargs = (gim[0], gim[1], gim[2]) if gim is not None else (None, None, None)
    earth = gim is not None and gim[3]
    gp = topics.get("vehicle_global_position")
    if gp is not None and len(gp["timestamp"]):
        return _track(to_utc(gp["timestamp"]), gp["lat"], gp["lon"], gp["alt"], None, at,
                      eul[:, 0], eul[:, 1], eul[:, 2], *gargs, earth=earth)
    for name in ("vehicle_gps_position", "sensor_gps"):
        g = topics.get(name)
        if g is None or not len(g["timestamp"]):
            continue
        if "latitude_deg" in g:
            lat, lon, alt = g["latitude_deg"], g["longitude_deg"], g["altitude_msl_m"]
        else:  # older PX4: int32 degrees * 1e7, millimetres
            lat, lon, alt = g["lat"] / 1e7, g["lon"] / 1e7, g["alt"] / 1e3
        ok = (lat != 0) | (lon != 0)
        return _track(to_utc(g["timestamp"][ok]), lat[ok], lon[ok], alt[ok], None, at,
                      eul[:, 0], eul[:, 1], eul[:, 2], *gargs, earth=earth)
    lp = topics.get("vehicle_local_position")
    if lp is not None and "ref_lat" in lp:
        ok = lp["xy_global"].astype(bool) if "xy_global" in lp else np.ones(len(lp["x"]), bool)
        if ok.any():
            lat0, lon0 = float(lp["ref_lat"][ok][0]), float(lp["ref_lon"][ok][0])
            lat = lat0 + np.degrees(lp["x"][ok] / 6378137.0)
            lon = lon0 + np.degrees(lp["y"][ok] / (6378137.0 * math.cos(math.radians(lat0))))
            amsl = lp["ref_alt"][ok] - lp["z"][ok] if "ref_alt" in lp else None
            return _track(to_utc(lp["timestamp"][ok]), lat, lon, amsl, -lp["z"][ok], at,
                          eul[:, 0], eul[:, 1], eul[:, 2], *gargs, earth=earth)
    return None


def _sample_at(gim, t: float) -> tuple[float, float]:
    """Gimbal (pitch, yaw) at ``t``: the sample logged at that instant (PX4 logs one with
    each capture), else interpolated."""
    gt = gim[0]
    k = int(np.argmin(np.abs(gt - t)))
    if abs(gt[k] - t) < 1e-4:
        ks = np.flatnonzero(np.abs(gt - t) < 1e-4)[-1]  # the last one written
        return float(gim[1][ks]), float(gim[2][ks])
    return (float(_resample(gt, gim[1], np.array([t]))[0]),
            float(_resample(gt, gim[2], np.array([t]), angle=True)[0]))


def _ulog_gimbal(topics: dict, to_utc):
    """(t, pitch, yaw, yaw_earth) of the gimbal, or None when none was logged."""
    g = topics.get("gimbal_device_attitude_status")
    if g is None or not len(g["timestamp"]):
        return None
    q = np.column_stack([g[f"q[{i}]"] for i in range(4)])
    e = np.array([quaternion_to_euler_deg(r) for r in q])
    earth = bool(np.any(g["device_flags"].astype(int) & 16)) if "device_flags" in g else False
    return to_utc(g["timestamp"]), e[:, 1], e[:, 2], earth


# --- ArduPilot DataFlash ----------------------------------------------------------------
def gps_to_unix_s(week: int, ms_of_week: float) -> float:
    """GPS week + milliseconds of week -> UTC seconds since the epoch."""
    return (GPS_EPOCH + timedelta(weeks=int(week), milliseconds=float(ms_of_week))
            ).timestamp() - GPS_UTC_LEAP_S


def read_dataflash(path: Path) -> PoseLog:
    """Captures (CAM or TRIG with MNT) and track (POS, ATT, MNT) of a DataFlash log."""
    import contextlib
    import io

    from pymavlink import DFReader
    if path.read_bytes()[:3] != b"\xa3\x95\x80":
        raise InputFileError(f"{path}: not an ArduPilot DataFlash log (it does not start "
                             f"with the A3 95 FMT record)")
    quiet = io.StringIO()  # DFReader prints a line per damaged byte; keep the console clean
    try:
        with contextlib.redirect_stdout(quiet):
            df = DFReader.DFReader_binary(str(path), zero_time_base=True)
    except Exception as exc:  # DFReader raises bare exceptions for bad files
        raise InputFileError(f"{path}: cannot read as an ArduPilot DataFlash log "
                             f"({exc})") from None
    gps, pos, att, mnt, cams = [], [], [], [], []
    last_mnt = None  # the mount as last logged before each capture, in file order
    while True:
        try:
            with contextlib.redirect_stdout(quiet):
                m = df.recv_match(type=["GPS", "POS", "ATT", "MNT", "CAM", "TRIG"])
        except Exception:  # a truncated record ends a partial log
            break
        if m is None:
            break
        typ = m.get_type()
        if typ == "GPS" and m.GWk > 0:
            gps.append((m.TimeUS / 1e6, gps_to_unix_s(m.GWk, m.GMS)))
        elif typ == "POS":
            pos.append((m.TimeUS / 1e6, m.Lat, m.Lng, m.Alt, m.RelHomeAlt))
        elif typ == "ATT":
            att.append((m.TimeUS / 1e6, m.Roll, m.Pitch, m.Yaw))
        elif typ == "MNT":
            mnt.append((m.TimeUS / 1e6, m.Pitch, m.YawE))
            last_mnt = mnt[-1]
        elif typ in ("CAM", "TRIG"):
            cams.append((typ, m, last_mnt))
    notes = []
    if gps:
        g = np.array(gps)
        off = float(np.median(g[:, 1] - g[:, 0]))
    else:
        off = 0.0
        notes.append("no GPS time: times are seconds since boot")
    mn = np.array(mnt) if mnt else None
    poses = []
    for typ, m, at_shutter in cams:
        t = gps_to_unix_s(m.GPSWeek, m.GPSTime) if m.GPSWeek > 0 else m.TimeUS / 1e6 + off
        if at_shutter is not None and abs(at_shutter[0] - m.TimeUS / 1e6) <= 1.0:
            gp, gy = at_shutter[1], at_shutter[2]  # the mount logged last before the photo
        else:
            gp, gy = float("nan"), float("nan")
        az, el, roll = camera_attitude_deg(m.R, m.P, m.Y, gp, gy, gimbal_yaw_earth=True)
        poses.append(ExecutedPose(t, float(m.Lat), float(m.Lng), float(m.Alt),
                                  float(m.RelAlt), az, el, roll,
                                  f"dataflash {typ}" + (" + MNT" if mn is not None else ""),
                                  f"image {int(m.Img) - 1}"))
    track = None
    if pos:
        p = np.array(pos)
        a = np.array(att) if att else np.zeros((0, 4))
        track = _track(p[:, 0] + off, p[:, 1], p[:, 2], p[:, 3], p[:, 4], a[:, 0] + off,
                       a[:, 1], a[:, 2], a[:, 3],
                       *((mn[:, 0] + off, mn[:, 1], mn[:, 2]) if mn is not None else (None,) * 3),
                       earth=True)
    return _finish(path, "dataflash", poses, track, notes)


# --- photos -----------------------------------------------------------------------------
_STAMP = re.compile(r"(\d{14})(\d{2})?Z")


def photo_time_s(path: Path, exif: dict) -> tuple[float | None, bool]:
    """(seconds since the epoch, is_utc) of a photo.

    A file name holding a UTC stamp ``YYYYmmddHHMMSS[cc]Z`` (as CanberraUAV's camera
    names its frames) wins; else EXIF DateTimeOriginal + SubSecTimeOriginal, in UTC when
    OffsetTimeOriginal is given, else camera-clock time (the clock offset corrects it).
    """
    m = _STAMP.search(path.stem)
    if m:
        t = datetime.strptime(m.group(1), "%Y%m%d%H%M%S").replace(tzinfo=timezone.utc)
        return t.timestamp() + (int(m.group(2)) / 100.0 if m.group(2) else 0.0), True
    dt = exif.get("DateTimeOriginal") or exif.get("DateTime")
    if not dt:
        return None, False
    try:
        t = datetime.strptime(str(dt).strip("\x00 "), "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None, False
    sub = str(exif.get("SubsecTimeOriginal") or "").strip("\x00 ")
    frac = float("0." + sub) if sub.isdigit() else 0.0
    off = str(exif.get("OffsetTimeOriginal") or "").strip("\x00 ")
    mo = re.fullmatch(r"([+-])(\d\d):(\d\d)", off)
    if mo:
        sign = 1 if mo.group(1) == "+" else -1
        tz = timezone(sign * timedelta(hours=int(mo.group(2)), minutes=int(mo.group(3))))
        return t.replace(tzinfo=tz).timestamp() + frac, True
    return t.replace(tzinfo=timezone.utc).timestamp() + frac, False


def _dms(v, ref) -> float | None:
    try:
        d, m, s = (float(x) for x in v)
    except (TypeError, ValueError):
        return None
    x = d + m / 60.0 + s / 3600.0
    return -x if str(ref).strip("\x00 ").upper() in ("S", "W") else x


def _xmp_fields(xmp: str) -> dict[str, str]:
    """drone-dji:Key="value" attributes (or elements) of an XMP packet."""
    out = dict(re.findall(r'drone-dji:(\w+)="([^"]*)"', xmp))
    out.update(re.findall(r"<drone-dji:(\w+)>([^<]*)</drone-dji:\1>", xmp))
    return out


def read_photo_tags(path: Path) -> dict:
    """EXIF (named), GPS and DJI XMP tags of one photo."""
    from PIL import ExifTags, Image, UnidentifiedImageError
    try:
        with Image.open(path) as im:
            exif = im.getexif()
            named = {ExifTags.TAGS.get(k, str(k)): v for k, v in exif.items()}
            named.update({ExifTags.TAGS.get(k, str(k)): v
                          for k, v in exif.get_ifd(ExifTags.IFD.Exif).items()})
            gps = {ExifTags.GPSTAGS.get(k, str(k)): v
                   for k, v in exif.get_ifd(ExifTags.IFD.GPSInfo).items()}
            xmp = im.info.get("xmp") or im.info.get("XML:com.adobe.xmp") or b""
            if not xmp and hasattr(im, "tag_v2"):
                xmp = im.tag_v2.get(700, b"")  # TIFF XMLPacket
            size = im.size
    except (OSError, UnidentifiedImageError) as exc:
        raise InputFileError(f"{path}: cannot read as a photo ({exc})") from None
    if isinstance(xmp, bytes):
        xmp = xmp.decode("utf-8", "replace")
    if not gps or "DateTimeOriginal" not in named:
        # GDAL-written TIFFs keep EXIF as GDAL metadata (tag 42112), which Pillow skips.
        g_exif, g_gps = _gdal_exif(path)
        named = {**g_exif, **named}
        gps = gps or g_gps
    return {"exif": named, "gps": gps, "xmp": _xmp_fields(str(xmp)), "size_px": size}


def _gdal_exif(path: Path) -> tuple[dict, dict]:
    """EXIF and GPS tags as GDAL reports them (``EXIF_GPSLatitude`` = "(24) (40) (49.0)")."""
    import warnings

    import rasterio
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # photos carry no geotransform
            with rasterio.open(path) as src:
                tags = src.tags()
    except rasterio.errors.RasterioError:
        return {}, {}
    exif, gps = {}, {}
    for k, v in tags.items():
        if not k.startswith("EXIF_"):
            continue
        name = k[5:]
        nums = re.findall(r"\(([-+0-9.eE]+)\)", v)
        val = tuple(float(x) for x in nums) if nums else v
        if isinstance(val, tuple) and len(val) == 1:
            val = val[0]
        if name.startswith("GPS"):
            if name == "GPSAltitudeRef":
                val = 1 if v.strip() in ("0x01", "1") else 0
            gps[name] = val
        else:
            exif[name] = val
    return exif, gps


def _f(d: dict, key: str) -> float | None:
    try:
        v = float(str(d[key]).strip())
    except (KeyError, ValueError):
        return None
    return v if math.isfinite(v) else None


def photo_pose(path: Path, clock_offset_s: float = 0.0) -> tuple[ExecutedPose | None, float | None]:
    """(pose from the photo's own tags or None, the photo's UTC time or None)."""
    tags = read_photo_tags(path)
    exif, gps, xmp = tags["exif"], tags["gps"], tags["xmp"]
    t, is_utc = photo_time_s(path, exif)
    if t is not None and not is_utc:
        t += clock_offset_s
    lat = _dms(gps.get("GPSLatitude"), gps.get("GPSLatitudeRef", "N"))
    lon = _dms(gps.get("GPSLongitude"), gps.get("GPSLongitudeRef", "E"))
    if lat is None or lon is None:
        lat, lon = _f(xmp, "GpsLatitude"), _f(xmp, "GpsLongtitude") or _f(xmp, "GpsLongitude")
    if lat is None or lon is None or (lat == 0 and lon == 0):
        return None, t
    amsl = _f(xmp, "AbsoluteAltitude")
    if amsl is None and "GPSAltitude" in gps:
        amsl = float(gps["GPSAltitude"])
        ref = gps.get("GPSAltitudeRef", b"\x00")
        if ref in (1, b"\x01"):
            amsl = -amsl
    rel = _f(xmp, "RelativeAltitude")
    gp, gy, gr = _f(xmp, "GimbalPitchDegree"), _f(xmp, "GimbalYawDegree"), \
        _f(xmp, "GimbalRollDegree")
    fr, fp, fy = (_f(xmp, "FlightRollDegree") or 0.0, _f(xmp, "FlightPitchDegree") or 0.0,
                  _f(xmp, "FlightYawDegree"))
    if gp is not None and gy is not None:  # DJI gimbal angles are earth-frame
        az, el, roll, src = gy % 360.0, gp, gr or 0.0, "photo EXIF+XMP gimbal"
    elif fy is not None:
        az, el, roll = camera_attitude_deg(fr, fp, fy)
        src = "photo EXIF+XMP flight (fixed nadir camera)"
    else:
        dirn = _f(gps, "GPSImgDirection")
        az, el, roll = (dirn or 0.0) % 360.0, -90.0, 0.0
        src = "photo EXIF (nadir assumed)"
    return ExecutedPose(t, lat, lon, amsl, rel, az, el, roll, src, path.name), t


def list_photos(folder: Path) -> list[Path]:
    return sorted(p for p in Path(folder).iterdir()
                  if p.is_file() and p.suffix.lower() in PHOTO_SUFFIXES)


def read_photos(folder: Path, clock_offset_s: float = 0.0,
                log: PoseLog | None = None) -> PoseLog:
    """Poses of a folder of photos; with ``log``, each photo's time is looked up in its
    track (the log is the authority on position and attitude, as a geotagger takes it)."""
    photos = list_photos(folder)
    if not photos:
        raise NoPoseError(f"{folder}: no photos (looked for {', '.join(PHOTO_SUFFIXES)})")
    poses, notes = [], []
    track = log.track if log is not None else None
    if log is not None and track is None:
        raise NoPoseError(f"{log.path}: no position track to match the photos of {folder} to")
    for p in photos:
        own, t = photo_pose(p, clock_offset_s)
        if track is not None:
            if t is None:
                notes.append(f"{p.name}: no capture time")
                continue
            got = track.pose_at(t, f"photo time + {log.kind} track", p.name)
            if got is None:
                lo, hi = track.span_s
                notes.append(f"{p.name}: time {_iso(t)} outside the log ({_iso(lo)} to "
                             f"{_iso(hi)}); try --clock-offset-s")
                continue
            if own is not None and "gimbal" in own.source:
                # the photo knows its gimbal: keep its camera angles, the log's position
                got = replace(got, azimuth_deg=own.azimuth_deg, elevation_deg=own.elevation_deg,
                              roll_deg=own.roll_deg, source=got.source + " + photo gimbal")
            poses.append(got)
        elif own is not None:
            poses.append(own)
        else:
            notes.append(f"{p.name}: no GPS position in its tags")
    kind = "photos" if log is None else f"photos+{log.kind}"
    return _finish(Path(folder), kind, poses, track, notes, track_expected=log is not None)


def _iso(t: float) -> str:
    return datetime.fromtimestamp(t, tz=timezone.utc).isoformat(timespec="seconds")


# --- dispatch ---------------------------------------------------------------------------
def read_log(path: Path) -> PoseLog:
    """A log file by its type (suffix, then content)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: log file not found")
    head = path.read_bytes()[:16]
    suffix = path.suffix.lower()
    if head.startswith(b"ULog") or suffix == ".ulg":
        return read_ulog(path)
    if head[:2] == b"\xa3\x95" or suffix in (".bin", ".log"):
        return read_dataflash(path)
    if suffix == ".tlog":
        return read_tlog(path)
    raise InputFileError(f"{path}: unknown log type {suffix!r}: use .ulg (PX4), .tlog "
                         f"(MAVLink) or .bin (ArduPilot DataFlash), or a folder of photos")


def read_source(source: str | Path, photos: str | Path | None = None,
                clock_offset_s: float = 0.0) -> PoseLog:
    """Executed poses from a log, a folder of photos, or a log paired with photos."""
    source = Path(source)
    if source.is_dir():
        if photos is not None:
            raise InputFileError(f"{source}: a folder of photos needs no --photos; give a "
                                 f"log file as SOURCE to pair it with {photos}")
        return read_photos(source, clock_offset_s)
    if source.is_file() and source.suffix.lower() in PHOTO_SUFFIXES:
        pose, _ = photo_pose(source, clock_offset_s)
        return _finish(source, "photo", [pose] if pose else [], None, track_expected=False)
    log = read_log(source)
    if photos is not None:
        if not Path(photos).is_dir():
            raise InputFileError(f"--photos {photos}: not a folder")
        return read_photos(Path(photos), clock_offset_s, log)
    return log


def fill_altitudes(poses: list[ExecutedPose], home_alt_amsl_m: float) -> list[ExecutedPose]:
    """Each pose with both altitudes: AMSL from above-home and the other way round."""
    out = []
    for p in poses:
        amsl, rel = p.alt_amsl_m, p.alt_rel_m
        if amsl is None and rel is not None:
            amsl = rel + home_alt_amsl_m
        if rel is None and amsl is not None:
            rel = amsl - home_alt_amsl_m
        out.append(replace(p, alt_amsl_m=amsl, alt_rel_m=rel))
    return out
