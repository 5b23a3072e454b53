"""The pre-flight checklist: what a pilot checks in QGroundControl or Mission Planner before
a survey, read from the vehicle itself before anything is uploaded.

Each :class:`Check` is one line, pass or fail, with the value the vehicle reported. A
failed check refuses the flight in one line naming it (:class:`ChecklistError`, exit 2)
unless ``--override NAME`` names it. The parameters read are the autopilots' own (read in
their sources):

* PX4: ``NAV_DLL_ACT`` (commander: 0 disabled, 1 hold, 2 return, 3 land, 5 terminate, 6
  disarm), ``COM_LOW_BAT_ACT`` (0 warning, 1 return (older), 2 land, 3 return at critical
  then land at emergency), ``GF_ACTION`` (navigator/geofence_params.c: 0 none, 1 warning, 2
  hold, 3 return, 4 terminate, 5 land) with a fence (``GF_MAX_HOR_DIST`` /
  ``GF_MAX_VER_DIST`` > 0, or fence items on the vehicle), ``RTL_RETURN_ALT`` (m above
  home), the camera trigger (``TRIG_MODE``, ``TRIG_INTERFACE``) and gimbal
  (``MNT_MODE_IN``, ``MNT_MIN_PITCH``), wind from ``WIND_COV``.
* ArduCopter: ``FS_GCS_ENABLE`` (0 disabled, 1 RTL, 2 continue the mission in AUTO
  (deprecated), 3 SmartRTL or RTL, 4 SmartRTL or land, 5 land, 6 DO_LAND_START or RTL, 7
  brake or land), ``BATT_FS_LOW_ACT`` (0 none, 1 land, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL
  or land, 5 terminate, 6 DO_LAND_START or RTL, 7 brake or land), ``FENCE_ENABLE``,
  ``FENCE_TYPE``, ``FENCE_ACTION`` (0 report only), ``RTL_ALT`` (cm above home),
  ``CAM1_TYPE``, ``MNT1_TYPE``, ``MNT1_PITCH_MIN/MAX``, ``EKF_STATUS_REPORT`` and wind
  from ``WIND``.
* Both: the heartbeat rate, ``GPS_RAW_INT`` fix type and satellites, the home position,
  ``SYS_STATUS`` battery and sensor health (present, enabled and not healthy is a fail).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

from mission.build import Mission
from mission.flight.errors import FlightError
from mission.flight.link import _Link
from mission.frames import horizontal_distance_m

CHECKS = ("link", "gps", "home", "battery", "health", "camera", "gimbal", "fence",
          "rtl_alt", "failsafe", "wind")
HEARTBEAT_MIN_HZ = 0.5
GPS_MIN_FIX, GPS_MIN_SATELLITES = 3, 6   # GPS_FIX_TYPE_3D_FIX
HOME_TOLERANCE_M = 50.0
WIND_MAX_M_S = 10.0                        # a small multicopter's photo-survey limit
HEALTH_WAIT_S = 30.0                       # for an EKF still converging after boot
RTL_CLEARANCE_M = 5.0                      # (at least) above the highest ground on the way home
PX4_DLL_OK = {2: "return", 3: "land"}
PX4_LOW_BAT_OK = {1: "return", 2: "land", 3: "return, then land"}
PX4_GF_OK = {2: "hold", 3: "return", 5: "land"}
AP_GCS_OK = {1: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or land", 5: "land",
             6: "DO_LAND_START or RTL", 7: "brake or land"}
AP_BATT_OK = {1: "land", 2: "RTL", 3: "SmartRTL or RTL", 4: "SmartRTL or land",
              6: "DO_LAND_START or RTL", 7: "brake or land"}
# EKF_STATUS_REPORT: attitude, horizontal velocity, absolute horizontal and vertical position
EKF_NEEDED = 1 | 2 | 16 | 32
EKF_BAD = {128: "constant position mode", 1024: "uninitialised", 32768: "GPS glitching"}
PREARM_BIT = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK


class ChecklistError(FlightError):
    """A pre-flight check failed and was not overridden; nothing was uploaded."""


@dataclass(frozen=True)
class Check:
    """One line of the checklist: its name, whether it passed, the value, what is needed."""

    name: str
    ok: bool
    value: str
    need: str = ""
    overridden: bool = False

    @property
    def status(self) -> str:
        return "pass" if self.ok else ("OVERRIDDEN" if self.overridden else "FAIL")


@dataclass(frozen=True)
class Inputs:
    """What the checklist needs besides the vehicle: the mission, the site's home, the
    highest ground between the last photo of each sortie and home (AMSL, from the DEM), the
    battery share the longest sortie needs (with the reserve), and MAVSDK's health (PX4)."""

    mission: Mission
    home_path_terrain_max_amsl_m: float | None = None
    battery_needed_percent: float | None = None
    mavsdk_health: dict | None = None
    set_params: bool = False
    overrides: tuple[str, ...] = ()


