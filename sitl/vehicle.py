"""The built-in SITL vehicle: a simulated multicopter speaking MAVLink 2 over UDP.

It behaves towards MAVSDK, MAVProxy and QGroundControl as PX4 SITL does (or, with
``autopilot="ardupilot"``, as ArduCopter SITL) — checked against the real ones by the
golden transcripts (``sitl.transcript``): heartbeats of the autopilot, its camera and
its gimbal, AUTOPILOT_VERSION, parameters, the mission protocol, arming, take-off,
modes, reposition, mission execution with gimbal and camera commands, telemetry, and one
CAMERA_IMAGE_CAPTURED (PX4: camera attitude) or CAMERA_FEEDBACK (ArduPilot: vehicle
attitude) per photo.

This module composes the parts: :mod:`sitl.link` (sockets, faults), :mod:`sitl.protocol`
(mission protocol, parameters), :mod:`sitl.commands`, :mod:`sitl.executor` (the
mission), :mod:`sitl.dynamics` (airframe, wind, GPS), :mod:`sitl.payload` (camera,
gimbal) and :mod:`sitl.onboard_log`.

Time: the simulation advances in fixed steps of ``DT_S`` simulated seconds, paced to
``speedup`` times the wall clock. Everything the flight depends on is a function of the
seed and of the steps since the last arming or mission start; the wall clock paces the
loop and the telemetry only (see :mod:`sitl.dynamics`).
"""

from __future__ import annotations

import random
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import personality as P
from sitl.commands import Commands
from sitl.dynamics import AP_ANGLE_MAX_DEG, GROUND_TARGET_M, PX4_TILT_MAX_DEG, Airframe, Limits
from sitl.errors import SitlError
from sitl.executor import MissionRunner
from sitl.geo import Home, xy_scale
from sitl.link import Faults, Link, Links
from sitl.mount import ServoMount
from sitl.payload import report_shot
from sitl.pilot import Pilot
from sitl.onboard_log import OnboardLog, quaternion_ned
from sitl.payload import CAMERA_COMPID, GIMBAL_COMPID, Camera, Gimbal, Shot
from sitl.protocol import MissionServer, Params
from sitl.telemetry import Telemetry

DT_S = 0.02                 # simulated seconds per step
PX4_MISSION_TAKE_S = 0.0    # see SimConfig.mission_take_s
LOW_BATTERY_PERCENT = 15.0
# ArduPilot stores (and gives back) the non-INT frame of an item, and DO items as GLOBAL.
APM_STORED_FRAME = {M.MAV_FRAME_GLOBAL_INT: M.MAV_FRAME_GLOBAL,
                    M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                    M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: M.MAV_FRAME_GLOBAL_TERRAIN_ALT,
                    M.MAV_FRAME_MISSION: M.MAV_FRAME_GLOBAL}
APM_TRIGGER_BUSY_S = 0.1  # a servo camera takes no photo while its trigger pulse lasts

__all__ = ["SimVehicle", "SimConfig", "Faults", "run_sitl", "DT_S"]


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
    auto_options: int = 0           # ArduCopter AUTO_OPTIONS (bit 0: arm in AUTO)
    # PX4: a new mission is usable this long after its upload ACK (mission mode and
    # MISSION_START refused before). The real SIH took one at once in every try here
    # (4 of 4, DO_SET_MODE right after the ACK); issue 14 saw ~0.1 s through MAVSDK.
    mission_take_s: float = PX4_MISSION_TAKE_S
    # Parameters over the personality's defaults, as a vehicle boots with them, e.g.
    # {"CAM1_TYPE": 0} (ArduCopter without a camera) or {"TRIG_MODE": 0} (stock PX4 SITL).
    params: dict = field(default_factory=dict)
    # PX4: every mission reports finished as soon as it starts and the vehicle lands (what
    # the real one did with a mission it had flown before, issue 14 item 2, when its
    # current item was not reset): the "finished mission" drill.
    mission_finished_at_start: bool = False
    # MAVLink 2 signing (sitl.signing): 32 bytes; sent messages are signed, unsigned or
    # wrongly signed ones received are dropped and counted (stats["rejected_unsigned"]).
    signing_key: bytes | None = None


