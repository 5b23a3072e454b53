"""What differs between the PX4 and the ArduCopter the vehicle can be: mode numbers,
default parameters, versions, texts. Mode numbers are pymavlink's own constants.

Sources read for the behaviour (see the golden transcripts for what the real ones
answered): PX4 ``commander`` (mode switches, "Switching to ... is currently not
available"), ``navigator/mission`` (a finished mission, NAV_DELAY); ArduPilot
``ArduCopter/mode.cpp`` and ``AP_Arming`` ("Arm: AUTO mode not armable", AUTO_OPTIONS),
``GCS_MAVLink/MissionItemProtocol.cpp`` (re-requests, INVALID_SEQUENCE for stray items),
``AP_Camera_Backend::prep_mavlink_msg_camera_feedback`` (the vehicle's attitude).
"""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

PX4_MAIN = {"MANUAL": mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL,
            "ALTCTL": mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL,
            "POSCTL": mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL,
            "AUTO": mavutil.PX4_CUSTOM_MAIN_MODE_AUTO}
PX4_AUTO = {"READY": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY,
            "TAKEOFF": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF,
            "LOITER": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER,
            "MISSION": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION,
            "RTL": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL,
            "LAND": mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND}
PX4_MAIN_SHIFT, PX4_SUB_SHIFT = 16, 24  # PX4's custom_mode: main mode byte 2, sub byte 3
APM_MODES = {"STABILIZE": M.COPTER_MODE_STABILIZE, "AUTO": M.COPTER_MODE_AUTO,
             "GUIDED": M.COPTER_MODE_GUIDED, "LOITER": M.COPTER_MODE_LOITER,
             "RTL": M.COPTER_MODE_RTL, "LAND": M.COPTER_MODE_LAND}

# The param2 of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm in the air (MAVLink's
# "magic number" both autopilots check).
FORCE_DISARM_MAGIC = 21196
# ArduCopter AUTO_OPTIONS bit 0: allow arming in AUTO.
AUTO_OPTIONS_ALLOW_ARMING = 1 << 0

NAV_COMMANDS = frozenset({M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                          M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY,
                          M.MAV_CMD_NAV_LOITER_TIME})
# Mission-item commands the vehicle executes or stores; others -> MAV_MISSION_UNSUPPORTED.
MISSION_COMMANDS = NAV_COMMANDS | frozenset({
    M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_MOUNT_CONTROL,
    M.MAV_CMD_CONDITION_YAW, M.MAV_CMD_IMAGE_START_CAPTURE, M.MAV_CMD_IMAGE_STOP_CAPTURE,
    M.MAV_CMD_DO_DIGICAM_CONTROL, M.MAV_CMD_DO_SET_HOME, M.MAV_CMD_DO_SET_ROI_LOCATION,
    M.MAV_CMD_DO_SET_ROI_NONE, M.MAV_CMD_DO_JUMP, M.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    M.MAV_CMD_NAV_LOITER_UNLIM})

# ArduPilot's names of mission commands (AP_Mission::Mission_Command::type()), as its
# "Mission: N NAME" text says them when it starts an item.
AP_COMMAND_NAMES = {
    M.MAV_CMD_NAV_WAYPOINT: "WP", M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL",
    M.MAV_CMD_NAV_LOITER_UNLIM: "LoitUnlim", M.MAV_CMD_NAV_LOITER_TIME: "LoitTime",
    M.MAV_CMD_DO_CHANGE_SPEED: "ChangeSpeed", M.MAV_CMD_DO_SET_HOME: "SetHome",
    M.MAV_CMD_DO_DIGICAM_CONTROL: "DigiCamCtrl", M.MAV_CMD_DO_SET_CAM_TRIGG_DIST:
    "SetCamTrigDst", M.MAV_CMD_DO_SET_ROI: "SetROI", M.MAV_CMD_NAV_TAKEOFF: "Takeoff",
    M.MAV_CMD_NAV_LAND: "Land", M.MAV_CMD_CONDITION_YAW: "CondYaw",
    M.MAV_CMD_NAV_DELAY: "Delay", M.MAV_CMD_DO_MOUNT_CONTROL: "MountControl",
    M.MAV_CMD_DO_JUMP: "Jump", M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: "GimbalPitchYaw"}


def ap_mission_text(seq: int, command: int) -> str:
    """What ArduPilot says when it starts mission item ``seq`` (AP_Mission::start_command)."""
    return f"Mission: {seq} {AP_COMMAND_NAMES.get(command, '?')}"


