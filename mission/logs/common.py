"""What every reader shares: the pose, track and log types, attitude rules, clocks.

Camera attitude: azimuth compass degrees from true north, elevation -90 nadir, roll.
Altitudes: ``alt_amsl_m`` where the source gives an altitude above mean sea level,
``alt_rel_m`` above home where it gives that; :func:`fill_altitudes` fills one from the
other with the home altitude.
"""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from mission.errors import MissionError

SAME_ATTITUDE_DEG = 5.0  # a reported attitude this close to the vehicle's is the vehicle's
FIXED_CAMERA_NOTE = ("no gimbal attitude logged: a fixed nadir camera is assumed (fixed to the "
                     "body, looking straight down)")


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
        return None if self.t_unix_s is None else iso_utc(self.t_unix_s, "milliseconds")

    def to_json(self) -> dict:
        """The pose as the re-score's JSON lists it."""
        return {"time_utc": self.time_utc, "lat_deg": self.lat_deg, "lon_deg": self.lon_deg,
                "alt_amsl_m": _round(self.alt_amsl_m, 3), "alt_rel_m": _round(self.alt_rel_m, 3),
                "azimuth_deg": round(self.azimuth_deg % 360.0, 3),
                "elevation_deg": round(self.elevation_deg, 3), "roll_deg": round(self.roll_deg, 3),
                "source": self.source, "name": self.name}


def _round(x, nd):
    return None if x is None else round(float(x), nd)


def iso_utc(t_unix_s: float, timespec: str = "seconds") -> str:
    return datetime.fromtimestamp(t_unix_s, tz=timezone.utc).isoformat(timespec=timespec)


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

    def describe(self) -> str:
        """One phrase: how many samples, how long, when and where it starts."""
        lo, hi = self.span_s
        return (f"a vehicle track of {len(self)} samples over {hi - lo:.1f} s "
                f"({iso_utc(lo)} to {iso_utc(hi)}, starting at {self.lat_deg[0]:.6f}, "
                f"{self.lon_deg[0]:.6f})")

    def _bracket(self, t_unix_s: float, max_gap_s: float) -> tuple[int, int] | None:
        t = self.t_unix_s
        if len(t) == 0 or not t[0] <= t_unix_s <= t[-1]:
            return None
        k = int(np.searchsorted(t, t_unix_s))
        lo, hi = max(k - 1, 0), min(k, len(t) - 1)
        return None if t[hi] - t[lo] > max_gap_s else (lo, hi)

    def pose_at(self, t_unix_s: float, source: str, name: str = "",
                max_gap_s: float = 2.0) -> ExecutedPose | None:
        """The interpolated pose at a time; None outside the track or across a gap in it."""
        b = self._bracket(t_unix_s, max_gap_s)
        if b is None:
            return None
        t, (lo, hi) = self.t_unix_s, b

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
    """What one source gave: capture poses, the vehicle track (or None) and notes.

    ``console``: the notes a user should see while the command runs (warnings of the
    readers underneath, files skipped, a folder's summary); they are also in ``notes``.
    """

    path: Path
    kind: str
    poses: tuple[ExecutedPose, ...]
    track: Track | None = None
    notes: tuple[str, ...] = field(default=())
    console: tuple[str, ...] = field(default=())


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


def same_attitude(a_rpy, b_rpy, tol_deg: float = SAME_ATTITUDE_DEG) -> bool:
    """Whether two (roll, pitch, yaw) attitudes agree within ``tol_deg`` on every axis."""
    dr, dp = abs(a_rpy[0] - b_rpy[0]), abs(a_rpy[1] - b_rpy[1])
    dy = abs((a_rpy[2] - b_rpy[2] + 180.0) % 360.0 - 180.0)
    return max(dr, dp, dy) <= tol_deg


@dataclass(frozen=True)
class Attitudes:
    """A logged attitude series (t, roll, pitch, yaw in degrees), for look-ups by time."""

    t_s: np.ndarray
    rpy_deg: np.ndarray  # (k, 3)

    def near(self, t_s: float, window_s: float = 1.0) -> list[tuple[float, float, float]]:
        """The samples just before and after ``t_s`` (within the window)."""
        k = int(np.searchsorted(self.t_s, t_s, side="right"))
        out = []
        for j in (k - 1, k):
            if 0 <= j < len(self.t_s) and abs(self.t_s[j] - t_s) <= window_s:
                out.append(tuple(float(x) for x in self.rpy_deg[j]))
        return out


