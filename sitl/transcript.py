"""A fixed script of MAVLink exchanges, played against a vehicle, answers normalised.

The same script is played against the real PX4 SIH and ArduCopter SITL (their answers
are kept as golden files under ``tests/golden/transcripts/``) and against the built-in
vehicle, and the two are compared field by field. Each step sends what a ground station
sends (mission upload with duplicates and bad items, modes, arming, take-off, camera
trigger, reposition, kill) and keeps, of what came back, only what does not depend on
timing: results, sequence numbers, texts, modes, which angles a photo carries. No
timestamps, no MAVLink sequence numbers.

Usage: ``python -m sitl.transcript px4|ardupilot URL OUT.json`` (URL as pymavlink takes
it: ``udpin:0.0.0.0:14540``, ``tcp:127.0.0.1:5760``).
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.personality import FORCE_DISARM_MAGIC

GCS_SYSID, GCS_COMPID = 255, M.MAV_COMP_ID_MISSIONPLANNER
TEXT_KEYS = ("armable", "not available", "invalid", "mission", "denied", "reject",
             "unsupported", "sequence", "wp", "item")
UNKNOWN_CMD = 31337
ANGLE_TOL_DEG = 3.0
NAN = float("nan")


class Client:
    """A pymavlink ground station that keeps every message with its arrival time."""

    def __init__(self, url: str, autopilot: str):
        self.autopilot = autopilot
        self.conn = mavutil.mavlink_connection(url, source_system=GCS_SYSID,
                                               source_component=GCS_COMPID,
                                               dialect="ardupilotmega")
        self.log: list = []
        self.latest: dict = {}

    def close(self) -> None:
        self.conn.close()

    def pump(self, seconds: float, until=None) -> bool:
        """Read for ``seconds`` (wall) or until ``until(msg)`` is true; returns whether it was."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            if msg.get_srcSystem() == GCS_SYSID:
                continue
            self.log.append(msg)
            self.latest[(msg.get_type(), msg.get_srcComponent())] = msg
            self.latest[msg.get_type()] = msg
            if until is not None and until(msg):
                return True
        return False

    def mark(self) -> int:
        return len(self.log)

    def since(self, mark: int, *types: str) -> list:
        return [m for m in self.log[mark:] if m.get_type() in types]

    def command(self, cmd: int, params, target_comp: int = 1, wait_s: float = 5.0):
        """COMMAND_LONG; returns the COMMAND_ACK (or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, target_comp, cmd, 0, *p)
        hit = []
        self.pump(wait_s, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd
                  and bool(hit.append(m) or True))
        return hit[0] if hit else None

    def command_int(self, cmd: int, frame: int, params, x: int, y: int, z: float,
                    wait_s: float = 5.0):
        p = list(params) + [0.0] * (4 - len(params))
        self.conn.mav.command_int_send(1, 1, frame, cmd, 0, 0, *p, x, y, z)
        hit = []
        self.pump(wait_s, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd
                  and bool(hit.append(m) or True))
        return hit[0] if hit else None

    def mode_name(self) -> str | None:
        hb = self.latest.get(("HEARTBEAT", 1))
        return None if hb is None else mavutil.mode_string_v10(hb)

    def armed(self) -> bool:
        hb = self.latest.get(("HEARTBEAT", 1))
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def rel_alt_m(self) -> float:
        gp = self.latest.get("GLOBAL_POSITION_INT")
        return 0.0 if gp is None else gp.relative_alt / 1000.0


# --- helpers of the script ------------------------------------------------------------

def _texts(client: Client, mark: int, every: bool = False) -> list[str]:
    """STATUSTEXTs since ``mark`` that speak of what the script does (``every``: all)."""
    out = []
    for m in client.since(mark, "STATUSTEXT"):
        text = m.text.strip() if isinstance(m.text, str) else m.text.decode().strip()
        if (every or any(k in text.lower() for k in TEXT_KEYS)) and text not in out:
            out.append(text)
    return out


def _ack(ack) -> str | None:
    if ack is None:
        return None
    if ack.result == 9:  # newer than pymavlink's dialect
        return "MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME"
    entry = mavutil.mavlink.enums["MAV_RESULT"].get(ack.result)
    return f"MAV_RESULT({ack.result})" if entry is None or entry.name.endswith("ENUM_END") \
        else entry.name


def _mission_result(value: int) -> str:
    return mavutil.mavlink.enums["MAV_MISSION_RESULT"][value].name


def _set_mode(client: Client, mode: str):
    """Switch mode as MAVSDK and QGC do (DO_SET_MODE with the custom mode)."""
    if client.autopilot == "px4":
        _, main, sub = mavutil.px4_map[mode]
        return client.command(M.MAV_CMD_DO_SET_MODE,
                              (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub))
    number = mavutil.mode_mapping_acm[mode] if isinstance(mode, int) else \
        {v: k for k, v in mavutil.mode_mapping_acm.items()}[mode]
    return client.command(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                  number))


def _home(client: Client) -> tuple[float, float, float]:
    hp = client.latest.get("HOME_POSITION")
    if hp is None:
        client.command(M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HOME_POSITION,))
        client.pump(3, lambda m: m.get_type() == "HOME_POSITION")
        hp = client.latest.get("HOME_POSITION")
    return hp.latitude / 1e7, hp.longitude / 1e7, hp.altitude / 1000.0


def _item(seq: int, frame: int, command: int, params, lat: float, lon: float, z: float):
    p = list(params) + [0.0] * (4 - len(params))
    return dict(seq=seq, frame=frame, command=command, params=p,
                x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=float(z))


def _mission(client: Client, kind: str) -> list[dict]:
    """Missions of the script, as each autopilot wants them (ArduPilot: item 0 = home)."""
    lat, lon, alt = _home(client)
    rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    north = lat + 20.0 / 111_320.0
    items = []
    if client.autopilot == "ardupilot":
        items.append(_item(0, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_NAV_WAYPOINT, (), lat, lon,
                           alt))
    if kind == "local_ned":
        items.append(_item(len(items), M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT,
                           (0, 1, 0, NAN), 0, 0, -10.0))
        items[-1].update(x=10, y=10)
        return items
    if kind == "unknown_command":
        items.append(_item(len(items), rel, UNKNOWN_CMD, (), lat, lon, 10.0))
        return items
    items.append(_item(len(items), rel, M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN), lat, lon,
                       10.0))
    if client.autopilot == "px4":
        items.append(_item(len(items), M.MAV_FRAME_MISSION,
                           M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, (-2, -2, -1, -1), 0, 0, 0))
        items.append(_item(len(items), M.MAV_FRAME_MISSION,
                           M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, (-45, 0, NAN, NAN), 0, 0, 0))
        items[-1]["x"] = M.GIMBAL_MANAGER_FLAGS_ROLL_LOCK | M.GIMBAL_MANAGER_FLAGS_PITCH_LOCK
    else:
        items.append(_item(len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_DO_MOUNT_CONTROL,
                           (-45, 0, 0, 0), 0, 0, M.MAV_MOUNT_MODE_MAVLINK_TARGETING))
    items.append(_item(len(items), rel, M.MAV_CMD_NAV_WAYPOINT, (0, 1, 0, NAN), north, lon,
                       10.0))
    if client.autopilot == "px4":
        items.append(_item(len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_DELAY,
                           (1, -1, -1, -1), 0, 0, 0))
        items.append(_item(len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_IMAGE_START_CAPTURE,
                           (0, 0, 1, 0), 0, 0, 0))
    else:
        items.append(_item(len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_DO_DIGICAM_CONTROL,
                           (0, 0, 0, 0), 0, 0, 0))
        items[-1]["x"] = 1  # param5 = shoot
    items.append(_item(len(items), M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                       (), 0, 0, 0))
    return items


def _send_item(client: Client, it: dict) -> None:
    client.conn.mav.mission_item_int_send(1, 1, it["seq"], it["frame"], it["command"], 0, 1,
                                          *it["params"], it["x"], it["y"], it["z"], 0)


def _upload(client: Client, items: list[dict], duplicates: bool = False) -> dict:
    """Upload as QGC does: answer every request; with ``duplicates`` send each item twice.

    Returns the distinct sequence numbers requested (in order), every MISSION_ACK's
    result, and the result of the final ACK (the one that ends the upload)."""
    mark = client.mark()
    client.conn.mav.mission_count_send(1, 1, len(items), 0)
    requested: list[int] = []
    kinds: set[str] = set()
    end = time.monotonic() + 15.0
    final = None
    while time.monotonic() < end and final is None:
        got = []
        client.pump(1.0, lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST",
                                                    "MISSION_ACK") and bool(got.append(m) or 1))
        for m in got:
            if m.get_type() == "MISSION_ACK":
                if m.type == M.MAV_MISSION_ACCEPTED or not duplicates or \
                        m.type != M.MAV_MISSION_INVALID_SEQUENCE:
                    final = m
                continue
            if m.seq not in requested:
                requested.append(m.seq)
            kinds.add(m.get_type())
            if 0 <= m.seq < len(items):
                _send_item(client, items[m.seq])
                if duplicates:
                    _send_item(client, items[m.seq])
    client.pump(0.5)  # NACKs of late duplicates
    acks = [_mission_result(m.type) for m in client.since(mark, "MISSION_ACK")]
    return {"requested": requested, "acks": sorted(set(acks)), "request_types": sorted(kinds),
            "final": None if final is None else _mission_result(final.type)}


def _download(client: Client) -> dict:
    client.conn.mav.mission_request_list_send(1, 1, 0)
    got = []
    client.pump(5, lambda m: m.get_type() == "MISSION_COUNT" and bool(got.append(m) or 1))
    if not got:
        return {"count": None}
    out = []
    for seq in range(got[0].count):
        client.conn.mav.mission_request_int_send(1, 1, seq, 0)
        hit = []
        client.pump(3, lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq
                    and bool(hit.append(m) or 1))
        out.append(None if not hit else [hit[0].command, hit[0].frame])
    client.conn.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
    return {"count": got[0].count, "items": out}


def _wait_ready(client: Client, timeout_s: float = 180.0) -> None:
    """Until the vehicle has a 3D GPS fix and a home position, and its pre-arm checks pass
    where it reports them (SYS_STATUS PREARM_CHECK)."""
    bit = M.MAV_SYS_STATUS_PREARM_CHECK
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        client.conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                          M.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        client.pump(1.0)
        st, gps = client.latest.get("SYS_STATUS"), client.latest.get("GPS_RAW_INT")
        home = client.latest.get("HOME_POSITION")
        prearm_ok = st is not None and (not st.onboard_control_sensors_present & bit
                                        or st.onboard_control_sensors_health & bit)
        ekf = client.latest.get("EKF_STATUS_REPORT")  # ArduPilot: position estimate ready
        need = M.EKF_POS_HORIZ_ABS | M.EKF_PRED_POS_HORIZ_ABS
        ekf_ok = ekf is None or (ekf.flags & need) == need
        if gps is not None and gps.fix_type >= 3 and home is not None and prearm_ok and \
                ekf_ok:
            client.pump(3.0 if ekf is None else 15.0)
            return
    raise TimeoutError("the vehicle did not become ready to arm")


def _wait(client: Client, pred, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        client.pump(0.2)
    return pred()


def _landed_states(client: Client, mark: int) -> list[str]:
    out: list[str] = []
    for m in client.since(mark, "EXTENDED_SYS_STATE"):
        name = mavutil.mavlink.enums["MAV_LANDED_STATE"][m.landed_state].name
        if not out or out[-1] != name:
            out.append(name)
    return out


def _modes(client: Client, mark: int) -> list[str]:
    out: list[str] = []
    for m in client.since(mark, "HEARTBEAT"):
        if m.get_srcComponent() != 1:
            continue
        name = mavutil.mode_string_v10(m)
        if not out or out[-1] != name:
            out.append(name)
    return out


def _close(a: float, b: float) -> bool:
    return abs((a - b + 180.0) % 360.0 - 180.0) <= ANGLE_TOL_DEG


def _photo_angles(client: Client, gimbal_pitch_deg: float) -> dict:
    """Which attitude a photo message carries: the vehicle's or the camera's."""
    fb, cap = client.latest.get("CAMERA_FEEDBACK"), client.latest.get("CAMERA_IMAGE_CAPTURED")
    out: dict = {}
    if fb is not None:
        veh = _attitudes_around(client, fb)  # the shutter's pitch: between its neighbours'
        is_vehicle = min(a[1] for a in veh) - ANGLE_TOL_DEG <= fb.pitch \
            <= max(a[1] for a in veh) + ANGLE_TOL_DEG
        out["feedback"] = {
            "img_idx": fb.img_idx, "cam_idx": fb.cam_idx, "flags": fb.flags,
            "compid": fb.get_srcComponent(),
            "pitch_is": "camera" if _close(fb.pitch, gimbal_pitch_deg) else (
                "vehicle" if is_vehicle else "other"),
            "yaw_is_vehicle": any(_close(fb.yaw, a[2]) for a in veh)}
    if cap is not None:
        veh = _attitudes_around(client, cap)
        w, x, y, z = cap.q
        pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
        out["captured"] = {
            "image_index": cap.image_index, "camera_id": cap.camera_id,
            "capture_result": cap.capture_result, "compid": cap.get_srcComponent(),
            "pitch_is": "camera" if _close(pitch, gimbal_pitch_deg) else (
                "vehicle" if any(_close(pitch, a[1]) for a in veh) else "other")}
    return out


def _attitudes_around(client: Client, msg) -> list[tuple[float, float, float]]:
    """(roll, pitch, yaw) in degrees of the ATTITUDEs just before and after ``msg``: the
    photo carries the shutter's attitude, the newest ATTITUDE may be from the next leg."""
    idx = max((i for i, m in enumerate(client.log) if m is msg), default=None)
    near = [] if idx is None else [
        next((m for m in seq if m.get_type() == "ATTITUDE"), None)
        for seq in (reversed(client.log[:idx]), client.log[idx + 1:])]
    return [tuple(math.degrees(a) for a in (m.roll, m.pitch, m.yaw))
            for m in near if m is not None] or [(0.0, 0.0, 0.0)]