def version(px4: bool) -> int:
    """AUTOPILOT_VERSION.flight_sw_version: major, minor, patch, FIRMWARE_VERSION_TYPE."""
    major, minor, patch = (1, 15, 0) if px4 else (4, 5, 7)
    return (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_OFFICIAL


def custom_mode(px4: bool, mode: str) -> int:
    """HEARTBEAT.custom_mode of a mode name ('AUTO.MISSION', 'POSCTL'; 'AUTO', 'GUIDED')."""
    if not px4:
        return APM_MODES[mode]
    if mode.startswith("AUTO."):
        return (PX4_MAIN["AUTO"] << PX4_MAIN_SHIFT) | (PX4_AUTO[mode[5:]] << PX4_SUB_SHIFT)
    return PX4_MAIN[mode] << PX4_MAIN_SHIFT


def mode_name(px4: bool, custom: int) -> str | None:
    """The mode name of a custom mode, or None where the vehicle has no such mode."""
    if not px4:
        return {v: k for k, v in APM_MODES.items()}.get(custom)
    main, sub = (custom >> PX4_MAIN_SHIFT) & 0xFF, (custom >> PX4_SUB_SHIFT) & 0xFF
    if main == PX4_MAIN["AUTO"]:
        name = {v: k for k, v in PX4_AUTO.items()}.get(sub)
        return None if name is None else f"AUTO.{name}"
    return {v: k for k, v in PX4_MAIN.items()}.get(main)


# What a vehicle set up for a survey has (the pre-flight checklist, mission.flight.checklist,
# reads them): link-loss and low-battery failsafes to return, a geofence that acts.
PX4_SAFETY = {"NAV_DLL_ACT": 2.0, "COM_LOW_BAT_ACT": 3.0, "GF_ACTION": 3.0,
              "GF_MAX_HOR_DIST": 1000.0, "GF_MAX_VER_DIST": 150.0}
AP_SAFETY = {"FS_GCS_ENABLE": 1.0, "BATT_FS_LOW_ACT": 2.0, "FENCE_ENABLE": 1.0,
             "FENCE_TYPE": 3.0, "FENCE_ACTION": 1.0, "FENCE_RADIUS": 1000.0,
             "FENCE_ALT_MAX": 150.0}


def default_params(px4: bool, takeoff_alt_m: float, rtl_alt_m: float) -> dict[str, float]:
    return {**_default_params(px4, takeoff_alt_m, rtl_alt_m),
            **(PX4_SAFETY if px4 else AP_SAFETY)}


def _default_params(px4: bool, takeoff_alt_m: float, rtl_alt_m: float) -> dict[str, float]:
    if px4:
        return {"MIS_TAKEOFF_ALT": takeoff_alt_m, "RTL_RETURN_ALT": rtl_alt_m,
                "MPC_XY_CRUISE": 5.0, "NAV_DLL_ACT": 0.0, "COM_RC_IN_MODE": 4.0,
                "SYS_AUTOSTART": 10040.0, "BAT_LOW_THR": 0.15, "MAV_SYS_ID": 1.0,
                "TRIG_MODE": 1.0, "TRIG_INTERFACE": 3.0, "MNT_MODE_IN": 4.0,
                "MNT_MODE_OUT": 0.0, "MNT_MIN_PITCH": -90.0, "MIS_YAW_ERR": 12.0,
                # the gimbal module's AUX output as PX4 ships it: no stabilisation
                "MNT_MAX_PITCH": 45.0, "MNT_DO_STAB": 0.0, "MNT_RANGE_ROLL": 90.0}
    return {"RTL_ALT": rtl_alt_m * 100, "WPNAV_SPEED": 500.0, "FS_GCS_ENABLE": 0.0,
            "FRAME_CLASS": 1.0, "BATT_LOW_VOLT": 14.0, "SYSID_THISMAV": 1.0,
            "MNT1_TYPE": 1.0, "CAM1_TYPE": 1.0, "MNT1_PITCH_MIN": -90.0,
            "MNT1_PITCH_MAX": 10.0, "AUTO_OPTIONS": 0.0, **AP_SERVO_FUNCTIONS}


# A quad's motors on SERVO1-4 (33-36), the mount's tilt servo on 6 (7) and the camera
# trigger on 7 (10), as ../shared/tools/ardupilot-sitl/mount_camera.parm sets them.
AP_SERVO_FUNCTIONS = {f"SERVO{i}_FUNCTION": float({1: 33, 2: 34, 3: 35, 4: 36, 6: 7,
                                                   7: 10}.get(i, 0)) for i in range(1, 17)}


def rtl_mode(px4: bool) -> str:
    return "AUTO.RTL" if px4 else "RTL"


def land_mode(px4: bool) -> str:
    return "AUTO.LAND" if px4 else "LAND"


def hold_mode(px4: bool) -> str:
    return "AUTO.LOITER" if px4 else "GUIDED"