def battery_needed_percent(m: Mission, sortie: int | None = None) -> float:
    """Battery share (%) a sortie (default: the longest) takes, plus the mission's reserve."""
    v = m.vehicle
    times = [s.flight_time_s for s in m.sorties] if sortie is None else \
        [m.sorties[sortie - 1].flight_time_s]
    return min(100.0, 100.0 * (max(times, default=0.0) / (60.0 * v.battery_minutes)
                               + v.reserve_fraction))


# --- one check each ---------------------------------------------------------------------
def link_check(rec, lt: float) -> Check:
    hz = rec.heartbeat_hz
    rx = rec.received_fraction
    quality = f", {100 * rx:.0f} % of packets received" if rx is not None else ""
    if hz is None:
        return Check("link", False, f"{rec.state.heartbeats} heartbeat(s){quality}",
                     f">= {HEARTBEAT_MIN_HZ:g} Hz heartbeats")
    up = rec.silence_s < lt
    return Check("link", up and hz >= HEARTBEAT_MIN_HZ,
                 f"heartbeat {hz:.1f} Hz{quality}" + ("" if up else
                                                      f", silent {rec.silence_s:.1f} s"),
                 f">= {HEARTBEAT_MIN_HZ:g} Hz heartbeats")


def gps_check(rec) -> Check:
    g = rec.latest.get("GPS_RAW_INT")
    need = f"fix type >= {GPS_MIN_FIX} (3D), >= {GPS_MIN_SATELLITES} satellites"
    if g is None:
        return Check("gps", False, "no GPS_RAW_INT", need)
    names = {0: "no GPS", 1: "no fix", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTK float",
             6: "RTK fixed", 7: "static", 8: "PPP"}
    sats = g.satellites_visible if g.satellites_visible != 255 else None
    ok = g.fix_type >= GPS_MIN_FIX and (sats or 0) >= GPS_MIN_SATELLITES
    return Check("gps", ok, f"fix type {g.fix_type} ({names.get(g.fix_type, '?')}), "
                 f"{'?' if sats is None else sats} satellites", need)


def home_check(m: Mission, home: tuple[float, float] | None) -> Check:
    need = f"set, within {HOME_TOLERANCE_M:g} m of the site's home"
    if home is None:
        return Check("home", False, "no home position", need)
    d = horizontal_distance_m(m.home_lat_deg, m.home_lon_deg, *home)
    return Check("home", d <= HOME_TOLERANCE_M,
                 f"({home[0]:.6f}, {home[1]:.6f}), {d:.0f} m from the site's home "
                 f"({m.home_lat_deg:.6f}, {m.home_lon_deg:.6f})", need)


def battery_check(rec, needed: float | None) -> Check:
    pct = rec.battery_percent
    need = f">= {needed:.0f} % (the longest sortie and the reserve)" if needed else "reported"
    if pct is None or pct < 0:  # -1: the autopilot does not estimate it
        return Check("battery", False, "not reported", need)
    return Check("battery", needed is None or pct >= needed, f"{pct:.0f} %", need)


def _sensor_names(bits: int) -> str:
    from pymavlink.dialects.v20 import ardupilotmega as M
    names = [e.name.replace("MAV_SYS_STATUS_", "").lower()
             for k, e in M.enums["MAV_SYS_STATUS_SENSOR"].items() if k & bits and k]
    return ", ".join(names) or hex(bits)


