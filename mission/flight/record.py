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

from mission.flight.errors import FlightError, Interrupted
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

    def __init__(self, folder: Path, frame: LocalFrame, home_alt_amsl_m: float,
                 append: bool = False):
        """``append``: go on with the record in ``folder`` (a resumed run): its captures
        are kept, and the new ones numbered after them (a restarted camera counts from 0
        again)."""
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.frame = frame
        self.home_alt_amsl_m = home_alt_amsl_m
        caps = self.folder / "captures.jsonl"
        self.captures: list[dict] = read_captures(caps) if append and caps.is_file() else []
        self.index_offset = 1 + max((c["image_index"] for c in self.captures), default=-1)
        mode = "a" if append else "w"
        if append and self.captures:  # a line cut short by a crash would join the next one
            caps.write_text("".join(json.dumps(c) + "\n" for c in self.captures))
        self._files = {name: open(self.folder / f"{name}.jsonl", mode, encoding="utf-8")
                       for name in ("captures", "track", "events")}
        self._tlog = open(self.folder / "mavlink.tlog", mode + "b")
        self._lock = threading.Lock()
        self.listeners: list = []  # callables(kind, record): MQTT, Rerun, console

    def _write(self, name: str, rec: dict) -> None:
        with self._lock:
            f = self._files[name]
            f.write(json.dumps(rec) + "\n")
            f.flush()
        for fn in self.listeners:
            fn(name, rec)

    def sort_captures(self) -> None:
        """Put the captures in image order, in memory and on disk (after photos recovered
        from the vehicle's log were appended): the i-th record is the i-th photo taken."""
        from mission.files.atomic import write_text_atomic
        with self._lock:
            self.captures.sort(key=lambda r: r["image_index"])
            path = self.folder / "captures.jsonl"
            self._files["captures"].close()
            write_text_atomic(path, "".join(json.dumps(r) + "\n" for r in self.captures))
            self._files["captures"] = open(path, "a", encoding="utf-8")

    def tlog(self, raw: bytes, t_unix_s: float | None = None) -> None:
        t = time.time() if t_unix_s is None else t_unix_s
        with self._lock:
            self._tlog.write(struct.pack(">Q", int(t * 1e6)) + raw)
            self._tlog.flush()

    def capture(self, image_index: int, lat_deg: float, lon_deg: float, alt_amsl_m: float,
                azimuth_deg: float, elevation_deg: float, roll_deg: float, source: str,
                t_unix_s: float, planned_index: int | None = None, mount_limits=(),
                vehicle_rpy_deg=None) -> dict:
        """One photo. ``mount_limits``: what kept the camera off its demand (a servo at
        its limit, roll not stabilised); ``vehicle_rpy_deg``: the airframe's attitude then
        (the re-score says why a photo missed its planned direction)."""
        e, n = self.frame.lonlat2enu(lon_deg, lat_deg)
        rec = {"image_index": int(image_index) + self.index_offset,
               "planned_index": planned_index,
               "time_utc": _utc(t_unix_s), "lat_deg": lat_deg, "lon_deg": lon_deg,
               "alt_amsl_m": round(alt_amsl_m, 3),
               "alt_rel_m": round(alt_amsl_m - self.home_alt_amsl_m, 3),
               "east_m": round(float(e), 3), "north_m": round(float(n), 3),
               "up_m": round(alt_amsl_m, 3), "azimuth_deg": round(azimuth_deg % 360.0, 3),
               "elevation_deg": round(elevation_deg, 3), "roll_deg": round(roll_deg, 3),
               "source": source}
        if mount_limits:
            rec["mount_limits"] = list(mount_limits)
        if vehicle_rpy_deg is not None:
            rec["vehicle_rpy_deg"] = [round(float(x), 2) for x in vehicle_rpy_deg]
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


