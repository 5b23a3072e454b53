"""Who is flying: a mode change fly-plan did not command, or a landing it did not plan.

The pilot on the transmitter, a second ground station and the autopilot's failsafes
(battery, EKF/GPS, fence, RC or GCS loss, crash check) all outrank fly-plan. Once one of
them has changed the vehicle's mode during a sortie, or the vehicle has disarmed before
its last item, fly-plan sends nothing that moves it again in this run (no mode, no arming,
no take-off, no mission start): :class:`Watch` notices it, :func:`follow_down` follows the
vehicle until it has landed and disarmed (or the link is lost) and the flight ends with
:class:`~mission.flight.errors.TakenOver` (the pilot goes on with ``--resume`` if he
wishes).

Whose command it was comes from what the autopilot says: a failsafe announces itself in a
STATUSTEXT around its mode change (ArduCopter "Battery Failsafe", "EKF Failsafe", PX4
"Failsafe activated: ..."); a pilot's switch or another ground station's command comes
with none (MAVLink carries no reason in HEARTBEAT; ArduPilot logs it in its DataFlash MODE
record only).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from mission.flight.errors import TakenOver

# PX4 custom mode (px4_custom_mode.h): main mode in bits 16-23, AUTO sub mode in 24-31;
# the names QGroundControl shows.
PX4_MAIN_MODES = {1: "Manual", 2: "Altitude", 3: "Position", 4: "Auto", 5: "Acro",
                  6: "Offboard", 7: "Stabilized", 8: "Rattitude", 9: "Simple"}
PX4_AUTO_MODES = {1: "Ready", 2: "Takeoff", 3: "Hold", 4: "Mission", 5: "Return",
                  6: "Land", 8: "Follow Me", 9: "Precision Land", 10: "VTOL Takeoff"}
# ArduCopter (Copter/mode.h)
AP_COPTER_MODES = {0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED",
                   5: "LOITER", 6: "RTL", 7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT",
                   14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD", 17: "BRAKE", 18: "THROW",
                   19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL", 22: "FLOWHOLD",
                   23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE",
                   27: "AUTO_RTL", 28: "TURTLE"}
SEVERITY_WARNING = 4  # MAV_SEVERITY: 0 emergency ... 4 warning, 5 notice, 6 info
# A mode change is judged this long after it is seen: MISSION_CURRENT (1 Hz or more) may
# still name the item before PX4's own RTL item, and a failsafe's STATUSTEXT can trail it.
GRACE_S = 1.5
REASON_BEFORE_S = 5.0  # a failsafe's text may come a little before the mode it sets


def vehicle_mode_name(px4: bool, custom_mode: int | None) -> str:
    """The name a ground station shows for a HEARTBEAT custom mode."""
    if custom_mode is None:
        return "unknown"
    if not px4:
        return AP_COPTER_MODES.get(custom_mode, f"mode {custom_mode}")
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    if main == 4:
        return PX4_AUTO_MODES.get(sub, f"Auto sub mode {sub}")
    return PX4_MAIN_MODES.get(main, f"main mode {main}")


def autopilot_reason(st, t_change_s: float | None) -> str | None:
    """The warnings the autopilot sent around ``t_change_s`` (monotonic), joined."""
    if t_change_s is None:
        return None
    texts = []
    for t, severity, text in st.statustext_log:
        text = text.split("\t", 1)[0].strip()  # PX4: a tab ends a text also sent as event
        if severity <= SEVERITY_WARNING and text and \
                t_change_s - REASON_BEFORE_S <= t <= t_change_s + GRACE_S + 0.5 and \
                text not in texts:
            texts.append(text)
    return "; ".join(texts) or None


@dataclass(frozen=True)
class Takeover:
    """What was seen: the mode the vehicle is in, by whom, the autopilot's words."""

    mode: str
    by: str  # "a failsafe", "the pilot or another ground station", "the autopilot"
    reason: str  # the autopilot's STATUSTEXT, or why there is none
    seq: int | None  # the mission item current then


def _who(reason: str | None, landed: bool) -> tuple[str, str]:
    if reason:
        return "the autopilot (a failsafe)", reason
    if landed:
        return ("the autopilot or the pilot", "it disarmed before the sortie's last item "
                "and gave no reason")
    return ("the pilot or another ground station", "the autopilot gave no reason, as "
            "for a transmitter's mode switch or a ground station's command")


