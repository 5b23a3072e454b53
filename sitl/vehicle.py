"""The built-in SITL vehicle: a simulated multicopter speaking MAVLink 2 over UDP.

It behaves towards MAVSDK, MAVProxy and QGroundControl as PX4 SITL does (or, with
``autopilot="ardupilot"``, as ArduCopter SITL): heartbeats with the autopilot type and
mode, AUTOPILOT_VERSION with the MISSION_INT capability, parameters, the whole mission
protocol, arming, take-off, modes, mission execution with gimbal and camera commands,
telemetry, and one CAMERA_IMAGE_CAPTURED (PX4) or CAMERA_FEEDBACK (ArduPilot) per photo
carrying the position and the camera attitude (vehicle yaw composed with the gimbal) at
that instant.

Links: like PX4 SITL it sends to 127.0.0.1:14540 (the API link, where MAVSDK listens
with ``udpin://0.0.0.0:14540``) and to 127.0.0.1:14550 (the ground-station link), and
answers each peer at the address it hears it from.

Dynamics (simulated time, ``speedup`` times faster than the wall clock): a point-mass
multicopter with speed, acceleration, climb, descent and yaw-rate limits, a gimbal with a
pitch-rate limit, wind (steady + gusts, which the position controller fights, so the
vehicle holds its waypoint only to within a wind-dependent error), GPS error (a slowly
wandering bias plus noise) and battery drain, all seeded. Faults (:class:`Faults`):
packet loss, added latency, link drop, GPS glitch, low battery (the vehicle returns) and
a refused mission upload.
"""

from __future__ import annotations

import math
import os
import random
import select
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from mission.encode import xy_scale  # noqa: E402
from sitl.errors import SitlError  # noqa: E402
from sitl.onboard_log import quaternion_ned  # noqa: E402

M = mavlink
EARTH_R_M = 6378137.0
G_M_S2 = 9.80665

# PX4 custom modes: main mode in bits 16-23, sub mode (AUTO) in bits 24-31.
PX4_MAIN = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4}
PX4_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
# ArduCopter mode numbers.
APM_MODES = {"STABILIZE": 0, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}
NAV_COMMANDS = {M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY,
                M.MAV_CMD_NAV_LOITER_TIME}


@dataclass
class Faults:
    """Faults to inject. Times are simulated seconds since the vehicle started."""

    packet_loss: float = 0.0          # fraction of datagrams lost, each way
    latency_s: float = 0.0            # added one-way delay of sent datagrams (wall clock)
    link_drop_at_s: float | None = None   # the links go silent from then on
    link_drop_for_s: float = math.inf
    gps_glitch_at_s: float | None = None  # reported GPS jumps by gps_glitch_m
    gps_glitch_m: float = 25.0
    gps_glitch_for_s: float = 5.0
    battery_start_percent: float = 100.0  # low battery: start low, return at 15 %
    reject_mission_upload: bool = False


@dataclass
class SimConfig:
    autopilot: str = "px4"
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_amsl_m: float = 488.0
    speedup: float = 1.0
    seed: int = 0
    api_port: int = 14540
    gcs_port: int = 14550
    host: str = "127.0.0.1"
    max_speed_m_s: float = 12.0
    max_accel_m_s2: float = 4.0
    max_climb_m_s: float = 3.0
    max_descent_m_s: float = 1.5
    max_yaw_rate_deg_s: float = 60.0
    gimbal_pitch_rate_deg_s: float = 90.0
    wind_e_m_s: float = 1.0
    wind_n_m_s: float = 0.5
    gust_m_s: float = 0.5
    gps_noise_m: float = 0.3
    gps_bias_m: float = 0.5
    battery_minutes: float = 25.0
    takeoff_alt_m: float = 10.0
    rtl_alt_m: float = 30.0
    faults: Faults = field(default_factory=Faults)
    onboard_log: str | None = None  # write the autopilot's own log here (.ulg / .bin)


@dataclass
class _Link:
    sock: socket.socket
    peer: tuple[str, int]
    mav: mavlink.MAVLink
    up_seq: int = -1            # mission upload: next seq expected
    up_count: int = 0
    up_type: int = 0
    up_items: list = field(default_factory=list)
    up_peer: tuple[int, int] = (0, 0)
    up_last_wall: float = 0.0
    up_retries: int = 0
    heard: bool = False


class _Sink:
    """A file-like for pymavlink's encoder; we send datagrams ourselves."""

    def write(self, data):  # pragma: no cover - never used for output
        return len(data)


