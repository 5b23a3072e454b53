"""Mission execution: one item after the other, in simulated steps.

As the autopilots do: NAV items fly (take-off, waypoint with ArduPilot's hold time in
param1, NAV_DELAY and LOITER_TIME holds, land, RTL), DO items run at once as commands,
MISSION_ITEM_REACHED for each NAV item, MISSION_CURRENT on every change. PX4 specifics
(its navigator, and what the real one did in issue 14): it flies a mission's RTL item in
RTL mode, and a finished mission stays finished until a different one is uploaded or
the current item is set.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.dynamics import GROUND_TARGET_M
from sitl.geo import RELATIVE_FRAMES
from sitl.personality import NAV_COMMANDS, ap_mission_text

REACHED_ALT_M = 0.5
MIN_RADIUS_M = 0.5
RTL_HOME_RADIUS_M = 1.0


class MissionRunner:
    """Runs ``vehicle.missions[0]``; ``v`` is the SimVehicle."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.current_seq = 0
        self.active = False
        self.done = False
        self.started_item = False
        self.hold_until_step: int | None = None
        self.rtl_phase = 0

    @property
    def items(self) -> list[dict]:
        return self.v.missions[0]

    def first_seq(self) -> int:
        return 1 if (not self.v.px4 and self.items) else 0  # ArduPilot: item 0 is home

    def reset(self) -> None:
        self.current_seq = self.first_seq()
        self.active = self.done = False
        self.started_item = False

    def start(self) -> None:
        if not self.items:
            return
        if self.v.px4 and (self.done or self.v.cfg.mission_finished_at_start):
            self.done = True
            self.v.finished_mission_started()  # PX4: it stays finished (issue 14, item 2)
            self.v.send_mission_current()
            return
        if self.done or not 0 <= self.current_seq < len(self.items):
            self.current_seq = self.first_seq()
        self.active, self.done = True, False
        self.started_item = False
        self.v.frame.reseed("mission")

    def goto(self, seq: int) -> None:
        self.current_seq = seq
        self.started_item = False
        self.done = False

    def state(self) -> int:
        if not self.items:
            return M.MISSION_STATE_NO_MISSION
        if self.done:
            return M.MISSION_STATE_COMPLETE
        return M.MISSION_STATE_ACTIVE if self.active else M.MISSION_STATE_NOT_STARTED

    def reported_seq(self) -> int:
        return len(self.items) if self.done and self.v.px4 else self.current_seq

    # --- stepping -----------------------------------------------------------------
    def step(self) -> None:
        if self.current_seq >= len(self.items):
            self.finish()
            return
        it = self.items[self.current_seq]
        if not self.started_item:
            self.started_item = True
            self._begin(it)
            if it["command"] not in NAV_COMMANDS:
                self.advance()
            return
        if self._item_done(it):
            self.advance()

    def _item_done(self, it: dict) -> bool:
        cmd, f, v = it["command"], self.v.frame, self.v
        if cmd == M.MAV_CMD_NAV_TAKEOFF:
            return f.pos_enu_m[2] >= f.target_enu_m[2] - REACHED_ALT_M
        if cmd == M.MAV_CMD_NAV_WAYPOINT:
            if self.hold_until_step is None:
                if self._reached(f.target_enu_m, it["param2"] or 1.0) and self._heading_ok():
                    # Both hold a multicopter waypoint for param1 s once reached (PX4:
                    # MissionBlock::get_time_inside, rotary wing; ArduCopter: WP delay).
                    hold_s = max(0.0, it["param1"])
                    self.hold_until_step = v.step_n + v.steps(hold_s)
                return False
            return v.step_n >= self.hold_until_step
        if cmd in (M.MAV_CMD_NAV_DELAY, M.MAV_CMD_NAV_LOITER_TIME):
            return v.step_n >= self.hold_until_step
        if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.rtl_step()
        if cmd in (M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) and f.landed:
            self.finish()
        return False

    def _heading_ok(self) -> bool:
        """PX4 accepts a waypoint with a yaw only once the heading is within MIS_YAW_ERR
        (navigator ``MissionBlock::is_mission_item_reached``); ArduPilot does not wait."""
        f = self.v.frame
        if not self.v.px4 or f.yaw_target_deg is None:
            return True
        err = abs((f.yaw_target_deg - f.yaw_deg + 180.0) % 360.0 - 180.0)
        return err <= self.v.params.get("MIS_YAW_ERR", 12.0)

    def _reached(self, tgt, radius_m: float) -> bool:
        p = self.v.frame.pos_enu_m
        return (math.hypot(tgt[0] - p[0], tgt[1] - p[1]) <= max(radius_m, MIN_RADIUS_M)
                and abs(tgt[2] - p[2]) <= REACHED_ALT_M)

    def _alt_rel_m(self, it: dict) -> float:
        """The item's altitude above home, read in the item's frame."""
        z = float(it["z"])
        return z if it["frame"] in RELATIVE_FRAMES else z - self.v.home.alt_amsl_m

    def _begin(self, it: dict) -> None:
        cmd, f, v = it["command"], self.v.frame, self.v
        self.hold_until_step = None
        if not v.px4:
            v.statustext(None, M.MAV_SEVERITY_INFO, ap_mission_text(self.current_seq, cmd))
        if cmd == M.MAV_CMD_NAV_TAKEOFF:  # landed until the climb lifts it off
            v.taking_off = True
            f.target_enu_m = [f.pos_enu_m[0], f.pos_enu_m[1], float(it["z"])]
        elif cmd == M.MAV_CMD_NAV_WAYPOINT:
            e, n = v.home.to_en(it["x"], it["y"])
            f.target_enu_m = [e, n, self._alt_rel_m(it)]
            if it["param4"] == it["param4"]:  # PX4 and ArduPilot take the yaw here
                f.yaw_target_deg = float(it["param4"]) % 360.0
        elif cmd in (M.MAV_CMD_NAV_DELAY, M.MAV_CMD_NAV_LOITER_TIME):
            # Both hold the last position (the real PX4 kept a waypoint's altitude through
            # a MISSION-frame NAV_DELAY: 9.78 m of 10 m at the photo, golden transcript).
            self.hold_until_step = v.step_n + v.steps(max(0.0, it["param1"]))
        elif cmd == M.MAV_CMD_NAV_LAND:
            f.target_enu_m = [f.pos_enu_m[0], f.pos_enu_m[1], GROUND_TARGET_M]
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.rtl_phase = 0
            if v.px4:
                v.mode = "AUTO.RTL"  # PX4 flies a mission's RTL item in RTL mode
        else:
            v.commands.run(cmd, [it["param1"], it["param2"], it["param3"], it["param4"],
                                 it["x"], it["y"], it["z"]], None)

    def advance(self) -> None:
        it = self.items[self.current_seq]
        if it["command"] in NAV_COMMANDS:
            self.v.broadcast(M.MAVLink_mission_item_reached_message(self.current_seq))
        if it["command"] == M.MAV_CMD_NAV_WAYPOINT and not self.v.px4:
            # (Copter ModeAuto::verify_nav_wp)
            self.v.statustext(None, M.MAV_SEVERITY_INFO,
                              f"Reached command #{self.current_seq}")
        if it["command"] == M.MAV_CMD_NAV_TAKEOFF:
            self.v.taking_off = False
        self.current_seq += 1
        self.started_item = False
        if self.current_seq >= len(self.items):
            self.finish()
        self.v.send_mission_current()

    def finish(self) -> None:
        if self.done:
            return
        self.done, self.active = True, False
        f = self.v.frame
        f.target_enu_m = list(f.pos_enu_m) if not f.landed else None
        self.v.mode = "AUTO.LOITER" if self.v.px4 else ("AUTO" if not f.landed else "LAND")
        self.v.send_mission_current()

    def rtl_step(self) -> None:
        """Climb to the RTL altitude, fly home, descend to touchdown."""
        v, f = self.v, self.v.frame
        rtl_alt = v.params.get("RTL_RETURN_ALT", v.params.get("RTL_ALT", 3000) / 100)
        if self.rtl_phase == 0:
            f.target_enu_m = [f.pos_enu_m[0], f.pos_enu_m[1],
                              max(f.pos_enu_m[2], float(rtl_alt))]
            if abs(f.pos_enu_m[2] - f.target_enu_m[2]) < REACHED_ALT_M:
                self.rtl_phase = 1
        elif self.rtl_phase == 1:
            f.target_enu_m = [0.0, 0.0, f.target_enu_m[2]]
            if math.hypot(f.pos_enu_m[0], f.pos_enu_m[1]) < RTL_HOME_RADIUS_M:
                self.rtl_phase = 2
        else:
            f.target_enu_m = [0.0, 0.0, GROUND_TARGET_M]

    def landing(self) -> bool:
        """Whether the vehicle is descending to touchdown (LANDING landed state)."""
        tgt = self.v.frame.target_enu_m
        return tgt is not None and tgt[2] <= GROUND_TARGET_M / 2