# --- the script --------------------------------------------------------------------------

def _components(client: Client) -> dict:
    client.pump(3.0)
    comps = sorted({(m.get_srcComponent(), m.type) for m in client.log
                    if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1})
    names = {c: mavutil.mavlink.enums["MAV_TYPE"][t].name for c, t in comps}
    return {"heartbeats": {str(c): names[c] for c in sorted(names)}}


def _requests(client: Client) -> dict:
    out = {}
    for name, msg_id, comp in (("AUTOPILOT_VERSION", M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 1),
                               ("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, 1),
                               ("CAMERA_INFORMATION", M.MAVLINK_MSG_ID_CAMERA_INFORMATION,
                                M.MAV_COMP_ID_CAMERA),
                               ("GIMBAL_MANAGER_INFORMATION",
                                M.MAVLINK_MSG_ID_GIMBAL_MANAGER_INFORMATION, 1)):
        mark = client.mark()
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, (msg_id,), target_comp=comp)
        client.pump(2.0, lambda m, n=name: m.get_type() == n)
        got = client.since(mark, name)
        entry = {"ack": _ack(ack), "answered": bool(got)}
        if got and name == "CAMERA_INFORMATION":
            entry["compid"] = got[0].get_srcComponent()
            entry["capture_image"] = bool(got[0].flags & M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE)
        if got and name == "AUTOPILOT_VERSION":
            entry["mission_int"] = bool(got[0].capabilities
                                        & M.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
        out[name] = entry
    return out


def _bad_missions(client: Client) -> dict:
    local = _upload(client, _mission(client, "local_ned"))
    unknown = _upload(client, _mission(client, "unknown_command"))
    mark = client.mark()
    ack = client.command(UNKNOWN_CMD, ())
    return {"upload_local_ned": local["final"], "upload_unknown_command": unknown["final"],
            "command_unknown": _ack(ack), "texts": _texts(client, mark),
            "_texts": _texts(client, mark, every=True)}


def _good_mission(client: Client) -> dict:
    items = _mission(client, "survey")
    up = _upload(client, items, duplicates=True)
    down = _download(client)
    mark = client.mark()
    client.conn.mav.mission_set_current_send(1, 1, 99)
    client.pump(2.0)
    out_of_range = _texts(client, mark)
    ack = client.command(M.MAV_CMD_DO_SET_MISSION_CURRENT, (1,))
    client.pump(1.5)
    cur = client.latest.get("MISSION_CURRENT")
    return {"upload": up, "download": down, "set_current_99_texts": out_of_range,
            "_texts": _texts(client, mark, every=True),
            "do_set_mission_current": _ack(ack),
            "mission_current_seq": None if cur is None else cur.seq}


def _arming(client: Client) -> dict:
    out = {}
    auto = "MISSION" if client.autopilot == "px4" else "AUTO"
    out["mode_auto"] = _ack(_set_mode(client, auto))
    mark = client.mark()
    out["arm_in_auto"] = _ack(client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    # Hold at once: an armed vehicle in mission mode takes off and flies the mission.
    hold = "LOITER" if client.autopilot == "px4" else "GUIDED"
    out["mode_hold"] = _ack(_set_mode(client, hold))
    client.pump(1.0)
    out["arm_in_auto_texts"] = _texts(client, mark)
    out["_texts"] = _texts(client, mark, every=True)
    out["armed_in_auto"] = any(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for m in
                               client.since(mark, "HEARTBEAT") if m.get_srcComponent() == 1)
    out["arm_in_hold"] = _ack(client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)))
    if client.autopilot == "px4":  # MAVSDK's disarm: param2 NaN ("not used")
        out["disarm_nan"] = _ack(client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0, NAN)))
    else:
        # ArduCopter SITL traps floating-point exceptions, and its disarm compares param2
        # with the force-disarm magic: a NaN there aborts it ("Floating point exception -
        # aborting", SIGABRT) whenever it is armed. Ground stations send 0 (MAVProxy,
        # Mission Planner), as fly-plan does.
        out["disarm"] = _ack(client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0, 0)))
    client.pump(1.0)
    out["armed_after_disarm"] = client.armed()
    return out


