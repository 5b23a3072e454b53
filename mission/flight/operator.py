"""The pilot's keys in flight: pause (hold), resume, RTL, land, each confirmed by the mode
the vehicle then reports (HEARTBEAT.custom_mode), as a ground station shows it.

Commands go out as MAV_CMD_DO_SET_MODE over the recorder's link (for PX4 through MAVSDK's
forwarding): PX4 takes (base mode, main mode, AUTO sub mode) (commander's
handle_command: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED with px4_custom_mode), ArduCopter (base
mode, mode number) (GCS_MAVLINK::handle_command_do_set_mode).
"""

from __future__ import annotations

from mission.flight.errors import FlightError
from mission.flight.link import _Link

KEYS = {"p": "hold", "r": "resume", "h": "rtl", "l": "land"}
# (custom_mode the vehicle then reports, DO_SET_MODE params 2 and 3, the mode's name)
PX4_MODES = {"hold": ((4 << 16) | (3 << 24), (4, 3), "AUTO.LOITER"),
             "resume": ((4 << 16) | (4 << 24), (4, 4), "AUTO.MISSION"),
             "rtl": ((4 << 16) | (5 << 24), (4, 5), "AUTO.RTL"),
             "land": ((4 << 16) | (6 << 24), (4, 6), "AUTO.LAND")}
AP_MODES = {"hold": (5, (5, 0), "LOITER"), "resume": (3, (3, 0), "AUTO"),
            "rtl": (6, (6, 0), "RTL"), "land": (9, (9, 0), "LAND")}


def mode_name(px4: bool, custom_mode: int | None) -> str:
    """The name of a reported custom mode (those the keys command), else its number."""
    for mode, _, name in (PX4_MODES if px4 else AP_MODES).values():
        if mode == custom_mode:
            return name
    return str(custom_mode)


def command_action(link: _Link, px4: bool, action: str, timeout_s: float = 10.0) -> str:
    """Command ``action`` (hold, resume, rtl, land) and wait until the vehicle reports its
    mode; the mode's name, or a one-line FlightError (refused, or never reported)."""
    mode, (p2, p3), name = (PX4_MODES if px4 else AP_MODES)[action]
    link.rec.state.commanded_mode = mode  # the pilot's key, through fly-plan: not a take-over
    link.command(link.M.MAV_CMD_DO_SET_MODE, (1, p2, p3), f"mode {name}")
    if action in ("rtl", "land"):
        link.rec.operator_action = action  # the sortie ends early: the pilot's choice
    link.rec.wait(lambda st: st.custom_mode == mode, timeout_s,
                  f"the vehicle to report mode {name}", link.lt)
    return name


__all__ = ["KEYS", "FlightError", "command_action", "mode_name"]