def reported_camera_attitude(rpy_deg, vehicle: Attitudes | None, t_s: float, gimbal,
                             default_is_vehicle: bool, gimbal_first: bool = False
                             ) -> tuple[tuple[float, float, float], str]:
    """((azimuth, elevation, roll), how) of an attitude a capture message reports.

    PX4's ``camera_capture.q`` (and CAMERA_IMAGE_CAPTURED) is the camera's attitude when a
    gimbal reported one within the last second (the gimbal's own, or heading x gimbal in
    follow mode: either way its pitch is the gimbal's), else the vehicle's (PX4
    src/modules/camera_feedback); ArduPilot's CAMERA_FEEDBACK, the built-in simulator's
    ``camera_capture`` and older autopilots give the vehicle's. So: an attitude equal to
    the vehicle's logged within a second of the shutter is the vehicle's (composed with
    ``gimbal`` (pitch, yaw, yaw_earth) where one is known, else a camera fixed to the
    body), any other the camera's; one whose pitch is the gimbal's at the shutter is the
    camera's, any other the vehicle's. ``gimbal_first``: which test is asked first, where
    both can be (a ULog holds the gimbal topic PX4 itself read, a tlog only the gimbal
    telemetry of a few hertz); with neither, ``default_is_vehicle`` decides.
    """
    roll, pitch, yaw = rpy_deg
    near = vehicle.near(t_s) if vehicle is not None else []
    has_gimbal = gimbal is not None and math.isfinite(gimbal[0])
    by_gimbal = abs(pitch - gimbal[0]) > SAME_ATTITUDE_DEG if has_gimbal else None
    by_vehicle = any(same_attitude(rpy_deg, v) for v in near) if near else None
    order = (by_gimbal, by_vehicle) if gimbal_first else (by_vehicle, by_gimbal)
    is_vehicle = next((x for x in order if x is not None), default_is_vehicle)
    if not is_vehicle:
        return (yaw % 360.0, pitch, roll), "camera"
    if has_gimbal:
        return camera_attitude_deg(roll, pitch, yaw, *gimbal), "vehicle + gimbal"
    return camera_attitude_deg(roll, pitch, yaw), "vehicle, fixed camera"


# --- tracks -----------------------------------------------------------------------------
def nan_array(k: int) -> np.ndarray:
    return np.full(k, np.nan)


def resample(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, angle: bool = False,
             max_gap_s: float = 2.0) -> np.ndarray:
    """``values`` (at ``t_src``) at times ``t``; NaN where no sample lies within the gap."""
    out = nan_array(len(t))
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


def make_track(t, lat, lon, amsl, rel, att_t, roll, pitch, yaw, gim_t=None, gim_pitch=None,
               gim_yaw=None, earth=False) -> Track | None:
    """A Track on the position samples' times with attitude and gimbal resampled onto it."""
    t = np.asarray(t, float)
    if len(t) == 0:
        return None
    order = np.argsort(t, kind="stable")
    t = t[order]

    def pick(a):
        return nan_array(len(t)) if a is None else np.asarray(a, float)[order]
    att_t = np.asarray(att_t, float)
    g = (resample(gim_t, gim_pitch, t), resample(gim_t, gim_yaw, t, angle=True)) \
        if gim_t is not None and len(gim_t) else (nan_array(len(t)), nan_array(len(t)))
    return Track(t, pick(lat), pick(lon), pick(amsl), pick(rel),
                 resample(att_t, roll, t), resample(att_t, pitch, t),
                 resample(att_t, yaw, t, angle=True), g[0], g[1], earth)


def finish(path: Path, kind: str, poses: list, track: Track | None, notes=(),
           no_capture_why: str = "", track_expected: bool = True,
           console=()) -> PoseLog:
    """The PoseLog: poses in time order, the general notes (no capture events and why,
    with what the log does hold; no position track where a log should have one) before
    the source's own ``notes``."""
    general = []
    if not poses:
        general.append("no capture events")
        holds = f"the log holds {track.describe()}" if track is not None and len(track) \
            else ""
        why = "; ".join(x for x in (no_capture_why, holds) if x)
        if why:
            general.append(why)
    if track is None and track_expected:
        general.append("no position track")
    poses = sorted(poses, key=lambda p: (p.t_unix_s is None, p.t_unix_s or 0.0))
    return PoseLog(Path(path), kind, tuple(poses), track, tuple(general) + tuple(notes),
                   tuple(console))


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


# --- clocks and the readers underneath ---------------------------------------------------
class Captured:
    """What a third-party reader printed (pyulog and DFReader print to stdout and stderr),
    kept off stdout so that ``--json`` stays JSON; :meth:`warnings` gives it back as notes,
    which the caller shows on stderr."""

    def __init__(self, who: str):
        self.who, self.buf = who, io.StringIO()

    @contextlib.contextmanager
    def quiet(self):
        with contextlib.redirect_stdout(self.buf), contextlib.redirect_stderr(self.buf):
            yield

    def warnings(self, most: int = 3) -> list[str]:
        """Distinct lines, the first ``most`` of them, and how many more there were."""
        lines = list(dict.fromkeys(x.strip() for x in self.buf.getvalue().splitlines()
                                   if x.strip()))
        out = [f"{self.who}: {x}" for x in lines[:most]]
        if len(lines) > most:
            out.append(f"{self.who}: {len(lines) - most} more distinct warnings")
        return out


def ends_early_note(t_end_s: float, what: str = "the last whole record") -> str:
    return (f"log ends early at t = {t_end_s:.1f} s (boot time of {what}): the file stops "
            f"in the middle of a record, so the flight after that is missing")
