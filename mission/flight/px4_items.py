"""The PX4 mission items as PX4 must fly them, and their MAVSDK MissionRaw form."""

from __future__ import annotations

import math

from mission import encode
from mission.build import Mission, Sortie

NAV_LOITER_TIME = 19


def _px4_flight_items(m: Mission, s: Sortie) -> list[encode.RawItem]:
    """The PX4 items as PX4 must fly them (belongs in mission.encode: issue 14 items 3-4).

    * NaN ("not used", as QGC and MAVSDK write it) for DO_GIMBAL_MANAGER_PITCHYAW's pitch
      and yaw rates, which PX4 otherwise takes as a rate command of 0 (gimbal level).
    * TAKEOFF yaw: the first photo's heading, as MAVSDK sets it (turn while climbing).
    * A photo waypoint gets MAVSDK's 0.5 s hold so that PX4 stops on it instead of
      cutting past within the acceptance radius; the sortie's first one holds long
      enough for a half turn (PX4 forgets the TAKEOFF yaw after the climb).
    * The photo hold is NAV_LOITER_TIME at the waypoint rather than NAV_DELAY: NAV_DELAY
      carries no position, and PX4 holds at its altitude field, 0 AMSL (the vehicle sank
      ~1.5 m/s until the photo); NAV_LOITER_TIME holds the waypoint and its yaw.
    """
    out, last_wp = [], None
    for it in encode.px4_items(m, s):
        p = [it.param1, it.param2, it.param3, it.param4]
        frame, cmd, x, y, z = it.frame, it.command, it.x, it.y, it.z
        if cmd == encode.DO_GIMBAL_MANAGER_PITCHYAW:
            p[2] = p[3] = math.nan
        elif cmd == encode.NAV_TAKEOFF:
            p[3] = s.waypoints[0].yaw_deg
        elif cmd == encode.NAV_WAYPOINT:
            if it.photo >= 0:
                p[0] = max(p[0], 0.5)
                if last_wp is None:
                    # PX4 drops the TAKEOFF yaw once it has climbed (Mission::
                    # set_mission_items, "ignore yaw here"): the heading at the first
                    # waypoint is unknown, so it holds long enough to turn half round.
                    p[0] = max(p[0], 180.0 / m.vehicle.yaw_rate_deg_s)
            last_wp = it
        elif cmd == encode.NAV_DELAY and last_wp is not None:
            cmd, frame = NAV_LOITER_TIME, last_wp.frame
            # param2 > 0: force_heading (the hold starts once the yaw is reached); param4:
            # the multicopter's yaw (PX4 parse_mavlink_mission_item, MAV_CMD_NAV_LOITER_TIME).
            p = [it.param1, 1.0, 0.0, last_wp.param4]
            x, y, z = last_wp.x, last_wp.y, last_wp.z
        out.append(encode.RawItem(it.seq, frame, cmd, it.current, it.autocontinue, *p,
                                  x, y, z, it.photo))
    return out


def _px4_items(m: Mission, s: Sortie):
    """MAVSDK MissionRaw items of :func:`_px4_flight_items`."""
    from mavsdk.plugins.mission_raw import MissionItem
    out = []
    for it in _px4_flight_items(m, s):
        k = encode.xy_scale(it.frame)
        out.append(MissionItem(seq=it.seq, frame=it.frame, command=it.command,
                               current=1 if it.seq == 0 else 0,
                               autocontinue=it.autocontinue, param1=it.param1,
                               param2=it.param2, param3=it.param3, param4=it.param4,
                               x=int(round(it.x * k)), y=int(round(it.y * k)), z=it.z,
                               mission_type=0))
    return out