class SimVehicle:
    """The simulated vehicle; ``start()`` runs it in a thread, ``stop()`` ends it."""

    SYSID, COMPID = 1, M.MAV_COMP_ID_AUTOPILOT1

    def __init__(self, config: SimConfig | None = None):
        self.cfg = cfg = config or SimConfig()
        if cfg.autopilot not in ("px4", "ardupilot"):
            raise SitlError(f"autopilot {cfg.autopilot!r}: use px4 or ardupilot")
        if not cfg.speedup > 0:
            raise SitlError(f"speedup {cfg.speedup!r}: must be > 0")
        if cfg.signing_key is not None and len(bytes(cfg.signing_key)) != 32:
            raise SitlError(f"signing_key: {len(bytes(cfg.signing_key))} bytes, needs 32")
        self.px4 = cfg.autopilot == "px4"
        self.home = Home(cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_amsl_m)
        self.step_n = 0
        self._wall0 = time.monotonic()
        self.frame = Airframe(Limits(cfg.max_speed_m_s, cfg.max_accel_m_s2, cfg.max_climb_m_s,
                                     cfg.max_descent_m_s, cfg.max_yaw_rate_deg_s),
                              cfg.seed, cfg.gust_m_s, cfg.gps_noise_m, cfg.gps_bias_m,
                              (cfg.wind_e_m_s, cfg.wind_n_m_s))
        self.frame.max_tilt_deg = PX4_TILT_MAX_DEG if self.px4 else AP_ANGLE_MAX_DEG
        self.gimbal = Gimbal(cfg.gimbal_pitch_rate_deg_s)
        self.camera = Camera()
        self.armed = False
        self.taking_off = False
        self.mode = "POSCTL" if self.px4 else "STABILIZE"
        self.missions: dict[int, list] = {0: [], 1: [], 2: []}
        self.runner = MissionRunner(self)
        self._mission_ready_step = 0
        self._trigger_free_step = 0
        self.captures: list[dict] = []  # what the vehicle sent, for tests
        self._acks_lost: set[int] = set()  # Faults.lose_first_ack_of done
        self._texts_next_step: list[str] = []  # STATUSTEXTs due after this step's answers
        self.battery = cfg.faults.battery_start_percent
        self.battery_at_arm = self.battery
        self._low_batt_rtl = False
        self._glitch_told = False
        self.pilot = Pilot(self)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        defaults = P.default_params(self.px4, cfg.takeoff_alt_m, cfg.rtl_alt_m)
        if not self.px4:
            defaults["AUTO_OPTIONS"] = float(cfg.auto_options)
        defaults.update({k: float(v) for k, v in cfg.params.items()})
        self.params = Params(self, defaults)
        # Both start their camera driver at boot from these (ArduPilot AP_Camera::init,
        # CAM1_TYPE "reboot required"; PX4 rcS starts camera_trigger only for TRIG_MODE >
        # 0): a value set later takes effect after a restart.
        self.camera_fitted = defaults.get("TRIG_MODE" if self.px4 else "CAM1_TYPE", 1) != 0
        self.links = Links(cfg.host, (cfg.api_port, cfg.gcs_port), self.SYSID, cfg, cfg.seed)
        self.missions_srv = MissionServer(self)
        self.commands = Commands(self)
        self.telemetry = Telemetry(self)
        self.errors: list[str] = []
        self._utc0 = time.time()  # the onboard log's clock: UTC at boot + simulated time
        self.onboard = OnboardLog(Path(cfg.onboard_log), cfg.autopilot, defaults) \
            if cfg.onboard_log else None
        # AP_Mount picks its backend at boot from MNT1_TYPE, PX4's gimbal its output
        self.gimbal.servo = ServoMount.from_px4_params(defaults) if self.px4 else \
            ServoMount.from_params(defaults)

    # --- lifecycle ---------------------------------------------------------------
    def start(self) -> "SimVehicle":
        self._thread = threading.Thread(target=self._run, name="fly-plan-sitl", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.links.close()
        if self.onboard is not None:
            self.onboard.close()

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    @property
    def t_s(self) -> float:
        """Simulated seconds since boot (a whole number of steps)."""
        return self.step_n * DT_S

    @property
    def wall_s(self) -> float:
        return time.monotonic() - self._wall0

    @staticmethod
    def steps(seconds: float) -> int:
        """Whole steps of a simulated duration (rounded, so 1.31 s is 66 steps)."""
        return int(round(seconds / DT_S))

    @property
    def stats(self) -> dict:
        return self.links.stats

    # --- compatibility views (tests and callers read these) ---------------------------
    @property
    def landed(self) -> bool:
        return self.frame.landed

    @property
    def pos_enu_m(self) -> list[float]:
        return self.frame.pos_enu_m

    @property
    def current_seq(self) -> int:
        return self.runner.current_seq

    @property
    def mission_active(self) -> bool:
        return self.runner.active

    @property
    def mission_done(self) -> bool:
        return self.runner.done

    @property
    def image_index(self) -> int:
        return self.camera.image_index

    def enu2lla(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        return self.home.to_lla(e, n, u)

    def lla2enu(self, lat: float, lon: float) -> tuple[float, float]:
        return self.home.to_en(lat, lon)

    quaternion = staticmethod(quaternion_ned)  # NED (w, x, y, z) of Z-Y-X Euler degrees

    # --- the loop ----------------------------------------------------------------
    def _run(self) -> None:
        next_wall = time.monotonic()
        while not self._stop.is_set():
            self._receive()
            self._step()
            self.telemetry.periodic(self.wall_s)
            for link in self.links.items:
                self.missions_srv.tick(link)
            self.links.flush(self.t_s)
            next_wall += DT_S / self.cfg.speedup
            delay = next_wall - time.monotonic()
            if delay > 0:
                time.sleep(min(delay, 0.05))
            elif delay < -0.5:
                next_wall = time.monotonic()  # running behind: do not try to catch up

    def _receive(self) -> None:
        for link, msg in self.links.receive(self.t_s):
            try:
                self._handle(link, msg)
                self.telemetry.state_changed()
            except Exception as exc:  # a bad message must not kill the vehicle
                self.errors.append(f"{msg.get_type()}: {exc!r}")
                self.statustext(link, M.MAV_SEVERITY_ERROR, f"sitl: {exc}"[:50])

    def _step(self) -> None:
        self.step_n += 1
        while self._texts_next_step:
            self.statustext(None, M.MAV_SEVERITY_INFO, self._texts_next_step.pop(0))
        cfg = self.cfg
        if self.armed and not self.frame.landed:
            self.battery = max(0.0, self.battery - 100.0 * DT_S / (cfg.battery_minutes * 60))
            if self.battery < LOW_BATTERY_PERCENT and not self._low_batt_rtl:
                self._low_batt_rtl = True
                self.statustext(None, M.MAV_SEVERITY_CRITICAL,
                                "Low battery: returning to launch")
                self.set_mode(P.rtl_mode(self.px4))
        self.pilot.step()
        if self.runner.active:
            self.runner.step()
        elif self.mode in ("AUTO.RTL", "RTL"):
            self.runner.rtl_step()
        if self.taking_off and self.frame.target_enu_m is not None and \
                self.frame.pos_enu_m[2] >= self.frame.target_enu_m[2] - 0.5:
            self._takeoff_done()
        if self.frame.step(DT_S, self.armed):
            self._touchdown()
        self.gimbal.step(DT_S)

    # --- sending -------------------------------------------------------------------
    def send(self, link: Link | None, msg, compid: int = M.MAV_COMP_ID_AUTOPILOT1) -> None:
        self.links.send(link, msg, compid)

    def broadcast(self, msg, compid: int = M.MAV_COMP_ID_AUTOPILOT1) -> None:
        self.links.send(None, msg, compid)

    def statustext(self, link: Link | None, severity: int, text: str) -> None:
        self.send(link, M.MAVLink_statustext_message(severity, text.encode()[:50]))

    def send_mission_current(self) -> None:
        items = self.missions[0]
        self.broadcast(M.MAVLink_mission_current_message(
            self.runner.reported_seq(), len(items), self.runner.state(), 0))

    def request_message(self, msg_id: int, link) -> int:
        """MAV_CMD_REQUEST_MESSAGE: the messages the autopilot itself answers."""
        if link is None:
            return M.MAV_RESULT_FAILED
        tb = int(self.t_s * 1000)
        answers = {
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.telemetry.autopilot_version,
            M.MAVLINK_MSG_ID_HOME_POSITION: self.telemetry.home_position,
            M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION:
                lambda: self.gimbal.manager_information(tb),
        }
        if msg_id not in answers:
            return M.MAV_RESULT_UNSUPPORTED
        self.send(link, answers[msg_id]())
        return M.MAV_RESULT_ACCEPTED

    # --- messages in ----------------------------------------------------------------
    def _handle(self, link: Link, msg) -> None:
        ts = getattr(msg, "target_system", self.SYSID)
        if ts not in (0, self.SYSID):
            return
        tc = getattr(msg, "target_component", 0)
        t = msg.get_type()
        if t in ("COMMAND_LONG", "COMMAND_INT") and tc in (CAMERA_COMPID, GIMBAL_COMPID):
            self._component_command(link, msg, tc)
            return
        handlers = {
            "PARAM_REQUEST_LIST": self.params.on_request_list,
            "PARAM_REQUEST_READ": self.params.on_request_read,
            "PARAM_SET": self.params.on_set,
            "MISSION_COUNT": self.missions_srv.on_count,
            "MISSION_ITEM_INT": self.missions_srv.on_item,
            "MISSION_ITEM": lambda lk, m: self.missions_srv.on_item(lk, m, legacy=True),
            "MISSION_REQUEST_LIST": self.missions_srv.on_request_list,
            "MISSION_REQUEST_INT": self.missions_srv.on_request,
            "MISSION_REQUEST": lambda lk, m: self.missions_srv.on_request(lk, m, legacy=True),
            "MISSION_CLEAR_ALL": self.missions_srv.on_clear_all,
            "MISSION_SET_CURRENT": self.missions_srv.on_set_current,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": lambda lk, m: self.set_mode_custom(m.custom_mode),
        }
        handler = handlers.get(t)
        if handler is not None and (tc in (0, self.COMPID) or t == "SET_MODE"):
            handler(link, msg)

    def _ack(self, link, msg, result: int, compid: int = M.MAV_COMP_ID_AUTOPILOT1) -> None:
        lose = self.cfg.faults.lose_first_ack_of
        if msg.command in lose and msg.command not in self._acks_lost:
            self._acks_lost.add(msg.command)
            return
        self.send(link, M.MAVLink_command_ack_message(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()), compid)

    def _on_command_long(self, link, msg) -> None:
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
             msg.param7]
        self._ack(link, msg, self.commands.run(msg.command, p, link))

    def _on_command_int(self, link, msg) -> None:
        scale = xy_scale(msg.frame)
        p = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x / scale, msg.y / scale,
             msg.z]
        self._ack(link, msg, self.commands.run(msg.command, p, link, msg.frame))

    def _component_command(self, link, msg, compid: int) -> None:
        """Commands for the camera or the gimbal device component."""
        tb = int(self.t_s * 1000)
        result = M.MAV_RESULT_UNSUPPORTED
        if msg.command == M.MAV_CMD_REQUEST_MESSAGE:
            info = {(CAMERA_COMPID, M.MAVLINK_MSG_ID_CAMERA_INFORMATION):
                    lambda: self.camera.information(tb),
                    (GIMBAL_COMPID, M.MAVLINK_MSG_ID_GIMBAL_DEVICE_INFORMATION):
                    lambda: self.gimbal.device_information(tb)}.get((compid, int(msg.param1)))
            if info is not None:
                self.send(link, info(), compid)
                result = M.MAV_RESULT_ACCEPTED
        elif compid == CAMERA_COMPID and msg.command == M.MAV_CMD_IMAGE_START_CAPTURE:
            self.capture()
            result = M.MAV_RESULT_ACCEPTED
        self._ack(link, msg, result, compid)

    # --- missions -------------------------------------------------------------------
    def upload_done(self, link, mtype: int, items: list[dict]) -> None:
        """A complete, accepted upload."""
        if not self.px4 and mtype == 0 and not self._takeoff_first(items) and \
                self.frame.landed:
            self.statustext(link, M.MAV_SEVERITY_WARNING, "Mission needs NAV_TAKEOFF first")
        same = mtype == 0 and _same_items(self.missions[0], items)
        if self.px4 and same and self.runner.done:
            return  # PX4 keeps an identical mission it has flown "finished"
        self.store_mission(mtype, items)
        if mtype == 0:
            self._mission_ready_step = self.step_n + self.steps(self.cfg.mission_take_s) \
                if self.px4 else 0

    @staticmethod
    def _takeoff_first(items: list[dict]) -> bool:
        return len(items) >= 2 and items[1]["command"] == M.MAV_CMD_NAV_TAKEOFF

    def store_mission(self, mtype: int, items: list[dict]) -> None:
        with self._lock:
            if not self.px4 and mtype == 0 and items:
                # (x/y keep the scale they came with: a DO item's param5 stays raw)
                items = [dict(it, frame=APM_STORED_FRAME.get(it["frame"], it["frame"]),
                              xy_frame=it.get("xy_frame", it["frame"])) for it in items]
                lat, lon, alt = self.home.to_lla(0, 0, 0)
                items[0] = dict(items[0], frame=M.MAV_FRAME_GLOBAL, xy_frame=M.MAV_FRAME_GLOBAL,
                                command=M.MAV_CMD_NAV_WAYPOINT, x=lat, y=lon,
                                z=alt)  # ArduPilot keeps its own home in item 0
            self.missions[mtype] = items
            if mtype == 0:
                self.runner.reset()

    def mission_available(self) -> bool:
        """PX4 needs a moment to take a new mission (navigator, then commander)."""
        return bool(self.missions[0]) and self.step_n >= self._mission_ready_step

    def set_current(self, seq: int) -> bool:
        if not 0 <= seq < max(1, len(self.missions[0])):
            return False
        self.runner.goto(seq)
        self.send_mission_current()
        return True

    # --- modes, arming ---------------------------------------------------------------
    def set_mode_custom(self, custom: int) -> bool:
        name = P.mode_name(self.px4, custom)
        return name is not None and self.set_mode(name)

    def set_mode(self, mode: str) -> bool:
        """Enter a flight mode by name (PX4: 'AUTO.MISSION', ...; ArduPilot: 'AUTO', ...);
        False where the autopilot refuses it (PX4: mission mode without a taken mission)."""
        if mode == "AUTO.MISSION" and not self.mission_available():
            return False
        self.mode = mode
        if mode == "AUTO.MISSION" or (mode == "AUTO" and not self.px4):
            if self.armed and self.missions[0]:
                self.runner.start()
            elif not self.px4 and self.runner.current_seq < len(self.missions[0]):
                # Disarmed, ArduCopter's AUTO starts the mission all the same (ModeAuto::
                # init): it says so, after the mode's COMMAND_ACK.
                seq = self.runner.current_seq
                self._texts_next_step.append(P.ap_mission_text(
                    seq, self.missions[0][seq]["command"]))
        elif mode in ("AUTO.RTL", "RTL"):
            self.runner.active = False
            self.runner.rtl_phase = 0
        elif mode in ("AUTO.LAND", "LAND"):
            self.runner.active = False
            self.frame.target_enu_m = [self.frame.pos_enu_m[0], self.frame.pos_enu_m[1],
                                       GROUND_TARGET_M]
        elif mode in ("AUTO.LOITER", "LOITER", "POSCTL", "GUIDED"):
            self.runner.active = False
            self.frame.hold_here()
        return True

    def arm(self, link) -> int:
        if self.cfg.faults.link_down(self.t_s):
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if not self.px4 and self.mode == "AUTO" and not (
                int(self.params.get("AUTO_OPTIONS", 0)) & P.AUTO_OPTIONS_ALLOW_ARMING):
            self.statustext(link, M.MAV_SEVERITY_CRITICAL, "Arm: AUTO mode not armable")
            return M.MAV_RESULT_FAILED
        if self.px4 and self.mode == "AUTO.MISSION" and not self.mission_available():
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if not self.armed:
            self.armed = True
            self.battery_at_arm = self.battery
            self.frame.reseed("arm")
        if self.mode in ("AUTO.MISSION", "AUTO") and self.missions[0]:
            self.runner.start()
        return M.MAV_RESULT_ACCEPTED

    def disarm(self, forced: bool) -> int:
        if not self.frame.landed and not forced:
            return M.MAV_RESULT_DENIED if not self.px4 else \
                M.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = False
        self.taking_off = False
        self.runner.active = False
        if not self.frame.landed:
            self.frame.kill()  # motors off in the air: it falls
        return M.MAV_RESULT_ACCEPTED

    def takeoff(self, alt_rel_m: float) -> None:
        self.mode = "AUTO.TAKEOFF" if self.px4 else "GUIDED"
        self.taking_off = True
        self.frame.target_enu_m = [self.frame.pos_enu_m[0], self.frame.pos_enu_m[1],
                                   alt_rel_m]

    def finished_mission_started(self) -> None:
        """PX4 in mission mode with a mission it has finished: it lands where it is (on
        the ground it disarms at once)."""
        self.mode = "AUTO.LAND"
        self.frame.target_enu_m = [self.frame.pos_enu_m[0], self.frame.pos_enu_m[1],
                                   GROUND_TARGET_M]
        if self.frame.landed and self.armed:
            self._touchdown()

    def _takeoff_done(self) -> None:
        self.taking_off = False
        if self.px4 and self.mode == "AUTO.TAKEOFF":
            self.mode = "AUTO.LOITER"

    def _touchdown(self) -> None:
        self.taking_off = False
        if self.armed:
            self.armed = False  # auto-disarm on landing
            self.statustext(None, M.MAV_SEVERITY_INFO, "Landing detected, disarmed")
        if self.runner.active:
            self.runner.active = False
            self.runner.done = True
        self.frame.target_enu_m = None
        self.mode = "AUTO.LOITER" if self.px4 else "LAND"

    def landed_state(self) -> int:
        if self.frame.landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        if self.taking_off:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.runner.landing() or self.frame.falling:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    # --- camera ----------------------------------------------------------------------
    def capture(self) -> None:
        """Take a photo: send the capture message with the pose at this instant."""
        if not self.camera_fitted:
            return  # no camera driver: the command is accepted, nothing is taken
        if not self.px4 and self.step_n < self._trigger_free_step:
            return  # ArduPilot's servo trigger is still pulsing: this shot is dropped
        self._trigger_free_step = self.step_n + self.steps(APM_TRIGGER_BUSY_S)
        idx = self.camera.next_index()
        # Shutter-instant jitter of gimbal and heading: its own stream, one per photo, so a
        # photo's draws depend on the seed and its index only.
        rng = random.Random(f"shot:{self.cfg.seed}:{idx}")
        e, n, u = self.frame.estimate_enu_m()
        lat, lon, alt = self.home.to_lla(e, n, u)
        v_roll, v_pitch = self.frame.tilt_deg()
        az, el, roll = self.gimbal.camera_attitude_deg(self.frame.yaw_deg, v_roll, v_pitch)
        demand = self.gimbal.reported_rpy_deg(v_roll, v_pitch, self.frame.yaw_deg)
        az += rng.gauss(0.0, 0.3)
        # Never exactly nadir: Euler angles of a quaternion at -90 deg pitch lose the yaw
        # (gimbal lock), and ground stations (MAVSDK included) then report it 180 deg off.
        el = max(-89.9, el + rng.gauss(0.0, 0.2))
        roll += rng.gauss(0.0, 0.2)
        shot = Shot(idx, self.t_s, int(time.time() * 1e6), lat, lon, alt, u, (az, el, roll),
                    (v_roll, v_pitch, self.frame.yaw_deg))
        t_lat, t_lon, t_alt = self.home.to_lla(*self.frame.pos_enu_m)
        self.captures.append({
            "image_index": idx, "time_s": self.t_s, "lat_deg": lat, "lon_deg": lon,
            "alt_amsl_m": alt, "alt_rel_m": u, "azimuth_deg": az, "elevation_deg": el,
            "roll_deg": roll, "mission_seq": self.runner.current_seq,
            "vehicle_roll_deg": v_roll, "vehicle_pitch_deg": v_pitch,
            "vehicle_yaw_deg": self.frame.yaw_deg,
            # where the camera really was (the reported position carries GPS error)
            "true_lat_deg": t_lat, "true_lon_deg": t_lon, "true_alt_amsl_m": t_alt})
        if self.onboard is not None:
            self.onboard.capture(self.t_s, self._utc0 + self.t_s, idx, lat, lon, alt, u,
                                 shot.vehicle_deg, az, el,
                                 demand if self.gimbal.servo is not None else None)
        report_shot(self, shot, demand, (az, el, roll))


def _same_items(a: list[dict], b: list[dict]) -> bool:
    keys = ("frame", "command", "param1", "param2", "param3", "param4", "x", "y", "z")
    return len(a) == len(b) and all(
        all(x[k] == y[k] or (x[k] != x[k] and y[k] != y[k]) for k in keys)
        for x, y in zip(a, b))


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