class VehicleState:
    """What the vehicle last said about itself, one field per confirmation we wait for."""

    def __init__(self):
        self.sysid: int | None = None
        self.autopilot: int | None = None  # MAV_AUTOPILOT of the vehicle's heartbeat
        self.armed = False
        self.custom_mode: int | None = None
        self.landed_state: int | None = None  # MAV_LANDED_STATE (1 ground, 2 air, ...)
        self.relative_alt_m: float | None = None
        self.mission_seq: int | None = None
        self.mission_total: int | None = None
        self.mission_state: int | None = None  # MISSION_STATE (1 none ... 5 complete)
        self.reached: int | None = None
        self.statustexts: list[str] = []
        # (monotonic time, severity, text) of the last STATUSTEXTs: a failsafe's reason is
        # the text the autopilot sent around its mode change
        self.statustext_log: list[tuple[float, int, str]] = []
        self.mode_changed_at: float | None = None  # monotonic time of the last change
        self.commanded_mode: int | None = None  # the last mode fly-plan itself commanded
        self.heartbeats = 0
        self.mission_currents = 0  # MISSION_CURRENT messages so far (to wait for a fresh one)


def _gimbal_from(msg) -> tuple[float, float, bool] | None:
    """(pitch, yaw, yaw is earth-framed) degrees of a MOUNT_STATUS or
    GIMBAL_DEVICE_ATTITUDE_STATUS; the yaw is from the nose unless the status says north
    (GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME 64, or the older YAW_LOCK 16 without
    YAW_IN_VEHICLE_FRAME 32)."""
    if msg.get_type() == "MOUNT_STATUS":
        return msg.pointing_a / 100.0, msg.pointing_c / 100.0, False
    _, pitch, yaw = quaternion_to_euler_deg(msg.q)
    if not (math.isfinite(pitch) and math.isfinite(yaw)):
        return None
    flags = int(msg.flags)
    earth = bool(flags & 64) or (bool(flags & 16) and not flags & 32)
    return pitch, (yaw if earth else (yaw + 180.0) % 360.0 - 180.0), earth


def _mount_rpy(msg) -> tuple[float, float, float]:
    """(roll, pitch, yaw) degrees a MOUNT_STATUS or GIMBAL_DEVICE_ATTITUDE_STATUS reports,
    as reported (an ArduPilot servo mount: its demanded body-frame servo angles)."""
    if msg.get_type() == "MOUNT_STATUS":
        return msg.pointing_b / 100.0, msg.pointing_a / 100.0, msg.pointing_c / 100.0
    return quaternion_to_euler_deg(msg.q)


