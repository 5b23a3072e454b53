"""Mission encodings: raw MAVLink items (ArduPilot and PX4 styles) and a MAVSDK MissionPlan.

Raw items (what MISSION_ITEM_INT carries; lat/lon in degrees here, x 1e7 on the wire):

* ArduPilot (Copter): item 0 is home (frame GLOBAL, AMSL); NAV_TAKEOFF; per photo
  CONDITION_YAW and DO_MOUNT_CONTROL (they run when the previous NAV command completes,
  so yaw and gimbal move on the way), NAV_WAYPOINT with the hold time, then
  DO_DIGICAM_CONTROL (runs once the waypoint and its hold are done); RETURN_TO_LAUNCH.
  All params numeric (ArduPilot rejects NaN). The hold is whole seconds, rounded up:
  AP_Mission stores NAV_WAYPOINT's param1 in the uint16 ``cmd.p1`` ("delay at waypoint
  in seconds"), so 1.31 s would be read back as 1 s.
* PX4: NAV_TAKEOFF (yaw NaN: keep the heading); per photo DO_GIMBAL_MANAGER_CONFIGURE
  once, DO_GIMBAL_MANAGER_PITCHYAW (pitch and yaw set, rates NaN = "not used", as MAVSDK
  and QGC write them; flags 12 = roll and pitch lock, yaw relative to the vehicle; a
  3-axis gimbal adds yaw lock, 16, and yaws absolutely) *before* the waypoint, so the
  gimbal turns on the way; NAV_WAYPOINT with the hold in param1 and the yaw in param4;
  DO_CHANGE_SPEED; IMAGE_START_CAPTURE(0, 0, 1, 0); RETURN_TO_LAUNCH.
  The hold is the waypoint's own, not a NAV_DELAY after it: PX4's navigator counts a
  multicopter NAV_WAYPOINT's ``time_inside`` (param1) once position and yaw are reached,
  the position setpoint staying the waypoint's, altitude included. A NAV_DELAY is a
  MAV_FRAME_MISSION item whose param5..7 PX4 copies into ``mission_item_s.params[4..6]``,
  the union members that also hold ``altitude``; with zeros there (as MAVSDK writes it)
  the item carries 0 m AMSL. Measured on real PX4 SIH (benchmarks/px4_hold.py, master
  02e73e3) neither encoding sinks in 1-3 s holds (lowest -1.05 m with NAV_DELAY, -1.09 m
  with the waypoint hold, both from the approach): the waypoint hold is the one whose
  altitude is the waypoint's by construction, and one item fewer per photo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mission.build import Mission, Sortie, Waypoint

# MAVLink numbers (common.xml), spelled out so that exports need no pymavlink import.
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
NAV_WAYPOINT = 16
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_DELAY = 93
CONDITION_YAW = 115
DO_CHANGE_SPEED = 178
DO_DIGICAM_CONTROL = 203
DO_MOUNT_CONTROL = 205
IMAGE_START_CAPTURE = 2000
DO_GIMBAL_MANAGER_PITCHYAW = 1000
DO_GIMBAL_MANAGER_CONFIGURE = 1001
MOUNT_MODE_MAVLINK_TARGETING = 2
GIMBAL_FLAGS_ROLL_PITCH_LOCK = 4 | 8
GIMBAL_FLAG_YAW_LOCK = 16
NAN = float("nan")  # "not used", where QGC and MAVSDK write NaN
# Commands of PX4's gimbal-manager protocol: ArduPilot refuses DO_GIMBAL_MANAGER_CONFIGURE
# in a mission (MAV_MISSION_UNSUPPORTED), so a file holding them is PX4-only.
PX4_ONLY_COMMANDS = {DO_GIMBAL_MANAGER_PITCHYAW: "DO_GIMBAL_MANAGER_PITCHYAW",
                     DO_GIMBAL_MANAGER_CONFIGURE: "DO_GIMBAL_MANAGER_CONFIGURE"}

# Frames whose x/y are latitude/longitude (sent x 1e7 in MISSION_ITEM_INT); in the others
# (MISSION, local) params 5 and 6 travel as they are.
GLOBAL_FRAMES = {0, 3, 5, 6, 10, 11}


def xy_scale(frame: int) -> float:
    """Factor between a raw item's x/y and MISSION_ITEM_INT's int32 x/y."""
    return 1e7 if frame in GLOBAL_FRAMES else 1.0


@dataclass(frozen=True)
class RawItem:
    """One mission item: MAVLink MISSION_ITEM_INT fields, lat/lon in degrees.

    ``photo`` is the plan image index a photo command belongs to (-1 otherwise).
    """

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: float
    y: float
    z: float
    photo: int = -1

    @property
    def params(self) -> list[float]:
        return [self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z]


def _item(seq, frame, command, p=(0.0, 0.0, 0.0, 0.0), x=0.0, y=0.0, z=0.0, photo=-1,
          current=0):
    return RawItem(seq, frame, command, current, 1, float(p[0]), float(p[1]), float(p[2]),
                   float(p[3]), float(x), float(y), float(z), photo)


def _takeoff_alt(s: Sortie) -> float:
    return round(s.waypoints[0].alt_rel_m, 2)


def ardupilot_items(m: Mission, s: Sortie) -> list[RawItem]:
    """ArduPilot Copter raw items of one sortie, item 0 = home."""
    items = [_item(0, FRAME_GLOBAL, NAV_WAYPOINT, x=m.home_lat_deg, y=m.home_lon_deg,
                   z=m.home_alt_amsl_m, current=1)]
    items.append(_item(1, FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, x=m.home_lat_deg,
                       y=m.home_lon_deg, z=_takeoff_alt(s)))
    for w in s.waypoints:
        seq = len(items)
        if w.photo >= 0:
            # CONDITION_YAW: angle, rate, direction (0: shortest), absolute (0).
            items.append(_item(seq, FRAME_MISSION, CONDITION_YAW,
                               (w.yaw_deg, m.vehicle.yaw_rate_deg_s, 0.0, 0.0)))
            # DO_MOUNT_CONTROL: pitch, roll, yaw (body frame), ..., mode in param 7.
            items.append(_item(seq + 1, FRAME_MISSION, DO_MOUNT_CONTROL,
                               (w.gimbal_pitch_deg, 0.0, w.gimbal_yaw_deg, 0.0), 0.0, 0.0,
                               MOUNT_MODE_MAVLINK_TARGETING))
        seq = len(items)
        items.append(_item(seq, FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT,
                           (ardupilot_hold_s(w.loiter_time_s), m.vehicle.acceptance_radius_m,
                            0.0, w.yaw_deg),
                           w.lat_deg, w.lon_deg, round(w.alt_rel_m, 3), photo=w.photo))
        if w.photo >= 0:
            # DO_DIGICAM_CONTROL: session, zoom pos, zoom step, focus lock, shoot = 1.
            items.append(_item(len(items), FRAME_MISSION, DO_DIGICAM_CONTROL,
                               (0.0, 0.0, 0.0, 0.0), 1.0, 0.0, 0.0, photo=w.photo))
    items.append(_item(len(items), FRAME_MISSION, NAV_RETURN_TO_LAUNCH))
    return items


def ardupilot_hold_s(hold_s: float) -> int:
    """A hold as ArduPilot keeps it: whole seconds (uint16), rounded up so that the
    vehicle settles at least as long as planned."""
    return min(65535, max(0, math.ceil(round(hold_s, 6))))


def px4_items(m: Mission, s: Sortie) -> list[RawItem]:
    """PX4 raw items of one sortie, numbered from 0 (see the module docstring)."""
    v = m.vehicle
    items = [_item(0, FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, (0.0, 0.0, 0.0, NAN),
                   m.home_lat_deg, m.home_lon_deg, _takeoff_alt(s))]
    configured = False
    flags = GIMBAL_FLAGS_ROLL_PITCH_LOCK | (GIMBAL_FLAG_YAW_LOCK if v.gimbal == "three_axis"
                                            else 0)
    for w in s.waypoints:
        if w.photo >= 0:
            if not configured:
                # Take gimbal control as the primary controller (sysid/compid -2: "this").
                items.append(_item(len(items), FRAME_MISSION, DO_GIMBAL_MANAGER_CONFIGURE,
                                   (-2.0, -2.0, -1.0, -1.0), 0.0, 0.0, 0.0))
                configured = True
            items.append(_item(len(items), FRAME_MISSION, DO_GIMBAL_MANAGER_PITCHYAW,
                               (w.gimbal_pitch_deg, w.gimbal_yaw_deg, NAN, NAN), float(flags),
                               0.0, 0.0, photo=w.photo))
        hold_s = w.loiter_time_s if w.photo >= 0 else 0.0
        items.append(_item(len(items), FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT,
                           (hold_s, v.acceptance_radius_m, 0.0, w.yaw_deg), w.lat_deg,
                           w.lon_deg, round(w.alt_rel_m, 3), photo=w.photo))
        items.append(_item(len(items), FRAME_MISSION, DO_CHANGE_SPEED,
                           (1.0, v.cruise_speed_m_s, -1.0, 0.0)))
        if w.photo >= 0:
            items.append(_item(len(items), FRAME_MISSION, IMAGE_START_CAPTURE,
                               (0.0, 0.0, 1.0, 0.0), photo=w.photo))
    items.append(_item(len(items), FRAME_MISSION, NAV_RETURN_TO_LAUNCH))
    return items


def px4_only_commands(items: list[RawItem]) -> list[str]:
    """Names of the PX4-only commands (gimbal manager) among ``items``."""
    return sorted({PX4_ONLY_COMMANDS[it.command] for it in items
                   if it.command in PX4_ONLY_COMMANDS})


def raw_items(m: Mission, s: Sortie) -> list[RawItem]:
    return ardupilot_items(m, s) if m.vehicle.autopilot == "ardupilot" else px4_items(m, s)


def photo_item_count(items: list[RawItem]) -> int:
    return sum(1 for it in items if it.command in (DO_DIGICAM_CONTROL, IMAGE_START_CAPTURE))


def mavsdk_raw_items(m: Mission, s: Sortie) -> list:
    """:func:`px4_items` as ``mavsdk`` MissionRaw items (x/y as int32 x 1e7), for
    ``MissionRaw.upload_mission``: the PX4 encoding with the hold on the waypoint, which
    MAVSDK's Mission plugin cannot express (it writes every hold as a NAV_DELAY)."""
    from mavsdk.plugins.mission_raw import MissionItem

    return [MissionItem(seq=it.seq, frame=it.frame, command=it.command,
                        current=1 if it.seq == 0 else 0, autocontinue=it.autocontinue,
                        param1=it.param1, param2=it.param2, param3=it.param3,
                        param4=it.param4, x=int(round(it.x * xy_scale(it.frame))),
                        y=int(round(it.y * xy_scale(it.frame))), z=it.z, mission_type=0)
            for it in px4_items(m, s)]