class SimVehicle:
    """The simulated vehicle; ``start()`` runs it in a thread, ``stop()`` ends it."""

    SYSID, COMPID = 1, 1

    def __init__(self, config: SimConfig | None = None):
        self.cfg = config or SimConfig()
        if self.cfg.autopilot not in ("px4", "ardupilot"):
            raise SitlError(f"autopilot {self.cfg.autopilot!r}: use px4 or ardupilot")
        if not self.cfg.speedup > 0:
            raise SitlError(f"speedup {self.cfg.speedup!r}: must be > 0")
        self.rng = random.Random(self.cfg.seed)
        self.px4 = self.cfg.autopilot == "px4"
        self.t_s = 0.0  # simulated time
        self._wall0 = time.monotonic()
        self.pos = [0.0, 0.0, 0.0]  # ENU about home, metres
        self.vel = [0.0, 0.0, 0.0]
        self.yaw_deg = 0.0
        self.gimbal_pitch_deg = 0.0
        self.gimbal_yaw_deg = 0.0
        self.gimbal_yaw_absolute = False
        self.gimbal_pitch_target = 0.0
        self.gimbal_yaw_target = 0.0
        self.yaw_target: float | None = None
        self.speed_m_s = 5.0
        self.armed = False
        self.landed = True
        self.mode = "POSCTL" if self.px4 else "STABILIZE"
        self.target: list[float] | None = None
        self.missions: dict[int, list] = {0: [], 1: [], 2: []}
        self.current_seq = 0
        self.mission_active = False
        self.mission_done = False
        self._delay_until: float | None = None
        self._item_started = False
        self.image_index = 0
        self.captures: list[dict] = []  # what the vehicle sent, for tests
        self.battery = self.cfg.faults.battery_start_percent
        self._low_batt_rtl = False
        self._gust = [0.0, 0.0]
        self._gps_bias = [0.0, 0.0]
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._outq: deque = deque()
        self._lock = threading.Lock()
        self._last_hb = -1.0
        self._last_tel = -1.0
        self._last_slow = -1.0
        self.params = self._default_params()
        self.links: list[_Link] = []
        self.stats = {"sent": 0, "received": 0}
        self.errors: list[str] = []
        self._utc0 = time.time()  # the onboard log's clock: UTC at boot + simulated time
        self.onboard = None
        if self.cfg.onboard_log:
            from sitl.onboard_log import OnboardLog
            self.onboard = OnboardLog(Path(self.cfg.onboard_log), self.cfg.autopilot)
        for port in (self.cfg.api_port, self.cfg.gcs_port):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((self.cfg.host, 0))
            s.setblocking(False)
            mav = mavlink.MAVLink(_Sink(), srcSystem=self.SYSID, srcComponent=self.COMPID)
            mav.robust_parsing = True
            self.links.append(_Link(s, (self.cfg.host, port), mav))

    # --- lifecycle ---------------------------------------------------------------
    def start(self) -> "SimVehicle":
        self._thread = threading.Thread(target=self._run, name="fly-plan-sitl", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for link in self.links:
            link.sock.close()
        if self.onboard is not None:
            self.onboard.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def wall_s(self) -> float:
        return time.monotonic() - self._wall0

    # --- geometry ------------------------------------------------------------------
    def enu2lla(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        lat = self.cfg.home_lat_deg + math.degrees(n / EARTH_R_M)
        lon = self.cfg.home_lon_deg + math.degrees(
            e / (EARTH_R_M * math.cos(math.radians(self.cfg.home_lat_deg))))
        return lat, lon, self.cfg.home_alt_amsl_m + u

    def lla2enu(self, lat: float, lon: float) -> tuple[float, float]:
        n = math.radians(lat - self.cfg.home_lat_deg) * EARTH_R_M
        e = math.radians(lon - self.cfg.home_lon_deg) * EARTH_R_M * math.cos(
            math.radians(self.cfg.home_lat_deg))
        return e, n

    # --- the loop ----------------------------------------------------------------
    def _run(self) -> None:
        dt = 0.02  # simulated seconds per step
        next_wall = time.monotonic()
        while not self._stop.is_set():
            self._receive()
            self._step(dt)
            self._periodic()
            self._flush()
            next_wall += dt / self.cfg.speedup
            delay = next_wall - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, 0.05))
            elif delay < -0.5:
                next_wall = time.monotonic()  # running behind: do not try to catch up

    def _link_down(self) -> bool:
        f = self.cfg.faults
        return (f.link_drop_at_s is not None
                and f.link_drop_at_s <= self.t_s < f.link_drop_at_s + f.link_drop_for_s)

    def _receive(self) -> None:
        socks = [link.sock for link in self.links]
        ready, _, _ = select.select(socks, [], [], 0)
        for link in self.links:
            if link.sock not in ready:
                continue
            while True:
                try:
                    data, addr = link.sock.recvfrom(65536)
                except (BlockingIOError, OSError):
                    break
                if self._link_down() or self.rng.random() < self.cfg.faults.packet_loss:
                    continue
                link.peer = addr
                link.heard = True
                try:
                    msgs = link.mav.parse_buffer(data) or []
                except mavlink.MAVError:
                    continue
                for msg in msgs:
                    self.stats["received"] += 1
                    try:
                        self._handle(link, msg)
                    except Exception as exc:  # a bad message must not kill the vehicle
                        self.errors.append(f"{msg.get_type()}: {exc!r}")
                        self._statustext(link, M.MAV_SEVERITY_ERROR, f"sitl: {exc}"[:50])

    def _send(self, link: _Link, msg, all_links: bool = False) -> None:
        for lk in (self.links if all_links else [link]):
            buf = msg.pack(lk.mav)
            due = time.monotonic() + self.cfg.faults.latency_s
            self._outq.append((due, lk, buf))

    def _broadcast(self, msg) -> None:
        self._send(self.links[0], msg, all_links=True)

    def _flush(self) -> None:
        now = time.monotonic()
        while self._outq and self._outq[0][0] <= now:
            _, link, buf = self._outq.popleft()
            if self._link_down() or self.rng.random() < self.cfg.faults.packet_loss:
                continue
            try:
                link.sock.sendto(buf, link.peer)
                self.stats["sent"] += 1
            except OSError:
                pass  # nobody listening yet

    # --- messages out ----------------------------------------------------------------
    def _custom_mode(self) -> int:
        if not self.px4:
            return APM_MODES[self.mode]
        if self.mode.startswith("AUTO."):
            return (PX4_MAIN["AUTO"] << 16) | (PX4_AUTO[self.mode[5:]] << 24)
        return PX4_MAIN[self.mode] << 16

    def _heartbeat(self):
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | \
            M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        ap = M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        state = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, ap, base, self._custom_mode(),
                                           state, 3)

    def _autopilot_version(self):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        version = (1 << 24) | (15 << 16) | (0 << 8) | 255 if self.px4 else \
            (4 << 24) | (5 << 16) | (7 << 8) | 255
        return M.MAVLink_autopilot_version_message(caps, version, 0, 0, 0, [0] * 8, [0] * 8,
                                                   [0] * 8, 0, 0, 1, [0] * 18)

    def _home_position(self):
        lat, lon, alt = self.enu2lla(0, 0, 0)
        return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                               int(self.t_s * 1e6))

    def estimate(self) -> tuple[float, float, float]:
        """The vehicle's position estimate (ENU): truth + GPS bias + noise."""
        s = self.cfg.gps_noise_m
        return (self.pos[0] + self._gps_bias[0] + self.rng.gauss(0, s),
                self.pos[1] + self._gps_bias[1] + self.rng.gauss(0, s),
                self.pos[2] + self.rng.gauss(0, s * 0.5))

    def _attitude(self) -> tuple[float, float, float]:
        """Roll, pitch (rad) from the horizontal acceleration the vehicle needs; yaw."""
        return (0.0, 0.0, math.radians(self.yaw_deg))

    def camera_attitude_deg(self) -> tuple[float, float, float]:
        """(azimuth, elevation, roll) of the camera: vehicle attitude composed with the
        gimbal (pitch stabilised; yaw relative to the vehicle unless locked)."""
        yaw = self.gimbal_yaw_deg if self.gimbal_yaw_absolute else \
            self.yaw_deg + self.gimbal_yaw_deg
        return yaw % 360.0, self.gimbal_pitch_deg, 0.0

    quaternion = staticmethod(quaternion_ned)  # NED (w, x, y, z) of Z-Y-X Euler degrees

    def _periodic(self) -> None:
        w = self.wall_s
        if w - self._last_hb >= 1.0:
            self._last_hb = w
            self._broadcast(self._heartbeat())
        if w - self._last_tel >= 0.1:
            self._last_tel = w
            self._telemetry()
        if w - self._last_slow >= 1.0:
            self._last_slow = w
            self._slow_telemetry()
        for link in self.links:  # a lost MISSION_REQUEST: ask again, as PX4 does
            if link.up_seq >= 0 and w - link.up_last_wall > 0.3:
                link.up_retries += 1
                if link.up_retries > 20:
                    link.up_seq = -1
                    self._send(link, M.MAVLink_mission_ack_message(
                        link.up_peer[0], link.up_peer[1], M.MAV_MISSION_OPERATION_CANCELLED,
                        link.up_type))
                else:
                    self._request_item(link)

    def _telemetry(self) -> None:
        e, n, u = self.estimate()
        lat, lon, alt = self.enu2lla(e, n, u)
        tb = int(self.t_s * 1000)
        hdg = int((self.yaw_deg % 360.0) * 100)
        self._broadcast(M.MAVLink_global_position_int_message(
            tb, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(u * 1000),
            int(self.vel[1] * 100), int(self.vel[0] * 100), int(-self.vel[2] * 100), hdg))
        roll, pitch, yaw = self._attitude()
        yaw_w = (yaw + math.pi) % (2 * math.pi) - math.pi
        self._broadcast(M.MAVLink_attitude_message(tb, roll, pitch, yaw_w, 0, 0, 0))
        q = self.quaternion(math.degrees(roll), math.degrees(pitch), math.degrees(yaw_w))
        self._broadcast(M.MAVLink_attitude_quaternion_message(tb, *q, 0, 0, 0, [0, 0, 0, 0]))
        gq = self.quaternion(0.0, self.gimbal_pitch_deg, self.gimbal_yaw_deg)
        flags = M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK | (
            M.GIMBAL_DEVICE_FLAGS_YAW_LOCK if self.gimbal_yaw_absolute else 0)
        self._broadcast(M.MAVLink_gimbal_device_attitude_status_message(
            0, 0, tb, flags, gq, 0, 0, 0, 0, 0, 0, 1))
        self._gps_raw(e, n, u)
        if self.onboard is not None:
            g_yaw = self.gimbal_yaw_deg
            self.onboard.state(self.t_s, self._utc0 + self.t_s, lat, lon, alt, u,
                               math.degrees(roll), math.degrees(pitch), math.degrees(yaw),
                               self.gimbal_pitch_deg, g_yaw, self.gimbal_yaw_absolute)

    def _gps_raw(self, e: float, n: float, u: float) -> None:
        """GPS_RAW_INT: the receiver's own fix, which a GPS glitch moves (the estimate
        that flies the vehicle rejects it, as an EKF does)."""
        f = self.cfg.faults
        if f.gps_glitch_at_s is not None and \
                f.gps_glitch_at_s <= self.t_s < f.gps_glitch_at_s + f.gps_glitch_for_s:
            e += f.gps_glitch_m
            if not getattr(self, "_glitch_told", False):
                self._glitch_told = True
                self._statustext(None, M.MAV_SEVERITY_WARNING, "GPS glitch detected")
        lat, lon, alt = self.enu2lla(e, n, u)
        self._broadcast(M.MAVLink_gps_raw_int_message(
            int(self.t_s * 1e6), 3, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 80, 120,
            int(math.hypot(self.vel[0], self.vel[1]) * 100), 0, 14, int(alt * 1000)))

    def _slow_telemetry(self) -> None:
        e, n, u = self.estimate()
        volt = int(1000 * (13.0 + 3.8 * self.battery / 100.0))
        sensors = 0x3FFFFF
        self._broadcast(M.MAVLink_sys_status_message(
            sensors, sensors, sensors, 200, volt, 1500 if self.armed else 100,
            int(self.battery), 0, 0, 0, 0, 0, 0))
        self._broadcast(M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500,
            [volt // 4] * 4 + [65535] * 6, 1500, -1, -1, int(self.battery)))
        landed = M.MAV_LANDED_STATE_ON_GROUND if self.landed else M.MAV_LANDED_STATE_IN_AIR
        self._broadcast(M.MAVLink_extended_sys_state_message(0, landed))
        self._broadcast(self._home_position())
        self._mission_current()

    def _mission_current(self) -> None:
        items = self.missions[0]
        state = M.MISSION_STATE_NO_MISSION if not items else (
            M.MISSION_STATE_COMPLETE if self.mission_done else (
                M.MISSION_STATE_ACTIVE if self.mission_active else M.MISSION_STATE_NOT_STARTED))
        seq = len(items) if self.mission_done and self.px4 else self.current_seq
        self._broadcast(M.MAVLink_mission_current_message(seq, len(items), state, 0))

    def _statustext(self, link: _Link | None, severity: int, text: str) -> None:
        msg = M.MAVLink_statustext_message(severity, text.encode()[:50])
        if link is None:
            self._broadcast(msg)
        else:
            self._send(link, msg)

    # --- messages in ----------------------------------------------------------------
    def _handle(self, link: _Link, msg) -> None:
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        handler = getattr(self, f"_on_{t.lower()}", None)
        if handler is not None:
            handler(link, msg)

    def _for_me(self, msg) -> bool:
        ts = getattr(msg, "target_system", self.SYSID)
        return ts in (0, self.SYSID)

    # parameters
    def _default_params(self) -> dict[str, float]:
        if self.px4:
            return {"MIS_TAKEOFF_ALT": self.cfg.takeoff_alt_m, "RTL_RETURN_ALT": self.cfg.rtl_alt_m,
                    "MPC_XY_CRUISE": 5.0, "NAV_DLL_ACT": 0.0, "COM_RC_IN_MODE": 4.0,
                    "SYS_AUTOSTART": 10040.0, "BAT_LOW_THR": 0.15, "MAV_SYS_ID": 1.0}
        return {"RTL_ALT": self.cfg.rtl_alt_m * 100, "WPNAV_SPEED": 500.0, "FS_GCS_ENABLE": 0.0,
                "FRAME_CLASS": 1.0, "BATT_LOW_VOLT": 14.0, "SYSID_THISMAV": 1.0,
                "MNT1_TYPE": 1.0, "CAM1_TYPE": 1.0}

    def _param_value(self, link, name):
        names = list(self.params)
        self._send(link, M.MAVLink_param_value_message(
            name.encode(), float(self.params[name]), M.MAV_PARAM_TYPE_REAL32, len(names),
            names.index(name)))

    def _on_param_request_list(self, link, msg):
        if self._for_me(msg):
            for name in self.params:
                self._param_value(link, name)

    def _on_param_request_read(self, link, msg):
        names = list(self.params)
        name = msg.param_id if msg.param_index < 0 else (
            names[msg.param_index] if msg.param_index < len(names) else None)
        if name in self.params:
            self._param_value(link, name)

    def _on_param_set(self, link, msg):
        self.params[msg.param_id] = float(msg.param_value)
        self._param_value(link, msg.param_id)

    # mission protocol
    def _on_mission_count(self, link, msg):
        if not self._for_me(msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        if self.cfg.faults.reject_mission_upload and mtype == 0:
            self._send(link, M.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_DENIED, mtype))
            self._statustext(link, M.MAV_SEVERITY_WARNING, "Mission upload denied")
            return
        if msg.count == 0:
            self._store_mission(mtype, [])
            self._send(link, M.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED, mtype))
            return
        if msg.count > 1000:
            self._send(link, M.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_NO_SPACE, mtype))
            return
        link.up_seq, link.up_count, link.up_type = 0, msg.count, mtype
        link.up_retries = 0
        link.up_items = [None] * msg.count
        link.up_peer = (msg.get_srcSystem(), msg.get_srcComponent())
        self._request_item(link)

    def _request_item(self, link):
        link.up_last_wall = self.wall_s
        self._send(link, M.MAVLink_mission_request_int_message(
            link.up_peer[0], link.up_peer[1], link.up_seq, link.up_type))

    def _on_mission_item_int(self, link, msg, legacy=False):
        if link.up_seq < 0 or not self._for_me(msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        if msg.seq != link.up_seq or mtype != link.up_type:
            self._request_item(link)
            return
        scale = 1.0 if legacy else xy_scale(msg.frame)
        x, y = msg.x / scale, msg.y / scale
        link.up_items[msg.seq] = dict(
            seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
            autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
            param3=msg.param3, param4=msg.param4, x=x, y=y, z=msg.z)
        link.up_seq += 1
        if link.up_seq < link.up_count:
            self._request_item(link)
            return
        items = link.up_items
        if not self.px4 and mtype == 0:
            ok = len(items) >= 2 and items[1]["command"] == M.MAV_CMD_NAV_TAKEOFF
            if not ok and not self.landed:
                ok = True  # ArduCopter needs NAV_TAKEOFF only to start on the ground
            if not ok:
                self._statustext(link, M.MAV_SEVERITY_WARNING, "Mission needs NAV_TAKEOFF first")
        self._store_mission(mtype, items)
        link.up_seq = -1
        self._send(link, M.MAVLink_mission_ack_message(
            link.up_peer[0], link.up_peer[1], M.MAV_MISSION_ACCEPTED, mtype))

    def _on_mission_item(self, link, msg):
        self._on_mission_item_int(link, msg, legacy=True)

    def _store_mission(self, mtype, items):
        with self._lock:
            if not self.px4 and mtype == 0 and items:
                lat, lon, alt = self.enu2lla(0, 0, 0)
                items[0] = dict(items[0], frame=0, command=M.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon,
                                z=alt)  # ArduPilot keeps its own home in item 0
            self.missions[mtype] = items
            if mtype == 0:
                self.current_seq = 1 if (not self.px4 and items) else 0
                self.mission_active = self.mission_done = False

    def _on_mission_request_list(self, link, msg):
        if self._for_me(msg):
            mtype = getattr(msg, "mission_type", 0)
            self._send(link, M.MAVLink_mission_count_message(
                msg.get_srcSystem(), msg.get_srcComponent(), len(self.missions[mtype]), mtype))

    def _on_mission_request_int(self, link, msg, legacy=False):
        if not self._for_me(msg):
            return
        mtype = getattr(msg, "mission_type", 0)
        items = self.missions[mtype]
        if not 0 <= msg.seq < len(items):
            self._send(link, M.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_INVALID_SEQUENCE,
                mtype))
            return
        it = items[msg.seq]
        current = 1 if msg.seq == self.current_seq else 0
        if legacy:
            out = M.MAVLink_mission_item_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it["seq"], it["frame"],
                it["command"], current, it["autocontinue"], it["param1"], it["param2"],
                it["param3"], it["param4"], it["x"], it["y"], it["z"], mtype)
        else:
            out = M.MAVLink_mission_item_int_message(
                msg.get_srcSystem(), msg.get_srcComponent(), it["seq"], it["frame"],
                it["command"], current, it["autocontinue"], it["param1"], it["param2"],
                it["param3"], it["param4"], int(round(it["x"] * xy_scale(it["frame"]))),
                int(round(it["y"] * xy_scale(it["frame"]))), it["z"], mtype)
        self._send(link, out)

    def _on_mission_request(self, link, msg):
        self._on_mission_request_int(link, msg, legacy=True)

    def _on_mission_clear_all(self, link, msg):
        if self._for_me(msg):
            mtype = getattr(msg, "mission_type", 0)
            if mtype == M.MAV_MISSION_TYPE_ALL:
                for k in self.missions:
                    self._store_mission(k, [])
            else:
                self._store_mission(mtype, [])
            self._send(link, M.MAVLink_mission_ack_message(
                msg.get_srcSystem(), msg.get_srcComponent(), M.MAV_MISSION_ACCEPTED, mtype))

    def _on_mission_set_current(self, link, msg):
        if self._for_me(msg) and 0 <= msg.seq < max(1, len(self.missions[0])):
            self._goto_item(msg.seq)
            self._mission_current()

    def _on_mission_ack(self, link, msg):
        pass

    def _on_heartbeat(self, link, msg):
        pass

    # commands
    def _ack(self, link, msg, result):
        self._send(link, M.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_command_long(self, link, msg):
        if not self._for_me(msg):
            return
        tc = getattr(msg, "target_component", 0)
        if tc not in (0, self.COMPID):
            return
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
             msg.param7]
        self._ack(link, msg, self.command(msg.command, p, link))

    def _on_command_int(self, link, msg):
        if not self._for_me(msg):
            return
        scale = xy_scale(msg.frame)
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / scale, msg.y / scale, msg.z]
        self._ack(link, msg, self.command(msg.command, p, link))

    def _on_set_mode(self, link, msg):
        self._set_mode_custom(msg.custom_mode)

    def _set_mode_custom(self, custom_mode: int) -> bool:
        if self.px4:
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            names = {v: k for k, v in PX4_MAIN.items()}
            if main == PX4_MAIN["AUTO"]:
                subs = {v: k for k, v in PX4_AUTO.items()}
                if sub not in subs:
                    return False
                return self.set_mode(f"AUTO.{subs[sub]}")
            return main in names and self.set_mode(names[main])
        names = {v: k for k, v in APM_MODES.items()}
        return custom_mode in names and self.set_mode(names[custom_mode])

    def set_mode(self, mode: str) -> bool:
        """Enter a flight mode by name (PX4: 'AUTO.MISSION', ...; ArduPilot: 'AUTO', ...)."""
        self.mode = mode
        if mode in ("AUTO.MISSION",) or (mode == "AUTO" and not self.px4 and self.armed):
            if self.missions[0] and self.armed:
                self._start_mission()
        elif mode in ("AUTO.RTL", "RTL"):
            self.mission_active = False
            self._rtl_phase = 0
        elif mode in ("AUTO.LAND", "LAND"):
            self.mission_active = False
            self.target = [self.pos[0], self.pos[1], -1e9]
        elif mode in ("AUTO.LOITER", "LOITER", "POSCTL", "GUIDED"):
            self.mission_active = False
            self.target = list(self.pos)
        return True

    def _start_mission(self) -> None:
        items = self.missions[0]
        if not items:
            return
        if self.mission_done or not (0 <= self.current_seq < len(items)):
            self.current_seq = 1 if not self.px4 else 0
        self.mission_active, self.mission_done = True, False
        self._item_started = False

    def _goto_item(self, seq: int) -> None:
        self.current_seq = seq
        self._item_started = False
        self.mission_done = False

    def command(self, cmd: int, p: list[float], link: _Link | None = None) -> int:
        """Run a MAV_CMD (from COMMAND_LONG/INT or a mission item); returns MAV_RESULT."""
        A = M.MAV_RESULT_ACCEPTED
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] >= 0.5:
                if self._link_down():
                    return M.MAV_RESULT_TEMPORARILY_REJECTED
                self.armed = True
                self.battery_at_arm = self.battery
            else:
                if not self.landed and int(p[1]) != 21196:
                    return M.MAV_RESULT_DENIED
                self.armed = False
            return A
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                return M.MAV_RESULT_DENIED
            alt = p[6] if (p[6] == p[6] and p[6] > 0) else self.params.get(
                "MIS_TAKEOFF_ALT", self.cfg.takeoff_alt_m)
            if self.px4 and p[6] == p[6] and p[6] > 0:
                alt = p[6] - self.cfg.home_alt_amsl_m if p[6] > 1000 else p[6]
            self.mode = "AUTO.TAKEOFF" if self.px4 else "GUIDED"
            self.landed = False
            self.target = [self.pos[0], self.pos[1], float(alt)]
            return A
        if cmd == M.MAV_CMD_DO_SET_MODE:
            if self.px4:
                custom = (int(p[1]) << 16) | (int(p[2]) << 24)
            else:
                custom = int(p[1])
            return A if self._set_mode_custom(custom) else M.MAV_RESULT_DENIED
        if cmd == M.MAV_CMD_MISSION_START:
            if not self.missions[0]:
                return M.MAV_RESULT_DENIED
            if not self.px4 and self.mode != "AUTO":
                return M.MAV_RESULT_DENIED
            if not self.armed:
                return M.MAV_RESULT_DENIED
            self._start_mission()
            return A
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.set_mode("AUTO.RTL" if self.px4 else "RTL")
            return A
        if cmd == M.MAV_CMD_NAV_LAND:
            self.set_mode("AUTO.LAND" if self.px4 else "LAND")
            return A
        if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
            if p[1] > 0:
                self.speed_m_s = min(float(p[1]), self.cfg.max_speed_m_s)
            return A
        if cmd == M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW:
            if p[0] == p[0]:
                self.gimbal_pitch_target = max(-90.0, min(30.0, float(p[0])))
            if p[1] == p[1]:
                self.gimbal_yaw_target = float(p[1])
            self.gimbal_yaw_absolute = bool(int(p[4]) & M.GIMBAL_MANAGER_FLAGS_YAW_LOCK)
            return A
        if cmd == M.MAV_CMD_DO_MOUNT_CONTROL:
            self.gimbal_pitch_target = max(-90.0, min(30.0, float(p[0])))
            self.gimbal_yaw_target = float(p[2])
            self.gimbal_yaw_absolute = False
            return A
        if cmd == M.MAV_CMD_CONDITION_YAW:
            self.yaw_target = float(p[0]) % 360.0 if p[3] == 0 else \
                (self.yaw_deg + float(p[0])) % 360.0
            return A
        if cmd in (M.MAV_CMD_IMAGE_START_CAPTURE,) or (
                cmd == M.MAV_CMD_DO_DIGICAM_CONTROL and p[4] >= 0.5):
            self.capture()
            return A
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(int(p[0]), link)
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if link is not None:
                self._send(link, self._autopilot_version())
            return A
        if cmd in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                   M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_DO_SET_HOME):
            return A
        return M.MAV_RESULT_UNSUPPORTED

    def _request_message(self, msg_id: int, link) -> int:
        if link is None:
            return M.MAV_RESULT_FAILED
        if msg_id == 148:  # AUTOPILOT_VERSION
            self._send(link, self._autopilot_version())
        elif msg_id == 242:  # HOME_POSITION
            self._send(link, self._home_position())
        elif msg_id == 300:  # PROTOCOL_VERSION
            self._send(link, M.MAVLink_protocol_version_message(200, 100, 200, [0] * 8,
                                                                [0] * 8))
        else:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED

    # --- camera ----------------------------------------------------------------------
    def capture(self) -> None:
        """Take a photo: send the capture message with the pose at this instant."""
        e, n, u = self.estimate()
        lat, lon, alt = self.enu2lla(e, n, u)
        az, el, roll = self.camera_attitude_deg()
        # Gimbal and heading jitter at the shutter instant (seeded).
        az += self.rng.gauss(0.0, 0.3)
        # Never exactly nadir: Euler angles of a quaternion at -90 deg pitch lose the yaw
        # (gimbal lock), and ground stations (MAVSDK included) then report it 180 deg off.
        el = max(-89.9, el + self.rng.gauss(0.0, 0.2))
        roll += self.rng.gauss(0.0, 0.2)
        t_utc_us = int((time.time()) * 1e6)
        idx = self.image_index
        self.image_index += 1
        t_lat, t_lon, t_alt = self.enu2lla(*self.pos)
        rec = {"image_index": idx, "time_s": self.t_s, "lat_deg": lat, "lon_deg": lon,
               "alt_amsl_m": alt, "alt_rel_m": u, "azimuth_deg": az, "elevation_deg": el,
               "roll_deg": roll, "mission_seq": self.current_seq,
               # where the camera really was (the reported position carries GPS error)
               "true_lat_deg": t_lat, "true_lon_deg": t_lon, "true_alt_amsl_m": t_alt}
        self.captures.append(rec)
        if self.onboard is not None:
            r, p, y = self._attitude()
            self.onboard.capture(self.t_s, self._utc0 + self.t_s, idx, lat, lon, alt, u,
                                 (math.degrees(r), math.degrees(p), math.degrees(y)), az, el)
        if self.px4:
            q = self.quaternion(roll, el, az)
            self._broadcast(M.MAVLink_camera_image_captured_message(
                int(self.t_s * 1000), t_utc_us, 0, int(lat * 1e7), int(lon * 1e7),
                int(alt * 1000), int(u * 1000), q, idx, 1, f"sitl_{idx:04d}.jpg".encode()))
        else:
            self._broadcast(M.MAVLink_camera_feedback_message(
                int(self.t_s * 1e6), 0, 0, idx + 1, int(lat * 1e7), int(lon * 1e7), alt, u,
                roll, el, az, 0.0, 0, idx + 1))

    # --- dynamics and mission execution -----------------------------------------------
    def _step(self, dt: float) -> None:
        self.t_s += dt
        cfg = self.cfg
        # Wind gusts (Ornstein-Uhlenbeck, 3 s correlation) and a wandering GPS bias.
        for k in range(2):
            self._gust[k] += -self._gust[k] * dt / 3.0 + cfg.gust_m_s * math.sqrt(
                2 * dt / 3.0) * self.rng.gauss(0, 1)
            self._gps_bias[k] += -self._gps_bias[k] * dt / 60.0 + cfg.gps_bias_m * math.sqrt(
                2 * dt / 60.0) * self.rng.gauss(0, 1)
        if self.armed and not self.landed:
            self.battery = max(0.0, self.battery - 100.0 * dt / (cfg.battery_minutes * 60))
            if self.battery < 15.0 and not self._low_batt_rtl:
                self._low_batt_rtl = True
                self._statustext(None, M.MAV_SEVERITY_CRITICAL,
                                 "Low battery: returning to launch")
                self.set_mode("AUTO.RTL" if self.px4 else "RTL")
        if self.mission_active:
            self._mission_step()
        elif self.mode in ("AUTO.RTL", "RTL"):
            self._rtl_step()
        self._fly(dt)
        self._gimbal(dt)

    def _fly(self, dt: float) -> None:
        cfg = self.cfg
        if not self.armed or (self.landed and (self.target is None or self.target[2] <= 0.0)):
            self.vel = [0.0, 0.0, 0.0]
            return
        tgt = self.target or list(self.pos)
        err = [tgt[k] - self.pos[k] for k in range(3)]
        # Position controller: P with speed limits; wind is fought by the (ideal) wind
        # estimate, the gusts are not, and produce the hold error.
        kp = 1.2
        vd = [kp * err[0], kp * err[1], kp * err[2]]
        hs = math.hypot(vd[0], vd[1])
        vmax = self.speed_m_s
        if hs > vmax:
            vd[0], vd[1] = vd[0] * vmax / hs, vd[1] * vmax / hs
        vd[2] = max(-cfg.max_descent_m_s, min(cfg.max_climb_m_s, vd[2]))
        amax = cfg.max_accel_m_s2 * dt
        for k in range(3):
            dv = max(-amax, min(amax, vd[k] - self.vel[k]))
            self.vel[k] += dv
        gust = self._gust if not self.landed else [0.0, 0.0]
        self.pos[0] += (self.vel[0] + gust[0]) * dt
        self.pos[1] += (self.vel[1] + gust[1]) * dt
        self.pos[2] += self.vel[2] * dt
        if self.pos[2] <= 0.0:
            self.pos[2] = 0.0
            if self.vel[2] < 0 and (self.target is None or self.target[2] <= 0.0 or
                                    self.mode in ("AUTO.LAND", "LAND")):
                self._touchdown()
        else:
            self.landed = False
        # Yaw towards its target at the rate limit.
        if self.yaw_target is not None:
            d = (self.yaw_target - self.yaw_deg + 180.0) % 360.0 - 180.0
            step = cfg.max_yaw_rate_deg_s * dt
            self.yaw_deg = (self.yaw_deg + max(-step, min(step, d))) % 360.0

    def _touchdown(self) -> None:
        self.landed = True
        self.vel = [0.0, 0.0, 0.0]
        if self.armed:
            self.armed = False  # auto-disarm on landing
            self._statustext(None, M.MAV_SEVERITY_INFO, "Landing detected, disarmed")
        if self.mission_active:
            self.mission_active = False
            self.mission_done = True
        self.target = None
        self.mode = "AUTO.LOITER" if self.px4 else "LAND"

    def _gimbal(self, dt: float) -> None:
        step = self.cfg.gimbal_pitch_rate_deg_s * dt
        d = self.gimbal_pitch_target - self.gimbal_pitch_deg
        self.gimbal_pitch_deg += max(-step, min(step, d))
        dy = (self.gimbal_yaw_target - self.gimbal_yaw_deg + 180.0) % 360.0 - 180.0
        self.gimbal_yaw_deg = (self.gimbal_yaw_deg + max(-step, min(step, dy))) % 360.0 \
            if self.gimbal_yaw_absolute or abs(self.gimbal_yaw_target) > 1e-9 else 0.0

    def _rtl_step(self) -> None:
        rtl_alt = self.params.get("RTL_RETURN_ALT", self.params.get("RTL_ALT", 3000) / 100)
        phase = getattr(self, "_rtl_phase", 0)
        if phase == 0:
            self.target = [self.pos[0], self.pos[1], max(self.pos[2], float(rtl_alt))]
            if abs(self.pos[2] - self.target[2]) < 0.5:
                self._rtl_phase = 1
        elif phase == 1:
            self.target = [0.0, 0.0, self.target[2]]
            if math.hypot(self.pos[0], self.pos[1]) < 1.0:
                self._rtl_phase = 2
        else:
            self.target = [0.0, 0.0, -1e9]

    def _reached(self, tgt, radius: float) -> bool:
        return (math.hypot(tgt[0] - self.pos[0], tgt[1] - self.pos[1]) <= max(radius, 0.5)
                and abs(tgt[2] - self.pos[2]) <= 0.5)

    def _mission_step(self) -> None:
        items = self.missions[0]
        if self.current_seq >= len(items):
            self._finish_mission()
            return
        it = items[self.current_seq]
        cmd = it["command"]
        if not self._item_started:
            self._item_started = True
            self._begin_item(it)
            if cmd not in NAV_COMMANDS:
                self._advance()
            return
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            if self.pos[2] >= self.target[2] - 0.5:
                self._advance()
        elif cmd == M.MAV_CMD_NAV_WAYPOINT:
            if self._delay_until is None:
                if self._reached(self.target, it["param2"] or 1.0):
                    hold = it["param1"] if not self.px4 else 0.0
                    self._delay_until = self.t_s + max(0.0, hold)
            elif self.t_s >= self._delay_until:
                self._advance()
        elif cmd in (M.MAV_CMD_NAV_DELAY, M.MAV_CMD_NAV_LOITER_TIME):
            if self.t_s >= self._delay_until:
                self._advance()
        elif cmd in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
            if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._rtl_step()
            if self.landed:
                self._finish_mission()

    def _begin_item(self, it: dict) -> None:
        cmd = it["command"]
        self._delay_until = None
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            self.landed = False
            self.target = [self.pos[0], self.pos[1], float(it["z"])]
        elif cmd == M.MAV_CMD_NAV_WAYPOINT:
            e, n = self.lla2enu(it["x"], it["y"])
            z = float(it["z"]) if it["frame"] in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else \
                float(it["z"]) - self.cfg.home_alt_amsl_m
            self.target = [e, n, z]
            if it["param4"] == it["param4"]:  # PX4 and ArduPilot accept yaw here
                self.yaw_target = float(it["param4"]) % 360.0
        elif cmd == M.MAV_CMD_NAV_DELAY:
            self._delay_until = self.t_s + max(0.0, it["param1"])
        elif cmd == M.MAV_CMD_NAV_LOITER_TIME:
            self._delay_until = self.t_s + max(0.0, it["param1"])
        elif cmd == M.MAV_CMD_NAV_LAND:
            self.target = [self.pos[0], self.pos[1], -1e9]
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._rtl_phase = 0
        else:
            self.command(cmd, [it["param1"], it["param2"], it["param3"], it["param4"], it["x"],
                               it["y"], it["z"]])

    def _advance(self) -> None:
        items = self.missions[0]
        it = items[self.current_seq]
        if it["command"] in NAV_COMMANDS:
            self._broadcast(M.MAVLink_mission_item_reached_message(self.current_seq))
        self.current_seq += 1
        self._item_started = False
        if self.current_seq >= len(items):
            self._finish_mission()
        self._mission_current()

    def _finish_mission(self) -> None:
        if not self.mission_done:
            self.mission_done = True
            self.mission_active = False
            self.target = list(self.pos) if not self.landed else None
            self.mode = "AUTO.LOITER" if self.px4 else ("AUTO" if not self.landed else "LAND")
            self._mission_current()


def run_sitl(config: SimConfig, duration_s: float | None = None) -> SimVehicle:
    """Run a vehicle in the foreground until interrupted (or ``duration_s`` of wall time)."""
    v = SimVehicle(config).start()
    try:
        t0 = time.monotonic()
        while duration_s is None or time.monotonic() - t0 < duration_s:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        v.stop()
    return v
