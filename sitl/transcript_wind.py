"""The wind script of :mod:`sitl.transcript`, for ArduCopter with a servo mount.

Played against the real ArduCopter SITL in a steady wind (``SIM_WIND_SPD 9``,
``SIM_WIND_DIR 270``, ``SIM_WIND_TURB 0``, ``SIM_WIND_T 1``: the same wind at every
height) with ``mount_camera.parm``'s servo mount, and against the built-in vehicle with
the same wind (``SimConfig.wind_e_m_s`` / ``wind_n_m_s``, no gusts). It takes off,
holds facing north (the wind from its left), points the mount straight down
(DO_MOUNT_CONTROL, as ``mission.encode.ardupilot_items`` does), takes a photo
(DO_DIGICAM_CONTROL), flies 40 m upwind with a photo half-way, holds there facing
downwind (the wind from behind: it leans back, nose up, and the tilt servo would need
more than -90 deg), photo, flies back downwind with a photo half-way, and lands.

What is kept does not depend on timing: the WIND estimate (speed to 1 m/s, direction to
10 deg), each photo's attitude from CAMERA_FEEDBACK in 5-deg buckets (body roll and pitch,
with the heading commanded by CONDITION_YAW; the earth-frame lean, its size and the
compass direction it leans to), the mount's reported body-frame demand
(GIMBAL_DEVICE_ATTITUDE_STATUS q: roll and tilt, 5-deg buckets, read so that they hold
through the Euler flip beyond -90 deg), whether its Euler form is flipped, and whether
the tilt demand is beyond ``MNT1_PITCH_MIN``. The exact figures are kept as notes (``_`` keys).

Usage: ``python -m sitl.transcript_wind URL OUT.json``.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.transcript import Client, _ack, _land, _takeoff, _wait

WIND_PARAMS = {"SIM_WIND_SPD": 9.0, "SIM_WIND_DIR": 270.0, "SIM_WIND_TURB": 0.0,
               "SIM_WIND_T": 1.0}
MOUNT_PITCH_MIN_DEG = -90.0  # mount_camera.parm's MNT1_PITCH_MIN
LEG_M = 40.0
LEG_SPEED_M_S = 5.0
BUCKET_DEG = 5.0
M_PER_DEG_LAT = 111_320.0


def _bucket(x: float, step: float = BUCKET_DEG) -> float:
    b = round(x / step) * step
    return 0.0 if b == 0 else float(b)  # no -0.0


def q_to_euler_deg(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a quaternion as ArduPilot's ``Quaternion::to_euler``."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def demand_deg(q) -> tuple[float, float]:
    """(roll, tilt) body-frame demand of a servo mount's reported quaternion (no pan
    servo: yaw demand 0). The tilt is read off where the camera's axis points, so it
    holds through the Euler flip (a -106 deg demand reads roll 180, pitch -74, yaw 180)
    and at -90, where Euler roll and yaw are one."""
    w, x, y, z = q
    xn, xd = 1 - 2 * (y * y + z * z), 2 * (x * z - w * y)
    tilt = math.atan2(-xd, xn)
    yx, yy, yz = 2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)
    roll = math.atan2(yx * math.sin(tilt) + yz * math.cos(tilt), yy)
    return math.degrees(roll), math.degrees(tilt)


def earth_lean(roll_deg: float, pitch_deg: float, yaw_deg: float) -> tuple[float, float]:
    """(size, compass direction) of the airframe's lean: where its thrust tilts to."""
    r, p, y = (math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg))
    # the body's z axis in NED (ZYX Euler); the thrust is along -z
    zn = math.cos(y) * math.sin(p) * math.cos(r) + math.sin(y) * math.sin(r)
    ze = math.sin(y) * math.sin(p) * math.cos(r) - math.cos(y) * math.sin(r)
    size = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(p) * math.cos(r)))))
    return size, math.degrees(math.atan2(-ze, -zn)) % 360.0


def _pos(client: Client) -> tuple[float, float] | None:
    gp = client.latest.get("GLOBAL_POSITION_INT")
    return None if gp is None else (gp.lat / 1e7, gp.lon / 1e7)


def _ground_speed(client: Client) -> float:
    gp = client.latest.get("GLOBAL_POSITION_INT")
    return 99.0 if gp is None else math.hypot(gp.vx, gp.vy) / 100.0


def _dist_m(a, b) -> float:
    dn = (a[0] - b[0]) * M_PER_DEG_LAT
    de = (a[1] - b[1]) * M_PER_DEG_LAT * math.cos(math.radians(a[0]))
    return math.hypot(dn, de)


def _wind(client: Client) -> dict:
    w = client.latest.get("WIND")
    if w is None:
        return {"reported": False}
    out = {"reported": True, "speed_m_s": int(round(w.speed)), "_speed": round(w.speed, 2),
           "_direction": round(w.direction, 1)}
    if w.speed > 1.0:
        out["from_deg"] = int(round(w.direction / 10.0) * 10) % 360
    return out


def _mount(client: Client, after) -> dict:
    """The mount's reported demand: the first GIMBAL_DEVICE_ATTITUDE_STATUS after the
    photo (or the newest)."""
    idx = max((i for i, m in enumerate(client.log) if m is after), default=0)
    g = next((m for m in client.log[idx:] if m.get_type() == "GIMBAL_DEVICE_ATTITUDE_STATUS"),
             client.latest.get("GIMBAL_DEVICE_ATTITUDE_STATUS"))
    if g is None:
        return {"reported": False}
    euler = q_to_euler_deg(g.q)
    roll, tilt = demand_deg(g.q)
    return {"reported": True, "roll_demand": _bucket(roll), "tilt_demand": _bucket(tilt),
            "beyond_pitch_min": tilt < MOUNT_PITCH_MIN_DEG - 0.5,
            # at -90 (the clamp) Euler roll and yaw are one: 0/0 or 180/180 by rounding
            "euler_flipped": abs(euler[0]) > 90.0 if abs(tilt + 90.0) > 1.0 else None,
            "_euler": [round(a, 1) for a in euler],
            "_demand": [round(roll, 1), round(tilt, 1)]}