def health_check(rec, mavsdk_health: dict | None) -> Check:
    """SYS_STATUS sensors (present, enabled, unhealthy), ArduPilot's EKF report, MAVSDK's
    health (PX4)."""
    s = rec.latest.get("SYS_STATUS")
    bad, later = [], ""
    if s is not None:
        sick = s.onboard_control_sensors_present & s.onboard_control_sensors_enabled & \
            ~s.onboard_control_sensors_health
        if sick & PREARM_BIT:  # not a sensor: a vehicle just booted passes them later, and
            later = "; pre-arm checks not passed yet (arming waits for them)"  # arm() waits
        if sick & ~PREARM_BIT:
            bad.append(f"unhealthy: {_sensor_names(sick & ~PREARM_BIT)}")
    ekf = rec.latest.get("EKF_STATUS_REPORT")
    if ekf is not None:
        flags = int(ekf.flags)
        if flags & EKF_NEEDED != EKF_NEEDED:
            bad.append(f"EKF flags {flags:#x} lack {EKF_NEEDED & ~flags:#x}")
        bad += [f"EKF {text}" for bit, text in EKF_BAD.items() if flags & bit]
    # MAVSDK's flags are shown, not judged: it fills some from messages a vehicle need not
    # send (LOCAL_POSITION_NED, PX4's arming-check events) and holds False until then.
    said = [k[3:].replace("_ok", "") for k, ok in (mavsdk_health or {}).items() if not ok]
    note = f"; MAVSDK health not (yet) ok: {', '.join(said)}" if said else \
        ("; MAVSDK health ok" if mavsdk_health else "")
    if s is None and ekf is None:
        return Check("health", False, "no SYS_STATUS" + note, "every enabled sensor healthy")
    seen = " and ".join(x for x, y in (("SYS_STATUS", s), ("EKF_STATUS_REPORT", ekf)) if y)
    return Check("health", not bad, ("; ".join(bad) if bad else f"healthy ({seen})") + later
                 + note, "every enabled sensor healthy")


def wind_check(rec) -> Check:
    """The wind the vehicle estimates. Its estimators see wind only in flight (ArduPilot's
    from the drag it measures, PX4's from the airframe's tilt): on the ground they report
    0, which is "unknown until airborne" (the flight checks again once in the air)."""
    w, cov = rec.latest.get("WIND"), rec.latest.get("WIND_COV")
    need = f"<= {WIND_MAX_M_S:g} m/s"
    speed = frm = src = None
    if w is not None:  # ArduPilot: the direction it blows from
        speed, frm, src = w.speed, w.direction % 360, "WIND"
    elif cov is not None and math.isfinite(cov.wind_x) and math.isfinite(cov.wind_y):
        speed = math.hypot(cov.wind_x, cov.wind_y)  # PX4: north, east components
        frm, src = math.degrees(math.atan2(-cov.wind_y, -cov.wind_x)) % 360, "WIND_COV"
    if speed is None:
        return Check("wind", True, "not reported by the vehicle", need)
    if speed < 0.05 and not rec.state.armed:
        return Check("wind", True, f"unknown until airborne (the vehicle on the ground "
                     f"reports {speed:.1f} m/s; checked again in the air)", need)
    if speed < 0.05:  # ArduPilot's EKF3 estimates none without drag fusion: not calm
        return Check("wind", True, "not estimated: 0.0 m/s reported in flight (ArduPilot "
                     "estimates wind only with EKF3 drag fusion, EK3_DRAG_BCOEF_X/Y)", need)
    return Check("wind", speed <= WIND_MAX_M_S, f"{speed:.1f} m/s from {frm:.0f} deg ({src})",
                 need)


def rtl_check(m: Mission, param: str, rtl_rel_m: float | None,
              terrain_max_amsl_m: float | None) -> Check:
    if rtl_rel_m is None:
        return Check("rtl_alt", False, f"{param}: no answer", "above the ground on the way home")
    alt = m.home_alt_amsl_m + rtl_rel_m
    if terrain_max_amsl_m is None:
        return Check("rtl_alt", True, f"{param} {rtl_rel_m:g} m ({alt:.1f} m AMSL); no "
                     "terrain given", "above the ground on the way home")
    need_m = terrain_max_amsl_m + RTL_CLEARANCE_M
    return Check("rtl_alt", alt >= need_m,
                 f"{param} {rtl_rel_m:g} m = {alt:.1f} m AMSL; ground on the way home up "
                 f"to {terrain_max_amsl_m:.1f} m",
                 f">= {need_m:.1f} m AMSL (+{RTL_CLEARANCE_M:g} m)")


