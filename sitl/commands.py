"""MAV_CMDs the vehicle runs, from COMMAND_LONG / COMMAND_INT or from a mission item.

Answers are the real autopilots' (see ``tests/golden/transcripts/``): an unknown command
is MAV_RESULT_UNSUPPORTED; disarming takes MAVSDK's NaN param2; a disarm in the air
needs the force magic and then the vehicle falls (``kill``); ArduCopter refuses to arm
in AUTO unless AUTO_OPTIONS bit 0 is set ("Arm: AUTO mode not armable"); PX4 refuses
mission mode until it has taken a new mission, takes DO_REPOSITION only in an AMSL frame
and does not know DO_SET_MISSION_CURRENT; PX4 takes photos on DO_DIGICAM_CONTROL (its
camera trigger), IMAGE_START_CAPTURE only from a mission.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl.personality import FORCE_DISARM_MAGIC, PX4_SUB_SHIFT
from sitl.personality import PX4_MAIN_SHIFT, land_mode, rtl_mode

A = M.MAV_RESULT_ACCEPTED
# MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME (9): newer MAVLink than pymavlink's dialect.
RESULT_UNSUPPORTED_MAV_FRAME = 9
AMSL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT})
ACCEPTED_ONLY = frozenset({M.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE, M.MAV_CMD_DO_SET_HOME,
                           M.MAV_CMD_IMAGE_STOP_CAPTURE})


def _finite(x) -> bool:
    return x == x and abs(x) != float("inf")


class Commands:
    """The command table of a vehicle (``v``: the SimVehicle)."""

    def __init__(self, vehicle):
        self.v = vehicle
        self.table = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self.arm_disarm,
            M.MAV_CMD_NAV_TAKEOFF: self.takeoff,
            M.MAV_CMD_DO_SET_MODE: self.set_mode,
            M.MAV_CMD_MISSION_START: self.mission_start,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda p, link, frame: self._mode(rtl_mode(
                self.v.px4)),
            M.MAV_CMD_NAV_LAND: lambda p, link, frame: self._mode(land_mode(self.v.px4)),
            M.MAV_CMD_DO_CHANGE_SPEED: self.change_speed,
            M.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW: self.gimbal_pitchyaw,
            M.MAV_CMD_DO_MOUNT_CONTROL: self.mount_control,
            M.MAV_CMD_CONDITION_YAW: self.condition_yaw,
            M.MAV_CMD_IMAGE_START_CAPTURE: self.image_start_capture,
            M.MAV_CMD_DO_DIGICAM_CONTROL: self.digicam_control,
            M.MAV_CMD_REQUEST_MESSAGE: self.request_message,
            M.MAV_CMD_SET_MESSAGE_INTERVAL:
                lambda p, link, frame: self.v.telemetry.set_interval(int(p[0]), p[1]),
            M.MAV_CMD_GET_MESSAGE_INTERVAL: self.get_message_interval,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self.capabilities,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self.set_mission_current,
            M.MAV_CMD_DO_REPOSITION: self.reposition,
        }

    def run(self, cmd: int, p: list[float], link, frame: int | None = None) -> int:
        """Run one command; returns its MAV_RESULT. ``link`` None: from the mission."""
        if cmd in ACCEPTED_ONLY:
            return A
        fn = self.table.get(cmd)
        if fn is None:
            return M.MAV_RESULT_UNSUPPORTED
        return fn(p, link, frame)

    def _mode(self, name: str) -> int:
        return A if self.v.set_mode(name) else M.MAV_RESULT_TEMPORARILY_REJECTED

    # --- arming and flying -------------------------------------------------------------
    def arm_disarm(self, p, link, frame) -> int:
        v = self.v
        if p[0] >= 0.5:
            return v.arm(link)
        forced = _finite(p[1]) and int(p[1]) == FORCE_DISARM_MAGIC
        return v.disarm(forced)

    def takeoff(self, p, link, frame) -> int:
        v = self.v
        if not v.armed:
            return M.MAV_RESULT_DENIED if not v.px4 else M.MAV_RESULT_TEMPORARILY_REJECTED
        if v.px4:  # PX4: param7 is AMSL; NaN -> MIS_TAKEOFF_ALT above home
            alt = p[6] - v.home.alt_amsl_m if _finite(p[6]) else \
                v.params.get("MIS_TAKEOFF_ALT", v.cfg.takeoff_alt_m)
        else:      # ArduCopter (GUIDED): param7 is metres above home
            if v.mode != "GUIDED":
                return M.MAV_RESULT_FAILED
            if v.landed_state() != M.MAV_LANDED_STATE_ON_GROUND:
                return M.MAV_RESULT_FAILED  # Mode::do_user_takeoff: "can't takeoff again!"
            alt = p[6] if _finite(p[6]) and p[6] > 0 else v.cfg.takeoff_alt_m
        v.takeoff(float(alt))
        return A

    def set_mode(self, p, link, frame) -> int:
        v = self.v
        custom = (int(p[1]) << PX4_MAIN_SHIFT) | (int(p[2]) << PX4_SUB_SHIFT) if v.px4 \
            else int(p[1])
        return A if v.set_mode_custom(custom) else M.MAV_RESULT_TEMPORARILY_REJECTED if \
            v.px4 else M.MAV_RESULT_FAILED

    def mission_start(self, p, link, frame) -> int:
        """PX4: only armed, with a mission it has taken; ArduCopter switches to AUTO
        (disarmed too: the mission then starts when it is armed in AUTO)."""
        v = self.v
        if not v.missions[0] or not v.mission_available():
            return M.MAV_RESULT_DENIED
        if v.px4 and not v.armed:
            return M.MAV_RESULT_DENIED
        v.set_mode("AUTO.MISSION" if v.px4 else "AUTO")
        return A

    def change_speed(self, p, link, frame) -> int:
        if p[1] > 0:
            self.v.frame.speed_m_s = min(float(p[1]), self.v.cfg.max_speed_m_s)
        return A

    def condition_yaw(self, p, link, frame) -> int:
        f = self.v.frame
        f.yaw_target_deg = float(p[0]) % 360.0 if p[3] == 0 else \
            (f.yaw_deg + float(p[0])) % 360.0
        return A

    def reposition(self, p, link, frame) -> int:
        """DO_REPOSITION: fly to a position and hold there (PX4: Hold mode, in the air
        only; ArduPilot: GUIDED, switching to it only when param2 asks)."""
        v = self.v
        if frame is None:
            return M.MAV_RESULT_COMMAND_INT_ONLY if not v.px4 else \
                RESULT_UNSUPPORTED_MAV_FRAME
        if v.px4 and frame not in AMSL_FRAMES:
            return RESULT_UNSUPPORTED_MAV_FRAME
        if v.px4 and (not v.armed or v.frame.landed):
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        change = int(p[1]) & M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE if _finite(p[1]) else 0
        if not v.px4 and v.mode != "GUIDED" and not change:
            return M.MAV_RESULT_DENIED
        v.set_mode("AUTO.LOITER" if v.px4 else "GUIDED")
        if not v.armed:
            return A  # ArduCopter takes the target on the ground too (and stays there)
        e, n = v.home.to_en(p[4], p[5])
        alt = p[6] - v.home.alt_amsl_m if frame in AMSL_FRAMES else p[6]
        v.frame.target_enu_m = [e, n, float(alt)]
        if _finite(p[0]) and p[0] > 0:
            v.frame.speed_m_s = min(float(p[0]), v.cfg.max_speed_m_s)
        return A

    # --- payload ----------------------------------------------------------------------
    def gimbal_pitchyaw(self, p, link, frame) -> int:
        flags = int(p[4]) if _finite(p[4]) else 0
        self.v.gimbal.point(p[0], p[1], bool(flags & M.GIMBAL_MANAGER_FLAGS_YAW_LOCK))
        return A

    def mount_control(self, p, link, frame) -> int:
        self.v.gimbal.point(p[0], p[2], False)
        return A

    def image_start_capture(self, p, link, frame) -> int:
        if link is not None and self.v.px4:
            return M.MAV_RESULT_UNSUPPORTED  # PX4 itself is no camera (its trigger is)
        self.v.capture()
        return A

    def digicam_control(self, p, link, frame) -> int:
        if p[4] >= 0.5:
            self.v.capture()
        return A

    # --- information -----------------------------------------------------------------
    def request_message(self, p, link, frame) -> int:
        return self.v.request_message(int(p[0]), link)

    def get_message_interval(self, p, link, frame) -> int:
        """MESSAGE_INTERVAL back on the asking link (both autopilots answer ACCEPTED)."""
        if link is not None:
            self.v.send(link, M.MAVLink_message_interval_message(
                int(p[0]), self.v.telemetry.interval_us(int(p[0]))))
        return A

    def capabilities(self, p, link, frame) -> int:
        if link is not None:
            self.v.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, link)
        return A

    def set_mission_current(self, p, link, frame) -> int:
        v = self.v
        if v.px4:
            return M.MAV_RESULT_UNSUPPORTED
        return A if v.set_current(int(p[0])) else M.MAV_RESULT_DENIED