def _takeoff(client: Client) -> dict:
    hold = "LOITER" if client.autopilot == "px4" else "GUIDED"
    _set_mode(client, hold)
    arm = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,))
    mark = client.mark()
    lat, lon, alt = _home(client)
    alt_param = alt + 10.0 if client.autopilot == "px4" else 10.0
    ack = client.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, NAN, NAN, NAN, alt_param))
    _wait(client, lambda: client.rel_alt_m() > 9.0, 40)
    client.pump(2.0)
    modes = _modes(client, mark)
    while modes and modes[0] == _mode_before(client, mark):
        modes.pop(0)  # the hold mode it was in before the take-off
    return {"arm": _ack(arm), "takeoff": _ack(ack), "landed_states": _landed_states(client, mark),
            "modes": modes, "reached_alt": client.rel_alt_m() > 9.0}


def _mode_before(client: Client, mark: int) -> str | None:
    """The mode of the autopilot's last HEARTBEAT before ``mark``."""
    return _last_before(client, mark, "HEARTBEAT", mavutil.mode_string_v10)


def _camera(client: Client) -> dict:
    pitch = -45.0
    if client.autopilot == "px4":
        client.command(M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                       (GCS_SYSID, GCS_COMPID, -1, -1, 0, 0, 0))
        g = client.command(M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW, (pitch, 0, NAN, NAN, 0, 0, 0))
    else:
        g = client.command(M.MAV_CMD_DO_MOUNT_CONTROL,
                           (pitch, 0, 0, 0, 0, 0, M.MAV_MOUNT_MODE_MAVLINK_TARGETING))
    client.pump(2.0)
    mark = client.mark()
    start = client.command(M.MAV_CMD_IMAGE_START_CAPTURE, (0, 0, 1, 0))
    shot = client.command(M.MAV_CMD_DO_DIGICAM_CONTROL, (0, 0, 0, 0, 1, 0, 0))
    client.pump(3.0, lambda m: m.get_type() in ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED"))
    client.pump(0.5)
    kinds = sorted({m.get_type() for m in client.since(
        mark, "CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED", "CAMERA_TRIGGER")})
    gimbal_msgs = sorted({f"{m.get_type()}@{m.get_srcComponent()}" for m in client.since(
        mark, "MOUNT_STATUS", "GIMBAL_DEVICE_ATTITUDE_STATUS")})  # streamed ones only
    return {"gimbal": _ack(g), "image_start_capture": _ack(start),
            "digicam_control": _ack(shot), "messages": kinds,
            "gimbal_messages": gimbal_msgs, **_photo_angles(client, pitch)}


def _reposition(client: Client) -> dict:
    lat, lon, alt = _home(client)
    north = lat + 20.0 / 111_320.0
    mark = client.mark()
    params = (-1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, NAN)
    rel = client.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                             params, int(round(north * 1e7)), int(round(lon * 1e7)), 12.0)
    ack = client.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, params,
                             int(round(north * 1e7)), int(round(lon * 1e7)), alt + 12.0)

    def moved():
        gp = client.latest.get("GLOBAL_POSITION_INT")
        return gp is not None and (gp.lat / 1e7 - lat) * 111_320.0 > 15.0
    _wait(client, moved, 30)
    client.pump(1.5)
    return {"reposition_relative_alt": _ack(rel), "reposition": _ack(ack),
            "moved_north_15m": moved(),
            "modes": _modes(client, mark)}


