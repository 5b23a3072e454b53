"""Mission encodings: raw MAVLink items (ArduPilot and PX4 styles) and a MAVSDK MissionPlan.

Raw items (what MISSION_ITEM_INT carries; lat/lon in degrees here, x 1e7 on the wire):

* ArduPilot (Copter): item 0 is home (frame GLOBAL, AMSL); NAV_TAKEOFF; per photo
  CONDITION_YAW and DO_MOUNT_CONTROL (they run when the previous NAV command completes,
  so yaw and gimbal move on the way), NAV_WAYPOINT with the hold time, then
  DO_DIGICAM_CONTROL (runs once the waypoint and its hold are done); RETURN_TO_LAUNCH.
  All params numeric (ArduPilot rejects NaN).
* PX4: the items MAVSDK's mission plugin makes (``mission_impl.cpp``): NAV_TAKEOFF, per
  photo NAV_WAYPOINT (yaw in param 4), DO_CHANGE_SPEED, DO_GIMBAL_MANAGER_CONFIGURE once,
  DO_GIMBAL_MANAGER_PITCHYAW (pitch and yaw both set; flags 12 = roll and pitch lock,
  yaw relative to the vehicle; a 3-axis gimbal adds yaw lock, 16, and yaws absolutely),
  NAV_DELAY for the hold, IMAGE_START_CAPTURE(0, 0, 1, 0); RETURN_TO_LAUNCH.
"""

from __future__ import annotations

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
                           (w.loiter_time_s, m.vehicle.acceptance_radius_m, 0.0, w.yaw_deg),
                           w.lat_deg, w.lon_deg, round(w.alt_rel_m, 3), photo=w.photo))
        if w.photo >= 0:
            # DO_DIGICAM_CONTROL: session, zoom pos, zoom step, focus lock, shoot = 1.
            items.append(_item(len(items), FRAME_MISSION, DO_DIGICAM_CONTROL,
                               (0.0, 0.0, 0.0, 0.0), 1.0, 0.0, 0.0, photo=w.photo))
    items.append(_item(len(items), FRAME_MISSION, NAV_RETURN_TO_LAUNCH))
    return items


def px4_items(m: Mission, s: Sortie) -> list[RawItem]:
    """PX4 raw items of one sortie (MAVSDK's encoding), numbered from 0."""
    v = m.vehicle
    items = [_item(0, FRAME_GLOBAL_RELATIVE_ALT, NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0),
                   m.home_lat_deg, m.home_lon_deg, _takeoff_alt(s))]
    configured = False
    flags = GIMBAL_FLAGS_ROLL_PITCH_LOCK | (GIMBAL_FLAG_YAW_LOCK if v.gimbal == "three_axis"
                                            else 0)
    for w in s.waypoints:
        items.append(_item(len(items), FRAME_GLOBAL_RELATIVE_ALT, NAV_WAYPOINT,
                           (0.0, v.acceptance_radius_m, 0.0, w.yaw_deg), w.lat_deg, w.lon_deg,
                           round(w.alt_rel_m, 3), photo=w.photo))
        items.append(_item(len(items), FRAME_MISSION, DO_CHANGE_SPEED,
                           (1.0, v.cruise_speed_m_s, -1.0, 0.0)))
        if w.photo < 0:
            continue
        if not configured:
            # Take gimbal control as the primary controller (sysid/compid -2: "this").
            items.append(_item(len(items), FRAME_MISSION, DO_GIMBAL_MANAGER_CONFIGURE,
                               (-2.0, -2.0, -1.0, -1.0), 0.0, 0.0, 0.0))
            configured = True
        items.append(_item(len(items), FRAME_MISSION, DO_GIMBAL_MANAGER_PITCHYAW,
                           (w.gimbal_pitch_deg, w.gimbal_yaw_deg, 0.0, 0.0), float(flags),
                           0.0, 0.0, photo=w.photo))
        items.append(_item(len(items), FRAME_MISSION, NAV_DELAY,
                           (w.loiter_time_s, -1.0, -1.0, -1.0), photo=w.photo))
        items.append(_item(len(items), FRAME_MISSION, IMAGE_START_CAPTURE,
                           (0.0, 0.0, 1.0, 0.0), photo=w.photo))
    items.append(_item(len(items), FRAME_MISSION, NAV_RETURN_TO_LAUNCH))
    return items


def raw_items(m: Mission, s: Sortie) -> list[RawItem]:
    return ardupilot_items(m, s) if m.vehicle.autopilot == "ardupilot" else px4_items(m, s)


def photo_item_count(items: list[RawItem]) -> int:
    return sum(1 for it in items if it.command in (DO_DIGICAM_CONTROL, IMAGE_START_CAPTURE))


def mavsdk_mission_plan(m: Mission, s: Sortie):
    """A ``mavsdk`` MissionPlan of one sortie (PX4, generic), keyword arguments only.

    Item 0 takes off at home to the first waypoint's altitude; then one item per
    waypoint. Both gimbal angles are always set (PX4 mishandles NaN). Return-to-launch
    after the mission is set on the mission plugin by the flyer.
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
           "Waypoint"]
