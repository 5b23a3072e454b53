"""The flight record, written as it happens and flushed line by line.

``DIR/flight/captures.jsonl`` (one line per photo), ``track.jsonl`` (pose at telemetry
rate), ``events.jsonl`` (mode changes, warnings, faults) and the raw MAVLink stream as
``mavlink.tlog`` (each packet behind its 8-byte big-endian microsecond timestamp, as
MAVProxy and QGroundControl write tlogs). A crash or a lost link keeps everything already
received.

:class:`LinkRecorder` listens to a MAVLink link (the ground-station port that PX4 SITL
and the built-in SITL send to) in a thread and feeds the record: it sees every
CAMERA_IMAGE_CAPTURED / CAMERA_FEEDBACK as it arrives, so no photo is lost to MAVSDK's
camera plugin discovering the camera late.
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from mission.frames import LocalFrame


def _utc(t_unix_s: float) -> str:
    return datetime.fromtimestamp(t_unix_s, tz=timezone.utc).isoformat(timespec="milliseconds")


def quaternion_to_euler_deg(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) degrees of a NED (w, x, y, z) quaternion (Z-Y-X order)."""
    w, x, y, z = (float(v) for v in q)
    sinp = 2 * (w * y - z * x)
    if abs(sinp) > 1 - 1e-7:
        # Gimbal lock (straight up or down): only yaw -/+ roll is defined; give it all to
        # yaw, as a camera looking straight down has no roll of its own.
        pitch = math.copysign(90.0, sinp)
        yaw = -math.copysign(2.0, sinp) * math.atan2(x, w)
        return 0.0, pitch, math.degrees(yaw) % 360.0
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(sinp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0


class FlightRecord:
    """Append-only JSONL files plus the tlog, flushed after every write."""

    def __init__(self, folder: Path, frame: LocalFrame, home_alt_amsl_m: float):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.frame = frame
        self.home_alt_amsl_m = home_alt_amsl_m
        self._files = {name: open(self.folder / f"{name}.jsonl", "w", encoding="utf-8")
                       for name in ("captures", "track", "events")}
        self._tlog = open(self.folder / "mavlink.tlog", "wb")
        self._lock = threading.Lock()
        self.captures: list[dict] = []
        self.listeners: list = []  # callables(kind, record): MQTT, Rerun, console

    def _write(self, name: str, rec: dict) -> None:
        with self._lock:
            f = self._files[name]
            f.write(json.dumps(rec) + "\n")
            f.flush()
        for fn in self.listeners:
            fn(name, rec)

    def tlog(self, raw: bytes, t_unix_s: float | None = None) -> None:
        t = time.time() if t_unix_s is None else t_unix_s
        with self._lock:
            self._tlog.write(struct.pack(">Q", int(t * 1e6)) + raw)
            self._tlog.flush()

    def capture(self, image_index: int, lat_deg: float, lon_deg: float, alt_amsl_m: float,
                azimuth_deg: float, elevation_deg: float, roll_deg: float, source: str,
                t_unix_s: float, planned_index: int | None = None) -> dict:
        e, n = self.frame.lonlat2enu(lon_deg, lat_deg)
        rec = {"image_index": int(image_index), "planned_index": planned_index,
               "time_utc": _utc(t_unix_s), "lat_deg": lat_deg, "lon_deg": lon_deg,
               "alt_amsl_m": round(alt_amsl_m, 3),
               "alt_rel_m": round(alt_amsl_m - self.home_alt_amsl_m, 3),
               "east_m": round(float(e), 3), "north_m": round(float(n), 3),
               "up_m": round(alt_amsl_m, 3), "azimuth_deg": round(azimuth_deg % 360.0, 3),
               "elevation_deg": round(elevation_deg, 3), "roll_deg": round(roll_deg, 3),
               "source": source}
        self.captures.append(rec)
        self._write("captures", rec)
        return rec

    def track(self, rec: dict) -> None:
        self._write("track", rec)

    def event(self, kind: str, text: str, **extra) -> None:
        self._write("events", {"time_utc": _utc(time.time()), "kind": kind, "text": text,
                               **extra})

    def close(self) -> None:
        with self._lock:
            for f in self._files.values():
                f.close()
            self._tlog.close()


class LinkRecorder:
    """Listen to ``url`` (pymavlink syntax, e.g. ``udpin:127.0.0.1:14550``) in a thread."""

    def __init__(self, url: str, record: FlightRecord):
        from pymavlink import mavutil
        self.record = record
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=191,
                                               dialect="ardupilotmega")
        self.last_rx = time.monotonic()
        self.heard = threading.Event()
        self._stop = threading.Event()
        self._mode = None
        self._pos = None
        self._att = None
        self._thread = threading.Thread(target=self._run, name="fly-plan-recorder",
                                        daemon=True)
        self.photos = 0
        self.battery_percent = None

    def start(self) -> "LinkRecorder":
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self.conn.close()

    @property
    def silence_s(self) -> float:
        return time.monotonic() - self.last_rx

    def _run(self) -> None:
        last_track = 0.0
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() != 1:
                continue
            self.last_rx = time.monotonic()
            self.heard.set()
            now = time.time()
            self.record.tlog(msg.get_msgbuf(), now)
            t = msg.get_type()
            if t == "CAMERA_IMAGE_CAPTURED":
                roll, pitch, yaw = quaternion_to_euler_deg(msg.q)
                self.record.capture(msg.image_index, msg.lat / 1e7, msg.lon / 1e7,
                                    msg.alt / 1000.0, yaw, pitch, roll,
                                    "CAMERA_IMAGE_CAPTURED", msg.time_utc / 1e6 or now)
                self.photos += 1
            elif t == "CAMERA_FEEDBACK":
                self.record.capture(msg.img_idx - 1, msg.lat / 1e7, msg.lng / 1e7, msg.alt_msl,
                                    msg.yaw, msg.pitch, msg.roll, "CAMERA_FEEDBACK", now)
                self.photos += 1
            elif t == "GLOBAL_POSITION_INT":
                self._pos = msg
            elif t == "ATTITUDE":
                self._att = msg
            elif t == "SYS_STATUS":
                self.battery_percent = msg.battery_remaining
            elif t == "HEARTBEAT":
                mode = (msg.base_mode & 128, msg.custom_mode)
                if mode != self._mode:
                    self._mode = mode
                    self.record.event("mode", f"custom_mode {msg.custom_mode}, "
                                      f"{'armed' if msg.base_mode & 128 else 'disarmed'}",
                                      custom_mode=msg.custom_mode,
                                      armed=bool(msg.base_mode & 128))
            elif t == "STATUSTEXT":
                self.record.event("statustext", msg.text, severity=msg.severity)
            if self._pos is not None and self._att is not None and now - last_track >= 0.2:
                last_track = now
                p = self._pos
                e, n = self.record.frame.lonlat2enu(p.lon / 1e7, p.lat / 1e7)
                self.record.track({
                    "time_utc": _utc(now), "lat_deg": p.lat / 1e7, "lon_deg": p.lon / 1e7,
                    "alt_amsl_m": p.alt / 1000.0, "alt_rel_m": p.relative_alt / 1000.0,
                    "east_m": round(float(e), 3), "north_m": round(float(n), 3),
                    "roll_deg": round(math.degrees(self._att.roll), 2),
                    "pitch_deg": round(math.degrees(self._att.pitch), 2),
                    "yaw_deg": round(math.degrees(self._att.yaw) % 360.0, 2),
                    "speed_m_s": round(float(np.hypot(p.vx, p.vy)) / 100.0, 2)})


def read_captures(path: str | Path) -> list[dict]:
    """The lines of a captures.jsonl (a truncated last line is ignored)."""
    out = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return out