def _mission_start(client: Client) -> dict:
    """MISSION_START in the air: the mode reported, the photo of the mission."""
    mark = client.mark()
    ack = client.command(M.MAV_CMD_MISSION_START, (0, 0))
    client.pump(40.0, lambda m: m.get_type() in ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED"))
    shot_alt_m = client.rel_alt_m()
    client.pump(1.0)
    kinds = sorted({m.get_type() for m in client.since(
        mark, "CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED", "CAMERA_TRIGGER")})
    # The hold before the photo (PX4: NAV_DELAY, ArduPilot: the waypoint): did the
    # vehicle keep the waypoint's altitude (10 m) until the shutter?
    reached = sorted({m.seq for m in client.since(mark, "MISSION_ITEM_REACHED")})
    return {"mission_start": _ack(ack), "modes": _modes(client, mark), "photo_messages": kinds,
            "_reached": reached, "_shot_alt_rel_m": round(shot_alt_m, 2),
            "held_altitude_to_photo": abs(shot_alt_m - 10.0) < 0.7, "_texts": _texts(client, mark, every=True),
            **_photo_angles(client, -45.0)}


def _land(client: Client) -> dict:
    mark = client.mark()
    ack = client.command(M.MAV_CMD_NAV_LAND, (0, 0, 0, NAN, NAN, NAN, NAN))
    _wait(client, lambda: not client.armed(), 60)
    client.pump(2.0)
    states = _landed_states(client, mark)
    while len(states) > 1 and states[0] == _landed_before(client, mark):
        states.pop(0)  # telemetry sent before the LAND command took effect (a timing race)
    return {"land": _ack(ack), "landed_states": states, "disarmed": not client.armed()}


def _landed_before(client: Client, mark: int) -> str | None:
    """The landed state of the last EXTENDED_SYS_STATE before ``mark``."""
    return _last_before(client, mark, "EXTENDED_SYS_STATE", lambda m: mavutil.mavlink.enums[
        "MAV_LANDED_STATE"][m.landed_state].name)


def _last_before(client: Client, mark: int, kind: str, value):
    """``value(m)`` of the autopilot's last ``kind`` message before ``mark``, or None."""
    for m in reversed(client.log[:mark]):
        if m.get_type() == kind and m.get_srcComponent() == 1:
            return value(m)
    return None


def _kill(client: Client) -> dict:
    _takeoff(client)
    mark = client.mark()
    ack = client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0, FORCE_DISARM_MAGIC))
    fell = _wait(client, lambda: client.rel_alt_m() < 1.0, 20)
    client.pump(1.0)
    return {"kill": _ack(ack), "fell": fell, "disarmed": not client.armed(),
            "landed_states": _landed_states(client, mark)[-1:]}


