"""``python -m tests.second_gcs URL --log FILE [--at-photo N] STEP ...``: a second ground
station (or the pilot's) on another MAVLink port of a real vehicle, beside fly-plan.

It counts the vehicle's photos (ArduPilot CAMERA_FEEDBACK, PX4 CAMERA_IMAGE_CAPTURED /
CAMERA_TRIGGER), and at photo N runs its steps, as a person at another console would:

* ``mode:NAME``: MAV_CMD_DO_SET_MODE (ArduCopter: custom mode; PX4: main / sub mode), its
  COMMAND_ACK logged;
* ``sleep:S``: wait S seconds (wall clock);
* ``param:NAME=VALUE``: PARAM_SET until the PARAM_VALUE answers (``tests.mavparam``);
* ``rc:CH=PWM``: hold an RC channel (RC_CHANNELS_OVERRIDE, resent every 0.3 s from then
  on, as a transmitter's stick stays where the pilot holds it: ArduCopter SITL's throttle
  is at 1000 without one, and LOITER then descends);
* ``inject:UNIT:TYPE``: PX4's MAV_CMD_INJECT_FAILURE (``gps``/``battery``, ``off``/...).

With no ``--at-photo`` the steps run once a heartbeat has come. Then it listens until the
vehicle has been disarmed for 2 s after having been armed (or ``--timeout``). Everything
it hears that matters (modes, arming, STATUSTEXT, acks, photos) goes to ``--log`` as JSON
lines, so that a test can show what the autopilot really said.

It speaks as system 255 (component 190, Mission Planner's), as QGroundControl and Mission
Planner do by default: ArduPilot takes RC overrides only from ``SYSID_MYGCS`` (255).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from pymavlink import mavutil

from mission.flight.link import pymavlink_url
from tests.mavparam import set_param

M = mavutil.mavlink
# ArduCopter custom modes (Copter/mode.h); PX4 (main, sub) (px4_custom_mode.h)
AP_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
            "LAND": 9, "BRAKE": 17}
PX4_MODES = {"Position": (3, 0), "Altitude": (2, 0), "Hold": (4, 3), "Return": (4, 5),
             "Land": (4, 6), "Mission": (4, 4)}
FAILURE_UNITS = {"gps": 4, "battery": 100}  # FAILURE_UNIT (common.xml)
FAILURE_TYPES = {"ok": 0, "off": 1, "stuck": 2, "garbage": 3, "wrong": 4, "slow": 5,
                 "delayed": 6, "intermittent": 7}
PHOTOS = ("CAMERA_FEEDBACK", "CAMERA_IMAGE_CAPTURED", "CAMERA_TRIGGER")


class Gcs:
    def __init__(self, url: str, log_path: str, sysid: int = 255, compid: int = 190):
        dev, baud = pymavlink_url(url)
        self.log = open(log_path, "a", buffering=1)
        t_end = time.monotonic() + 60.0
        while True:  # the port opens once the SITL has booted
            try:
                self.conn = mavutil.mavlink_connection(dev, baud=baud, source_system=sysid,
                                                       source_component=compid,
                                                       dialect="ardupilotmega")
                break
            except OSError:
                if time.monotonic() > t_end:
                    raise
                time.sleep(0.5)
        self.px4 = False
        self.armed = self.was_armed = False
        self.mode = None
        self.photos: set[int] = set()
        self.disarmed_at: float | None = None
        self.acks: dict[int, int] = {}
        self.rc: dict[int, int] = {}  # channel (1-based) -> PWM held
        self.rc_sent = 0.0

    def note(self, kind: str, **kw) -> None:
        self.log.write(json.dumps({"t": round(time.time(), 3), "kind": kind, **kw}) + "\n")

    def pump(self, timeout_s: float = 0.2):
        """Read what came (and hold the RC sticks); the last message or None."""
        if self.rc and time.monotonic() - self.rc_sent > 0.3:
            ch = [self.rc.get(i, 0) for i in range(1, 9)]  # 0: not overridden
            self.conn.mav.rc_channels_override_send(1, 1, *ch)
            self.rc_sent = time.monotonic()
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            self._seen(msg)
            nxt = self.conn.recv_match(blocking=False)
            if nxt is None:
                return msg
            msg = nxt
        return None

    def _seen(self, msg) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT" and msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1 \
                and msg.type != M.MAV_TYPE_GCS:
            self.px4 = msg.autopilot == M.MAV_AUTOPILOT_PX4
            armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if (armed, msg.custom_mode) != (self.armed, self.mode):
                self.note("mode", custom_mode=msg.custom_mode, armed=armed)
            if self.armed and not armed:
                self.disarmed_at = time.monotonic()
            self.armed, self.mode = armed, msg.custom_mode
            self.was_armed = self.was_armed or armed
        elif t == "STATUSTEXT":
            self.note("statustext", severity=msg.severity, text=msg.text)
        elif t == "COMMAND_ACK":
            if msg.target_system in (0, self.conn.source_system):
                self.acks[msg.command] = msg.result
                self.note("ack", command=msg.command, result=msg.result)
        elif t in PHOTOS:
            idx = getattr(msg, "img_idx", getattr(msg, "image_index", getattr(msg, "seq", 0)))
            if idx not in self.photos:
                self.photos.add(idx)
                self.note("photo", msg=t, index=idx, n=len(self.photos))

    def command(self, cmd: int, params, what: str, timeout_s: float = 3.0) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(3):
            self.acks.pop(cmd, None)
            self.conn.mav.command_long_send(1, 1, cmd, 0, *p)
            end = time.monotonic() + timeout_s
            while time.monotonic() < end:
                self.pump(0.2)
                if cmd in self.acks:
                    self.note("step_done", what=what, result=self.acks[cmd])
                    return self.acks[cmd]
        self.note("step_done", what=what, result=None)
        return None

    def step(self, s: str) -> None:
        kind, _, arg = s.partition(":")
        self.note("step", step=s)
        if kind == "sleep":
            end = time.monotonic() + float(arg)
            while time.monotonic() < end:
                self.pump(0.2)
        elif kind == "mode":
            if self.px4:
                main, sub = PX4_MODES[arg]
                params = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
            else:
                params = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AP_MODES[arg])
            self.command(M.MAV_CMD_DO_SET_MODE, params, s)
        elif kind == "param":
            name, value = arg.split("=", 1)
            self.conn.target_system, self.conn.target_component = 1, 1
            got = set_param(self.conn, name, float(value), self.px4)
            self.note("step_done", what=s, value=got)
        elif kind == "rc":
            ch, pwm = arg.split("=", 1)
            self.rc[int(ch)] = int(pwm)
            self.rc_sent = 0.0
            self.pump(0.1)
        elif kind == "inject":
            unit, ftype = arg.split(":")
            self.command(M.MAV_CMD_INJECT_FAILURE, (FAILURE_UNITS[unit], FAILURE_TYPES[ftype],
                                                    0), s)
        else:
            raise SystemExit(f"second_gcs: unknown step {s!r}")


def main(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.second_gcs")
    ap.add_argument("url")
    ap.add_argument("--log", required=True)
    ap.add_argument("--at-photo", type=int)
    ap.add_argument("--timeout", type=float, default=400.0)
    ap.add_argument("steps", nargs="*")
    a = ap.parse_intermixed_args(argv)
    t_end = time.monotonic() + a.timeout
    g = Gcs(a.url, a.log)
    g.note("start", url=a.url, at_photo=a.at_photo, steps=a.steps)
    while g.mode is None and time.monotonic() < t_end:
        g.pump(0.5)
    while a.at_photo is not None and len(g.photos) < a.at_photo and \
            time.monotonic() < t_end:
        g.pump(0.5)
    if time.monotonic() >= t_end:
        g.note("timeout", photos=len(g.photos))
        return 1
    g.note("at_photo", photos=len(g.photos), armed=g.armed, custom_mode=g.mode)
    for s in a.steps:
        g.step(s)
    # until it has landed: what the autopilot says from here on is the test's evidence
    while time.monotonic() < t_end:
        g.pump(0.5)
        if g.was_armed and not g.armed and g.disarmed_at is not None and \
                time.monotonic() - g.disarmed_at > 2.0:
            break
    g.note("end", photos=len(g.photos), armed=g.armed, custom_mode=g.mode)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