def _action(link: _Link, name: str, ok: dict[int, str]) -> tuple[bool, str]:
    v = _param(link, name)
    if v is None:
        return False, f"{name}: no answer"
    return int(v) in ok, f"{name} {int(v)} ({ok.get(int(v), 'not RTL/land')})"


def failsafe_check(link: _Link, px4: bool) -> Check:
    pairs = ((("NAV_DLL_ACT", PX4_DLL_OK), ("COM_LOW_BAT_ACT", PX4_LOW_BAT_OK)) if px4 else
             (("FS_GCS_ENABLE", AP_GCS_OK), ("BATT_FS_LOW_ACT", AP_BATT_OK)))
    got = [_action(link, name, ok) for name, ok in pairs]
    return Check("failsafe", all(ok for ok, _ in got), ", ".join(t for _, t in got),
                 "link loss and low battery: RTL or land")


def _fence_items(link: _Link) -> int | None:
    """Items of the vehicle's stored fence (MISSION_REQUEST_LIST, mission_type FENCE)."""
    link.rec.flush("MISSION_COUNT")
    link.mav.mission_request_list_send(*link.target, 1)
    msg = link.rec.take("MISSION_COUNT", 1.5, lambda c: getattr(c, "mission_type", 0) == 1)
    if msg is not None:
        link.mav.mission_ack_send(*link.target, 0, 1)  # end the exchange, as QGC does
    return None if msg is None else int(msg.count)