class Watch:
    """Is the vehicle still flying fly-plan's mission? One per sortie's mission phase.

    ``mission_mode``: the mode the mission flies in; the last mode fly-plan itself
    commanded (``state.commanded_mode``: the console's pause) is fly-plan's too. From
    the sortie's last item on (its return) the autopilot may change modes itself (PX4
    flies a mission's RTL item in Return mode)."""

    def __init__(self, rec, px4: bool, n_items: int, mission_mode: int, on_wind=None):
        self.rec, self.px4, self.n_items, self.mission_mode = rec, px4, n_items, mission_mode
        self.on_wind = on_wind  # FlyOptions.on_wind_aloft
        self._since: float | None = None
        self._first: tuple[int | None, float | None] | None = None  # (mode, changed at)
        self.wind_checked = False  # the wind once airborne (mission.flight.fly)
        self.airborne_at: float | None = None  # monotonic time the sortie was seen flying

    def _at_end(self, st) -> bool:
        return (st.mission_seq or 0) >= self.n_items - 1 or st.mission_state == 5

    def check(self) -> Takeover | None:
        """A :class:`Takeover` once a mode fly-plan did not command has held GRACE_S."""
        st = self.rec.state
        if not st.armed or self._at_end(st) or \
                st.custom_mode in (self.mission_mode, st.commanded_mode):
            self._since = None
            return None
        now = time.monotonic()
        if self._since is None:
            self._since = now
            self._first = (st.custom_mode, st.mode_changed_at)
        if now - self._since < GRACE_S:
            return None
        return self.takeover(landed=False)

    def takeover(self, landed: bool) -> Takeover:
        """What was seen; ``landed``: the vehicle disarmed before the sortie's end (after
        a foreign mode, when one was seen first: a fast simulation lands within GRACE_S)."""
        st = self.rec.state
        mode, t = st.custom_mode, st.mode_changed_at
        if landed and self._first is not None:
            (mode, t), landed = self._first, False
        elif landed:
            t = time.monotonic() - GRACE_S
        by, reason = _who(autopilot_reason(st, t), landed)
        return Takeover(vehicle_mode_name(self.px4, mode), by, reason, st.mission_seq)


def taken_over(rec, seen: Takeover, sortie: int, sorties: int, photos: int) -> TakenOver:
    """The event, the console's line (the operator listens to ``takeover`` events) and
    the error that ends the flight once the vehicle is down."""
    text = (f"{seen.by} took the vehicle in sortie {sortie}/{sorties} after {photos} "
            f"photo(s) of this run (item {seen.seq}): mode {seen.mode} - {seen.reason}; "
            f"fly-plan commands nothing more")
    rec.record.event("takeover", text, by=seen.by, reason=seen.reason, mode=seen.mode,
                     sortie=sortie, photos=photos, item=seen.seq)
    return TakenOver(text, seen.by, seen.reason, seen.mode, sortie, photos)


def follow_down(rec, status, on_status, link_timeout_s: float) -> str:
    """Record the vehicle, commanding nothing, until it has landed and disarmed; how it
    ended. A link silent for long, or a Ctrl-C, ends the following (not the vehicle)."""
    status.phase = "taken over"
    lost_after_s = max(15.0, 5.0 * link_timeout_s)  # the pilot may fly out of range a while
    while True:
        status.photos, status.battery_percent = rec.photos, rec.battery_percent
        on_status(status)
        st = rec.state
        if not st.armed:
            ended = "it landed and disarmed"
            break
        if rec.abort.is_set():  # Ctrl-C: stop following; the vehicle is not told anything
            rec.abort.clear()
            ended = "fly-plan stopped following it at your request while it was still armed"
            break
        if rec.silence_s > lost_after_s:
            ended = f"the link was lost ({rec.silence_s:.0f} s silent) while it was armed"
            break
        time.sleep(0.1)
    rec.record.event("takeover_end", ended, photos=rec.photos)
    status.phase = "landed" if not rec.state.armed else "taken over"
    on_status(status)
    return ended


__all__ = ["GRACE_S", "TakenOver", "Takeover", "Watch", "autopilot_reason",
           "follow_down", "taken_over", "vehicle_mode_name"]