STEPS = (("components", _components), ("requests", _requests),
         ("bad_missions", _bad_missions), ("good_mission", _good_mission),
         ("arming", _arming), ("takeoff", _takeoff), ("camera", _camera),
         ("reposition", _reposition), ("mission_start", _mission_start),
         ("land", _land), ("kill", _kill))


def play(url: str, autopilot: str, steps=STEPS, boot_wait_s: float = 30.0) -> dict:
    """Play the script; returns {step: normalised answers}. ``boot_wait_s``: how long to
    leave an ArduPilot alone after its first heartbeat."""
    client = Client(url, autopilot)
    try:
        client.conn.wait_heartbeat(timeout=60)
        if autopilot == "ardupilot":
            # ArduPilot streams on a link only what the ground station asks for (MAVProxy
            # asks stream by stream, once the vehicle has booted: a request during its
            # boot has crashed ArduCopter SITL with a floating-point exception here).
            client.pump(boot_wait_s)
            for stream in (M.MAV_DATA_STREAM_RAW_SENSORS, M.MAV_DATA_STREAM_EXTENDED_STATUS,
                           M.MAV_DATA_STREAM_POSITION, M.MAV_DATA_STREAM_EXTRA1,
                           M.MAV_DATA_STREAM_EXTRA2, M.MAV_DATA_STREAM_EXTRA3):
                client.conn.mav.request_data_stream_send(1, 1, stream, 4, 1)
            # No stream carries EXTENDED_SYS_STATE (the landed state): fly-plan asks for it
            # by its id, as MAVSDK does.
            client.conn.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                              M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 250_000,
                                              0, 0, 0, 0, 0)
        _wait_ready(client)
        out = {}
        for name, fn in steps:
            out[name] = fn(client)
        return out
    finally:
        client.close()


def main(argv: list[str]) -> int:
    autopilot, url, path = argv
    result = play(url, autopilot)
    Path(path).write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
