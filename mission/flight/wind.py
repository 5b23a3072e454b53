"""The wind once airborne: a vehicle on the ground estimates none (the checklist says
"unknown until airborne"), so it is checked again at the first photo."""

from __future__ import annotations

import time

from mission.flight.checklist import wind_check
from mission.flight.link import _Link
from mission.flight.operator import command_action


def wind_aloft(rec, watch, lt: float) -> None:
    """Once per sortie, at the first wind estimate a second into the flight (one from the
    ground, streamed at 1 Hz of wall time, may stay the latest a while in a fast
    simulation): :func:`check_wind_aloft`."""
    if watch.airborne_at is None:
        watch.airborne_at = time.monotonic()
    t = max(rec.latest_at.get("WIND", 0.0), rec.latest_at.get("WIND_COV", 0.0))
    if watch.wind_checked or t <= watch.airborne_at + 1.0:
        return
    watch.wind_checked = True
    check_wind_aloft(rec, watch, lt)


def check_wind_aloft(rec, watch, lt: float) -> None:
    """The wind once airborne (on the ground the estimators report none): above the limit,
    an event and a console line (the operator shows ``wind_aloft``); with a pilot to ask
    (``watch.on_wind``) the vehicle holds while he decides: on, or return (the sortie then
    ends as a pilot's RTL does: exit 130 and the --resume command)."""
    c = wind_check(rec)
    rec.record.event("wind_aloft", f"wind aloft: {c.value}" + ("" if c.ok else
                     f", above the limit ({c.need}): photos may miss their angles"),
                     ok=c.ok)
    if c.ok or watch.on_wind is None:
        return
    link = _Link(rec, lt)
    command_action(link, watch.px4, "hold")
    go_on = watch.on_wind(c)
    if rec.state.custom_mode != rec.state.commanded_mode:
        return  # someone else took it while the pilot was asked: the watch sees to it
    rec.record.event("wind_decision", "the pilot goes on in the wind" if go_on else
                     "the pilot returns: too much wind", go_on=go_on)
    command_action(link, watch.px4, "resume" if go_on else "rtl")