def fence_check(link: _Link, px4: bool) -> Check:
    items = _fence_items(link)
    stored = f", {items} fence item(s)" if items is not None else ""
    if px4:
        act, hor, ver = (_param(link, n) for n in ("GF_ACTION", "GF_MAX_HOR_DIST",
                                                 "GF_MAX_VER_DIST"))
        has = (hor or 0) > 0 or (ver or 0) > 0 or (items or 0) > 0
        ok = act is not None and int(act) in PX4_GF_OK and has
        return Check("fence", ok, f"GF_ACTION {_num(act)}, GF_MAX_HOR_DIST {_num(hor)} m, "
                     f"GF_MAX_VER_DIST {_num(ver)} m{stored}",
                     "GF_ACTION hold/return/land and a fence")
    en, typ, act = (_param(link, n) for n in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION"))
    ok = en == 1 and (typ or 0) > 0 and act is not None and int(act) != 0
    return Check("fence", ok, f"FENCE_ENABLE {_num(en)}, FENCE_TYPE {_num(typ)}, "
                 f"FENCE_ACTION {_num(act)}{stored}", "enabled, an action other than report")


def _param(link: _Link, name: str) -> float | None:
    """A parameter, asked up to 4 times (a busy or lossy link drops some answers); once a
    vehicle has left one unanswered and answered none, 2 tries each (it may serve none).
    A vehicle that has answered one serves them: a miss then is the link's, so each
    keeps its 4 tries (the soak at 20 % loss ended 3 of 20 flights here otherwise)."""
    silent = getattr(link, "_unanswered", False) and not getattr(link, "_answered", False)
    v = link.param(name, tries=2 if silent else 4, timeout_s=1.5)
    if v is None:
        link._unanswered = True
    else:
        link._answered = True
    return v


def _num(v) -> str:
    return "?" if v is None else f"{v:g}"


# --- camera and gimbal (issue 14: no photo without them) -------------------------------------
def _pitch_range(m: Mission) -> tuple[float, float]:
    p = [w.gimbal_pitch_deg for s in m.sorties for w in s.waypoints if w.photo >= 0]
    return (min(p), max(p)) if p else (0.0, 0.0)


def px4_payload_checks(m: Mission, link: _Link, set_params: bool) -> tuple[Check, Check, list]:
    """(camera, gimbal, parameters set) of TRIG_MODE / TRIG_INTERFACE / MNT_MODE_IN /
    MNT_MIN_PITCH: whether photos happen, and at the plan's angles."""
    want = {"TRIG_MODE": (lambda v: v in (1, 2, 3, 4), 1, "1 (trigger on command)"),
            "TRIG_INTERFACE": (lambda v: v == 3, 3, "3 (MAVLink camera)"),
            "MNT_MODE_IN": (lambda v: v in (3, 4), 4, "4 (MAVLink gimbal v2)")}
    have, problems, done = {}, {}, []
    for name, (ok, value, text) in want.items():
        have[name] = _param(link, name)
        if have[name] is not None and not ok(int(have[name])):
            problems[name] = f"{name} is {int(have[name])}, needs {text}"
            if set_params:
                link.set_param(name, value, integer=True)
                done.append(problems[name])
    lo, _ = _pitch_range(m)
    mp = _param(link, "MNT_MIN_PITCH")
    link.rec.mount = _px4_mount(link, mp)
    if mp is not None and mp > lo + 0.5:
        problems["MNT_MIN_PITCH"] = (f"MNT_MIN_PITCH is {mp:g}, needs <= {lo:.1f} (the "
                                     f"plan's steepest photo)")
        if set_params:
            link.set_param("MNT_MIN_PITCH", float(math.floor(lo)))
            done.append(problems["MNT_MIN_PITCH"])
    cam = _payload_line("camera", ("TRIG_MODE", "TRIG_INTERFACE"), have, problems,
                        "MAVLink camera trigger")
    gim = _payload_line("gimbal", ("MNT_MODE_IN", "MNT_MIN_PITCH"), {**have, "MNT_MIN_PITCH": mp},
                        problems, f"MAVLink gimbal, pitch down to {lo:.0f} deg")
    mount = link.rec.mount
    if gim.ok and mount is not None and mount.servo and not mount.stabilised:
        gim = replace(gim, value=gim.value + "; AUX mount not stabilised (MNT_MODE_OUT 0, "
                      "MNT_DO_STAB 0): the airframe's lean (wind) tilts every photo")
    return cam, gim, done


def ap_payload_checks(m: Mission, link: _Link, set_params: bool) -> tuple[Check, Check, list]:
    """(camera, gimbal, parameters set that need a restart) of CAM1_TYPE / MNT1_TYPE and the
    gimbal's pitch limits (read live by AP_Mount: set without a restart)."""
    lo, hi = _pitch_range(m)
    have = {n: _param(link, n) for n in ("CAM1_TYPE", "MNT1_TYPE", "MNT1_PITCH_MIN",
                                       "MNT1_PITCH_MAX")}
    link.rec.mount = _ap_mount(link, have)
    problems, done = {}, []
    if have["CAM1_TYPE"] == 0:
        problems["CAM1_TYPE"] = "CAM1_TYPE is 0, needs a camera type (1 servo, 2 relay, ...)"
    if have["MNT1_TYPE"] == 0 and (lo < -0.5 or hi > 0.5):
        problems["MNT1_TYPE"] = "MNT1_TYPE is 0, needs a gimbal type (1 servo, ...)"
    for name in ("CAM1_TYPE", "MNT1_TYPE"):
        if name in problems and set_params:
            link.set_param(name, 1)
            done.append(problems[name])
    if have["MNT1_TYPE"]:
        for name, bad, want, sign in (
                ("MNT1_PITCH_MIN", (have["MNT1_PITCH_MIN"] or -90) > lo + 0.5, math.floor(lo), "<="),
                ("MNT1_PITCH_MAX", (have["MNT1_PITCH_MAX"] or 90) < hi - 0.5, math.ceil(hi), ">=")):
            if bad and set_params:
                link.set_param(name, want)
            elif bad:
                problems[name] = (f"{name} is {have[name]:g}, needs {sign} {want} (the "
                                  f"plan's photos)")
    cam = _payload_line("camera", ("CAM1_TYPE",), have, problems, "a camera type")
    gim = _payload_line("gimbal", ("MNT1_TYPE", "MNT1_PITCH_MIN", "MNT1_PITCH_MAX"), have,
                        problems, f"a gimbal, pitch {lo:.0f} to {hi:.0f} deg")
    mount = link.rec.mount
    if gim.ok and mount is not None and mount.servo and not mount.roll_axis:
        gim = replace(gim, value=gim.value + "; servo mount without a roll servo: the "
                      "airframe's roll (wind) tilts every photo")
    return cam, gim, done


def _px4_mount(link: _Link, min_pitch):
    """The mount model for the recorder (mission.mount): an AUX output reports body-frame
    angles (its stabilisation, MNT_DO_STAB, and range decide the camera)."""
    from mission.mount import px4_mount
    params = {"MNT_MIN_PITCH": min_pitch}
    for name in ("MNT_MODE_OUT", "MNT_MAX_PITCH", "MNT_DO_STAB", "MNT_RANGE_ROLL"):
        params[name] = link.param(name, tries=2, timeout_s=1.0)
    return px4_mount({k: v for k, v in params.items() if v is not None})


def _ap_mount(link: _Link, have: dict):
    """The mount model the recorder composes photos with (mission.mount): for a servo
    mount, which servos it has (a roll axis only where a servo is the mount's roll)."""
    from mission.mount import AP_SERVO, ardupilot_mount
    params = {k: v for k, v in have.items() if v is not None}
    if have.get("MNT1_TYPE") == AP_SERVO:
        for i in range(1, 17):
            v = link.param(f"SERVO{i}_FUNCTION", tries=2, timeout_s=1.0)
            if v is None:
                break  # a vehicle that does not answer: no roll servo assumed
            params[f"SERVO{i}_FUNCTION"] = v
    return ardupilot_mount(params)


def _payload_line(name: str, params, have: dict, problems: dict, need: str) -> Check:
    bad = [problems[p] for p in params if p in problems]
    if bad:
        return Check(name, False, "; ".join(bad), need)
    if all(have.get(p) is None for p in params):
        return Check(name, False, f"{', '.join(params)}: no answer", need)
    return Check(name, True, ", ".join(f"{p} {_num(have.get(p))}" for p in params), need)


# --- the whole list -----------------------------------------------------------------------
def run_checklist(link: _Link, px4: bool, inputs: Inputs, home: tuple[float, float] | None
                  ) -> list[Check]:
    """Every check, in the order a pilot reads them (a mission without photos needs no
    camera or gimbal). Raises :class:`ChecklistError` naming the parameters that
    ``set_params`` has just set and that need a restart."""
    m, rec = inputs.mission, link.rec
    # EKF_STATUS_REPORT and WIND (ArduPilot), WIND_COV (PX4) need not be streamed: asked
    # once here, they arrive while the parameters are read.
    ask = lambda: _request(link, (231,) if px4 else (193, 168))  # noqa: E731
    ask()
    _await_stream(rec, link.lt)
    payload, done = [], []
    if m.n_photos:
        cam, gim, done = (px4_payload_checks if px4 else ap_payload_checks)(
            m, link, inputs.set_params)
        payload = [cam, gim]
    name = "RTL_RETURN_ALT" if px4 else "RTL_ALT"
    rtl = _param(link, name)
    rtl_m = None if rtl is None else (rtl if px4 else rtl / 100.0)
    later = [fence_check(link, px4),
             rtl_check(m, name, rtl_m, inputs.home_path_terrain_max_amsl_m),
             failsafe_check(link, px4)]
    # (after the parameters: by then the EKF report asked for above has come; no wait
    # for it to settle when the flight is refused anyway)
    refused = any(not c.ok and c.name not in inputs.overrides for c in payload + later)
    health = _settled_health(rec, inputs.mavsdk_health, link.lt, ask,
                             0.0 if refused else HEALTH_WAIT_S)
    checks = [link_check(rec, link.lt), gps_check(rec), home_check(m, home),
              battery_check(rec, inputs.battery_needed_percent), health,
              *payload, *later, wind_check(rec)]
    if done:
        raise ChecklistError(f"parameters set ({'; '.join(done)}): restart the vehicle so "
                             f"that they take effect and fly again; nothing was uploaded")
    return checks


def _request(link: _Link, msg_ids) -> None:
    """MAV_CMD_REQUEST_MESSAGE for each, without waiting for the answers."""
    for msg_id in msg_ids:
        link.mav.command_long_send(*link.target, link.M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id,
                                   0, 0, 0, 0, 0, 0)


def _settled_health(rec, mavsdk_health, lt: float, ask, timeout_s: float = HEALTH_WAIT_S
                    ) -> Check:
    """The health line once it passes, or as it is after ``timeout_s``: a vehicle just
    booted has an EKF still converging (ArduPilot: constant position mode until its GPS
    is used), as a pilot waits for 'ready' in a ground station (``ask``: ask again for
    the reports)."""
    t0 = last = time.monotonic()
    while True:
        c = health_check(rec, mavsdk_health)
        if c.ok or time.monotonic() - t0 > timeout_s:
            return c
        rec.check(lt, "the vehicle's health")
        if time.monotonic() - last > 1.0:
            ask()
            last = time.monotonic()
        time.sleep(0.2)


def _await_stream(rec, lt: float, timeout_s: float = 5.0, span_s: float = 2.0) -> None:
    """Wait (briefly) until the vehicle's heartbeats span ``span_s`` (a rate, not a burst
    of state changes) and it has sent its GPS and its status."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        rec.check(lt, "the vehicle's status")
        t = rec.heartbeat_times
        if len(t) >= 2 and t[-1] - t[0] >= span_s and \
                {"GPS_RAW_INT", "SYS_STATUS"} <= rec.latest.keys():
            return
        time.sleep(0.1)


def apply_overrides(checks: list[Check], overrides) -> list[Check]:
    """The checks with the failed ones that ``overrides`` names marked overridden; an
    override naming no check is a one-line error."""
    wrong = sorted(set(overrides) - set(CHECKS))
    if wrong:
        raise ChecklistError(f"--override {wrong[0]}: no such check; the checks are "
                             f"{', '.join(CHECKS)}")
    return [Check(c.name, c.ok, c.value, c.need, not c.ok and c.name in overrides)
            for c in checks]


def refuse_failed(checks: list[Check]) -> None:
    """One line naming every failed check that was not overridden, and its value."""
    bad = [c for c in checks if not c.ok and not c.overridden]
    if bad:
        parts = "; ".join(f"{c.name}: {c.value} (needs {c.need})" for c in bad)
        # camera and gimbal are parameters fly-plan may set when asked (--set-params)
        fix = ("fix it (--set-params sets it)" if bad[0].name in ("camera", "gimbal")
               else "fix it")
        raise ChecklistError(f"pre-flight check failed: {parts}; {fix} or pass --override "
                             f"{bad[0].name}: nothing was uploaded")


def table_text(checks: list[Check]) -> str:
    """The checklist as plain text (the file saved beside the flight, and a plain console)."""
    w = max(len(c.name) for c in checks)
    return "".join(f"{c.status:<10} {c.name:<{w}}  {c.value}"
                   + (f"  [needs {c.need}]" if not c.ok else "") + "\n" for c in checks)


def to_json(checks: list[Check]) -> list[dict]:
    return [{"check": c.name, "status": c.status, "value": c.value, "need": c.need}
            for c in checks]


def preflight(m: Mission, link: _Link, px4: bool, opts, home, mavsdk_health) -> list[Check]:
    """Run the checklist (``opts``: :class:`~mission.flight.fly.FlyOptions`), show it
    (``opts.on_checklist``), and refuse in one line when a check failed that
    ``opts.overrides`` does not name."""
    inputs = Inputs(m, opts.home_path_terrain_max_amsl_m, battery_needed_percent(m),
                    mavsdk_health, opts.set_params, tuple(opts.overrides))
    checks = apply_overrides(run_checklist(link, px4, inputs, home), opts.overrides)
    link.rec.record.event("checklist", "; ".join(f"{c.name} {c.status}: {c.value}"
                                                 for c in checks), checks=to_json(checks))
    if opts.on_checklist is not None:
        opts.on_checklist(checks)
    refuse_failed(checks)
    return checks


def check_new_battery(rec, sortie, vehicle, k: int, overrides, timeout_s: float = 5.0
                      ) -> None:
    """After a swap: the battery the vehicle now reports must hold sortie ``k`` and the
    reserve (a fresh SYS_STATUS within ``timeout_s``), unless ``battery`` is overridden."""
    need = min(100.0, 100.0 * (sortie.flight_time_s / (60.0 * vehicle.battery_minutes)
                               + vehicle.reserve_fraction))
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        rec.check(3.0, "the new battery's level")
        if rec.battery_percent is not None and rec.battery_percent >= need:
            break
        time.sleep(0.1)
    pct = rec.battery_percent
    rec.record.event("battery_level", f"battery before sortie {k}: {pct} % (needs {need:.0f} %)",
                     battery_percent=pct)
    if (pct is None or pct < need) and "battery" not in overrides:
        raise ChecklistError(f"battery check before sortie {k}: {pct} % after the swap, "
                             f"needs >= {need:.0f} % (the sortie and the reserve); swap it "
                             f"or pass --override battery: nothing was uploaded")
