"""The PX4 mission items as PX4 must fly them and as fly-plan uploads them."""

from __future__ import annotations

import math
from dataclasses import replace

from mission import encode
from mission.build import Mission, Sortie

NAV_LOITER_TIME = 19


def _px4_flight_items(m: Mission, s: Sortie) -> list[encode.RawItem]:
    """The PX4 items of :func:`mission.encode.px4_items` as fly-plan flies them (measured
    on real PX4 SIH, tests/test_real_autopilots.py; issue 14 items 3-4):

    * NaN ("not used", as QGC and MAVSDK write it) for DO_GIMBAL_MANAGER_PITCHYAW's pitch
      and yaw rates, which PX4 otherwise takes as a rate command of 0 (gimbal level).
    * TAKEOFF yaw: the first photo's heading, as MAVSDK sets it (turn while climbing).
    * A photo waypoint keeps MAVSDK's 0.5 s hold (PX4 stops on it instead of cutting
      past within the acceptance radius), and the photo hold follows as NAV_LOITER_TIME
      at the waypoint with force_heading (param2 1) and the yaw (param4): PX4 counts a
      waypoint "reached" within MIS_YAW_ERR (12 deg) of its yaw and holds the heading it
      has, so a hold on the waypoint alone left photos up to 3.4 deg off and the demo
      3.6 points below its plan; with the loiter, every photo is within 0.2 deg.
      (NAV_DELAY carries no position: PX4 held its altitude field, 0 AMSL.)
    * DO_GIMBAL_MANAGER_PITCHYAW once the photo's waypoint is reached, before the loiter
      (given before the waypoint, PX4 SIH reported pitches up to 23 deg off at the
      photos).
    * The sortie's first photo waypoint holds for a half turn: PX4 drops the TAKEOFF
      yaw once it has climbed (Mission::set_mission_items, "ignore yaw here").
    """
    out, first = [], True

    def add(frame, cmd, p, x, y, z, it):
        out.append(encode.RawItem(len(out), frame, cmd, it.current, it.autocontinue, *p,
                                  x, y, z, it.photo))
    pending = None
    for it in encode.px4_items(m, s):
        p = [it.param1, it.param2, it.param3, it.param4]
        if it.command == encode.DO_GIMBAL_MANAGER_PITCHYAW:
            pending = (it, [p[0], p[1], math.nan, math.nan])
            continue  # given at the photo's waypoint (below)
        elif it.command == encode.NAV_TAKEOFF:
            p[3] = s.waypoints[0].yaw_deg
        elif it.command == encode.NAV_DELAY:
            continue  # (an older encoding's hold: the loiter below replaces it)
        if it.command == encode.NAV_WAYPOINT and it.photo >= 0:
            hold = max(it.param1, _delay_after(it, s))
            p[0] = 180.0 / m.vehicle.yaw_rate_deg_s if first else 0.5
            first = False
            add(it.frame, it.command, p, it.x, it.y, it.z, it)
            if pending is not None:
                g, gp = pending
                add(g.frame, g.command, gp, g.x, g.y, g.z, g)
                pending = None
            add(it.frame, NAV_LOITER_TIME, [hold, 1.0, 0.0, it.param4], it.x, it.y, it.z, it)
            continue
        add(it.frame, it.command, p, it.x, it.y, it.z, it)
    return out


def _delay_after(wp: encode.RawItem, s: Sortie) -> float:
    """The photo's planned hold (the waypoint's loiter time)."""
    for w in s.waypoints:
        if w.photo == wp.photo:
            return w.loiter_time_s
    return 0.0


def px4_upload_items(m: Mission, s: Sortie) -> list[encode.RawItem]:
    """:func:`_px4_flight_items` as uploaded: item 0 current, no other (MAVSDK and QGC
    refuse to upload a mission with more or less than one current item)."""
    return [replace(it, current=1 if it.seq == 0 else 0) for it in _px4_flight_items(m, s)]
