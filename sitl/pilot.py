"""A pilot on the transmitter of the built-in vehicle (Faults.pilot_takeover_at_photo)."""

from __future__ import annotations

# ArduCopter mode names as the drill gives them -> PX4's mode for the same switch position
PX4_PILOT_MODES = {"LOITER": "POSCTL", "LAND": "AUTO.LAND", "RTL": "AUTO.RTL",
                   "AUTO": "AUTO.MISSION"}


class Pilot:
    """From photo ``pilot_takeover_at_photo`` on, the mode switch goes to each of
    ``pilot_modes`` in turn, ``pilot_mode_hold_s`` (simulated) apart. The mode changes as
    an RC switch changes it, with no STATUSTEXT (ArduCopter RC_Channel::read_mode_switch,
    PX4 manual_control)."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.next, self.at_s = 0, 0.0

    def step(self) -> None:
        v, f = self.v, self.v.cfg.faults
        if f.pilot_takeover_at_photo is None or not v.armed or \
                self.next >= len(f.pilot_modes) or \
                v.camera.image_index < f.pilot_takeover_at_photo or v.t_s < self.at_s:
            return
        mode = f.pilot_modes[self.next]
        v.set_mode(PX4_PILOT_MODES.get(mode, mode) if v.px4 else mode)
        self.next += 1
        self.at_s = v.t_s + f.pilot_mode_hold_s