def _photo(client: Client, body: bool) -> dict:
    """DO_DIGICAM_CONTROL; what the CAMERA_FEEDBACK and the mount said."""
    mark = client.mark()
    ack = client.command(M.MAV_CMD_DO_DIGICAM_CONTROL, (0, 0, 0, 0, 1, 0, 0))
    client.pump(3.0, lambda m: m.get_type() == "CAMERA_FEEDBACK")
    client.pump(0.3)
    fbs = client.since(mark, "CAMERA_FEEDBACK")
    out: dict = {"digicam_control": _ack(ack), "feedback": bool(fbs)}
    if not fbs:
        return out
    fb = fbs[0]
    size, toward = earth_lean(fb.roll, fb.pitch, fb.yaw)
    out.update({"lean": _bucket(size), "_lean": round(size, 1), "_toward": round(toward, 1),
                "_rpy": [round(fb.roll, 1), round(fb.pitch, 1), round(fb.yaw, 1)],
                "mount": _mount(client, fb)})
    if size > 3.0:
        out["lean_toward"] = int(_bucket(toward, 45.0)) % 360
    if body:
        out.update({"roll": _bucket(fb.roll), "pitch": _bucket(fb.pitch)})
    return out


def _settle(client: Client, target, timeout_s: float = 60.0) -> bool:
    """Until the vehicle holds within 2 m of ``target`` below 0.3 m/s, twice running."""
    count = [0]

    def held():
        p = _pos(client)
        ok = p is not None and _dist_m(p, target) < 2.0 and _ground_speed(client) < 0.3
        count[0] = count[0] + 1 if ok else 0
        return count[0] >= 3
    return _wait(client, held, timeout_s)


def _yaw(client: Client, heading_deg: float):
    return client.command(M.MAV_CMD_CONDITION_YAW, (heading_deg, 30, 0, 0))


def _go(client: Client, target) -> object:
    return client.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                              (-1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, float("nan")),
                              int(round(target[0] * 1e7)), int(round(target[1] * 1e7)), 10.0)


def _hold(client: Client, heading_deg: float) -> dict:
    """Face ``heading_deg`` where the vehicle is, hold, point the mount down, photo."""
    here = _pos(client)
    yaw = _yaw(client, heading_deg)
    _wait(client, lambda: abs((math.degrees(client.latest["ATTITUDE"].yaw) - heading_deg
                               + 180) % 360 - 180) < 3, 30)
    held = _settle(client, here)
    client.pump(1.0)
    mount = client.command(M.MAV_CMD_DO_MOUNT_CONTROL,
                           (-90, 0, 0, 0, 0, 0, M.MAV_MOUNT_MODE_MAVLINK_TARGETING))
    client.pump(1.5)
    return {"condition_yaw": _ack(yaw), "held": held, "mount_control": _ack(mount),
            "wind": _wind(client), "photo": _photo(client, body=True)}


def _leg(client: Client, toward_deg: float) -> dict:
    """Fly LEG_M towards ``toward_deg`` at LEG_SPEED_M_S; a photo half-way."""
    start = _pos(client)
    dn = LEG_M * math.cos(math.radians(toward_deg)) / M_PER_DEG_LAT
    de = LEG_M * math.sin(math.radians(toward_deg)) / (
        M_PER_DEG_LAT * math.cos(math.radians(start[0])))
    target = (start[0] + dn, start[1] + de)
    speed = client.command(M.MAV_CMD_DO_CHANGE_SPEED, (1, LEG_SPEED_M_S, -1, 0))
    go = _go(client, target)
    client.pump(0.2)
    yaw = _yaw(client, toward_deg)  # nose ahead (ArduCopter's default; said, to be sure)
    half = _wait(client, lambda: _dist_m(_pos(client), start) > LEG_M / 2, 60)
    gs = _ground_speed(client)
    photo = _photo(client, body=True)
    arrived = _settle(client, target)
    return {"change_speed": _ack(speed), "reposition": _ack(go),
            "condition_yaw": _ack(yaw), "half_way": half,
            "_ground_speed_m_s": round(gs, 2), "photo": photo, "arrived": arrived}


WIND_STEPS = (("takeoff", _takeoff),
              ("hold_north", lambda c: _hold(c, 0.0)),
              ("leg_upwind", lambda c: _leg(c, 270.0)),
              ("hold_facing_downwind", lambda c: _hold(c, 90.0)),
              ("leg_downwind", lambda c: _leg(c, 90.0)),
              ("land", _land))


def play(url: str, steps=WIND_STEPS, boot_wait_s: float = 30.0) -> dict:
    """Play the wind script against an ArduCopter at ``url``."""
    from sitl import transcript
    return transcript.play(url, "ardupilot", steps, boot_wait_s=boot_wait_s)


def main(argv: list[str]) -> int:
    url, path = argv
    t0 = time.monotonic()
    result = play(url)
    result["_wall_s"] = round(time.monotonic() - t0, 1)
    Path(path).write_text(json.dumps(result, indent=1, sort_keys=True) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