def mavsdk_mission_plan(m: Mission, s: Sortie):
    """A ``mavsdk`` MissionPlan of one sortie (PX4, generic), keyword arguments only.

    Item 0 takes off at home to the first waypoint's altitude; then one item per
    waypoint. Both gimbal angles are always set (PX4 mishandles NaN). Return-to-launch
    after the mission is set on the mission plugin by the flyer. MAVSDK writes each
    photo's hold as a NAV_DELAY (zeros in param5..7, see the module docstring) and its
    gimbal commands after the waypoint; :func:`mavsdk_raw_items` uploads fly-plan's own
    PX4 encoding (hold on the waypoint, gimbal turned on the way) instead.
    """
    from mavsdk.plugins.mission import MissionItem, MissionPlan

    v = m.vehicle
    first = s.waypoints[0]

    def item(lat, lon, alt, w, photo, action):
        return MissionItem(
            latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt,
            speed_m_s=v.cruise_speed_m_s, is_fly_through=not photo,
            gimbal_pitch_deg=w.gimbal_pitch_deg, gimbal_yaw_deg=w.gimbal_yaw_deg,
            camera_action=(MissionItem.CameraAction.TAKE_PHOTO if photo
                           else MissionItem.CameraAction.NONE),
            loiter_time_s=w.loiter_time_s if photo else 0.0, camera_photo_interval_s=1.0,
            acceptance_radius_m=v.acceptance_radius_m, yaw_deg=w.yaw_deg,
            camera_photo_distance_m=0.0, vehicle_action=action)

    items = [item(m.home_lat_deg, m.home_lon_deg, first.alt_rel_m, first, False,
                  MissionItem.VehicleAction.TAKEOFF)]
    items += [item(w.lat_deg, w.lon_deg, w.alt_rel_m, w, w.photo >= 0,
                   MissionItem.VehicleAction.NONE) for w in s.waypoints]
    return MissionPlan(mission_items=items)


__all__ = ["RawItem", "raw_items", "ardupilot_items", "px4_items", "mavsdk_mission_plan",
           "mavsdk_raw_items", "px4_only_commands", "ardupilot_hold_s", "Waypoint"]