class LinkRecorder:
    """Listen to ``url`` (pymavlink syntax, e.g. ``udpin:127.0.0.1:14550``) in a thread.

    ``conn``: an open pymavlink connection to read instead (the ArduPilot flyer shares its
    link: one reader, so no message is consumed twice). Besides writing the record it keeps
    a :class:`VehicleState` and hands mission-protocol, COMMAND_ACK, PARAM_VALUE and
    LOG_* messages to whoever waits for them (:meth:`take`).
    """

    PROTOCOL = ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "COMMAND_ACK",
                "PARAM_VALUE", "LOG_ENTRY", "LOG_DATA", "HOME_POSITION", "MISSION_COUNT")
    # The last of each kept for the pre-flight checklist and the operator's console.
    LATEST = ("GPS_RAW_INT", "SYS_STATUS", "EKF_STATUS_REPORT", "WIND", "WIND_COV",
              "RADIO_STATUS", "BATTERY_STATUS")

    def __init__(self, url: str | None, record: FlightRecord, conn=None, baud: int = 57600):
        from pymavlink import mavutil
        self.record = record
        self.conn = conn if conn is not None else mavutil.mavlink_connection(
            url, baud=baud, source_system=255, source_component=191,
            dialect="ardupilotmega")
        self.last_rx = time.monotonic()
        self.heard = threading.Event()
        self._stop = threading.Event()
        self._mode = None
        self._chunks: dict[int, list[str]] = {}  # STATUSTEXT id -> its chunks so far
        self._pos = None
        self._att = None
        self._gimbal: tuple[float, float, bool] | None = None
        self._mount_rpy: tuple[float, float, float] | None = None  # as reported, degrees
        self.mount = None  # mission.mount.MountModel, from the checklist's parameters
        self._shutters: set[int] = set()
        self._thread = threading.Thread(target=self._run, name="fly-plan-recorder",
                                        daemon=True)
        self._cond = threading.Condition()
        self._inbox: list = []
        self.state = VehicleState()
        self.log_sink = None  # callable(LOG_DATA) while a log is downloaded
        self.photos = 0
        self.battery_percent = None
        self.latest: dict = {}  # message type -> its last message (LATEST)
        self.latest_at: dict = {}  # message type -> monotonic time it came
        self.heartbeat_times: list[float] = []  # monotonic times of the last autopilot beats
        self.started_at = time.monotonic()
        self.abort = threading.Event()  # set by the signal handler: waits raise Interrupted

    def start(self) -> "LinkRecorder":
        self.started_at = time.monotonic()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        self.conn.close()

    @property
    def silence_s(self) -> float:
        return time.monotonic() - self.last_rx

    @property
    def heartbeat_hz(self) -> float | None:
        """The autopilot's heartbeat rate over its last beats (None before two)."""
        t = self.heartbeat_times
        if len(t) < 2 or t[-1] <= t[0]:
            return None
        return (len(t) - 1) / (t[-1] - t[0])

    @property
    def received_fraction(self) -> float | None:
        """Share of the vehicle's packets that arrived (from MAVLink sequence numbers)."""
        got, lost = getattr(self.conn, "mav_count", 0), getattr(self.conn, "mav_loss", 0)
        return got / (got + lost) if got + lost else None

    # --- waiting for the vehicle -------------------------------------------------------
    def check(self, link_timeout_s: float, what: str) -> None:
        """Raise when the user interrupts or the vehicle has been silent too long."""
        if self.abort.is_set():
            raise Interrupted(what)
        if self.heard.is_set() and self.silence_s > link_timeout_s:
            raise FlightError(f"lost the vehicle: no MAVLink for {self.silence_s:.1f} s "
                              f"while waiting for {what} ({self.photos} photos recorded)")

    def wait(self, pred, timeout_s: float, what: str, link_timeout_s: float = 3.0,
             fail=None):
        """Block until ``pred(state)`` is truthy; a one-line FlightError after ``timeout_s``.

        ``fail(state)``: a reason (str) to give up at once (a refusal the vehicle sent).
        """
        t0 = time.monotonic()
        with self._cond:
            while True:
                got = pred(self.state)
                if got:
                    return got
                reason = fail(self.state) if fail is not None else None
                if reason:
                    raise FlightError(f"{what}: {reason}")
                self.check(link_timeout_s, what)
                if time.monotonic() - t0 > timeout_s:
                    last = self.state.statustexts[-1:] or ["nothing"]
                    raise FlightError(f"timed out after {timeout_s:.0f} s waiting for "
                                      f"{what} (the vehicle last said: {last[0]})")
                self._cond.wait(0.1)

    def take(self, types, timeout_s: float, condition=None):
        """The next protocol message of ``types`` (queued since the last take), or None."""
        types = (types,) if isinstance(types, str) else tuple(types)
        t0 = time.monotonic()
        with self._cond:
            while True:
                for k, m in enumerate(self._inbox):
                    if m.get_type() in types and (condition is None or condition(m)):
                        del self._inbox[k]
                        return m
                if self.abort.is_set():
                    raise Interrupted(types[0])
                left = timeout_s - (time.monotonic() - t0)
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.1))

    def flush(self, types) -> None:
        """Forget queued protocol messages of ``types`` (before a new exchange)."""
        types = (types,) if isinstance(types, str) else tuple(types)
        with self._cond:
            self._inbox = [m for m in self._inbox if m.get_type() not in types]

    # --- the reader -------------------------------------------------------------------
    def _is_vehicle(self, msg) -> bool:
        """Messages of the autopilot's system (its sysid learnt from its first heartbeat)."""
        if self.state.sysid is None:
            if msg.get_type() == "HEARTBEAT" and msg.autopilot != 8 and msg.type not in (6, 18):
                self.state.sysid = msg.get_srcSystem()
                self.state.autopilot = msg.autopilot
            else:
                return False
        return msg.get_srcSystem() == self.state.sysid

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                time.sleep(0.1)
                continue
            if msg is None or msg.get_type() == "BAD_DATA" or not self._is_vehicle(msg):
                continue
            with self._cond:
                self.last_rx = time.monotonic()
                self.heard.set()
                self._handle(msg, time.time())
                self._cond.notify_all()

    def _shutter(self, index: int) -> bool:
        """True the first time a shutter index is seen: one photo, one capture record."""
        if index in self._shutters:
            return False
        self._shutters.add(index)
        self.photos += 1
        return True

    def _handle(self, msg, now: float) -> None:
        t = msg.get_type()
        if t != "LOG_DATA":  # the log itself is saved whole after the download
            self.record.tlog(msg.get_msgbuf(), now)
        st = self.state
        if t == "LOG_DATA" and self.log_sink is not None:
            self.log_sink(msg)  # straight into the download: thousands a second
        elif t in self.PROTOCOL:
            self._inbox.append(msg)
            del self._inbox[:-500]
        if t in self.LATEST:
            self.latest[t] = msg
            self.latest_at[t] = time.monotonic()
        if t == "CAMERA_IMAGE_CAPTURED":
            # PX4: q is the camera's attitude (camera_feedback composes the gimbal).
            if self._shutter(msg.image_index):
                yaw, pitch, roll, why, v = self._camera_from_capture(msg.q)
                self.record.capture(msg.image_index, msg.lat / 1e7, msg.lon / 1e7,
                                    msg.alt / 1000.0, yaw, pitch, roll,
                                    "CAMERA_IMAGE_CAPTURED", msg.time_utc / 1e6 or now,
                                    mount_limits=why, vehicle_rpy_deg=v)
        elif t == "CAMERA_FEEDBACK":
            # ArduPilot: roll/pitch/yaw are the VEHICLE's
            # (AP_Camera_Backend::prep_mavlink_msg_camera_feedback); the camera is the
            # vehicle turned by the gimbal, whose pitch is earth-stabilised.
            if self._shutter(msg.img_idx - 1):
                az, el, roll, why = self._camera_from_vehicle(msg.roll, msg.pitch, msg.yaw)
                self.record.capture(msg.img_idx - 1, msg.lat / 1e7, msg.lng / 1e7,
                                    msg.alt_msl, az, el, roll, "CAMERA_FEEDBACK",
                                    msg.time_usec / 1e6 if msg.time_usec > 1e15 else now,
                                    mount_limits=why,
                                    vehicle_rpy_deg=(msg.roll, msg.pitch, msg.yaw))
        elif t in ("MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS"):
            g = _gimbal_from(msg)
            if g is not None:
                self._gimbal = g
                self._mount_rpy = _mount_rpy(msg)
        elif t == "GLOBAL_POSITION_INT":
            self._pos = msg
            st.relative_alt_m = msg.relative_alt / 1000.0
        elif t == "ATTITUDE":
            self._att = msg
        elif t == "SYS_STATUS":
            self.battery_percent = msg.battery_remaining
        elif t == "EXTENDED_SYS_STATE":
            st.landed_state = msg.landed_state
        elif t == "MISSION_CURRENT":
            st.mission_seq = msg.seq
            st.mission_total = getattr(msg, "total", None)
            st.mission_state = getattr(msg, "mission_state", None)
            st.mission_currents += 1
        elif t == "MISSION_ITEM_REACHED":
            st.reached = msg.seq
        elif t == "HEARTBEAT":
            if msg.get_srcComponent() != 1 and st.custom_mode is not None:
                return  # a camera's or gimbal's heartbeat says nothing of the vehicle
            st.heartbeats += 1
            if msg.get_srcComponent() == 1:  # the autopilot's own, not a camera's
                self.heartbeat_times.append(time.monotonic())
                del self.heartbeat_times[:-20]
            st.armed, st.custom_mode = bool(msg.base_mode & 128), msg.custom_mode
            mode = (msg.base_mode & 128, msg.custom_mode)
            if mode != self._mode:
                if self._mode is not None and mode[1] != self._mode[1]:
                    st.mode_changed_at = time.monotonic()
                self._mode = mode
                self.record.event("mode", f"custom_mode {msg.custom_mode}, "
                                  f"{'armed' if msg.base_mode & 128 else 'disarmed'}",
                                  custom_mode=msg.custom_mode,
                                  armed=bool(msg.base_mode & 128))
        elif t == "STATUSTEXT":
            text = self._whole_text(msg)
            if text is not None:
                st.statustexts.append(text)
                del st.statustexts[:-50]
                st.statustext_log.append((time.monotonic(), msg.severity, text))
                del st.statustext_log[:-50]
                self.record.event("statustext", text, severity=msg.severity)
        self._track(now)

    def _whole_text(self, msg) -> str | None:
        """A STATUSTEXT's text, its chunks joined: MAVLink 2 splits a long one into 50-byte
        chunks with one ``id`` and rising ``chunk_seq``, the last one shorter (PX4 does:
        "RTL: start return at 1503 m (43 m above destinatio" + "n)"). None until the last."""
        text, mid = msg.text, getattr(msg, "id", 0)
        if not mid:
            return text
        parts = self._chunks.setdefault(mid, [])
        parts.append(text)
        if len(text.encode()) >= 50 and len(parts) < 20:
            return None
        del self._chunks[mid]
        return "".join(parts)

    def _camera_from_capture(self, q):
        """(azimuth, elevation, roll, limits, vehicle rpy) of a PX4 capture: its q is the
        camera's, except on an AUX mount (mission.mount: the body-frame output angles),
        composed then with the vehicle's last ATTITUDE."""
        roll, pitch, yaw = quaternion_to_euler_deg(q)
        a = self._att
        if a is None:
            return yaw, pitch, roll, (), None
        v = (math.degrees(a.roll), math.degrees(a.pitch), math.degrees(a.yaw) % 360.0)
        if self.mount is None or not self.mount.servo:
            return yaw, pitch, roll, (), v
        from mission.mount import servo_camera
        cam = servo_camera(self.mount, v, (roll, pitch, yaw))
        return cam.azimuth_deg, cam.elevation_deg, cam.roll_deg, cam.why, v

    def _camera_from_vehicle(self, roll_deg, pitch_deg, yaw_deg):
        """(azimuth, elevation, roll, what limited it) of the camera from the vehicle's
        attitude: a servo mount's body-frame angles composed with it (mission.mount), a
        gimbal's earth-frame pitch taken as the camera's."""
        if self._gimbal is None:
            return yaw_deg % 360.0, -90.0 + pitch_deg, 0.0, ()  # fixed, looking down
        if self.mount is not None and self.mount.servo and self._mount_rpy is not None:
            from mission.mount import servo_camera
            cam = servo_camera(self.mount, (roll_deg, pitch_deg, yaw_deg), self._mount_rpy)
            return cam.azimuth_deg, cam.elevation_deg, cam.roll_deg, cam.why
        g_pitch, g_yaw, earth = self._gimbal
        return ((g_yaw if earth else yaw_deg + g_yaw) % 360.0), g_pitch, 0.0, ()

    def _track(self, now: float) -> None:
        if self._pos is None or self._att is None or now - getattr(self, "_last_track", 0) < 0.2:
            return
        self._last_track = now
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
