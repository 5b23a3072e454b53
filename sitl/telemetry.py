"""What the vehicle streams: heartbeats (autopilot, camera, gimbal), position, attitude,
gimbal attitude, GPS, system and battery state, landed state, home, mission current.

Paced by the wall clock (as a real autopilot's streams are), never by simulated steps:
what is sent reads the state of the last step and draws nothing, so the stream rate
cannot change the flight. Each streamed message has its own interval, which
MAV_CMD_SET_MESSAGE_INTERVAL changes as the real autopilots do (PX4's
``MavlinkReceiver::set_message_interval``, ArduPilot's ``GCS_MAVLINK::set_message_interval``):
0 restores the default, -1 stops it, a message the vehicle does not stream (and, on PX4,
HEARTBEAT) is FAILED. Unlike them the intervals are the vehicle's, not one link's.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import personality as P
from sitl.payload import GIMBAL_DEVICE_ID, component_heartbeats

HEARTBEAT_S, FAST_S, SLOW_S = 1.0, 0.1, 1.0
# What each stream carries by default (message ids).
FAST_IDS = (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS,
            M.MAVLINK_MSG_ID_GPS_RAW_INT)
_FAST = frozenset(FAST_IDS)
SLOW_IDS = (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_BATTERY_STATUS,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_HOME_POSITION,
            M.MAVLINK_MSG_ID_MISSION_CURRENT)
# ArduPilot clamps a requested interval to [1 ms, 60 s] (a negative one other than -1
# included: it becomes 1 ms).
MIN_INTERVAL_S, MAX_INTERVAL_S = 0.001, 60.0
# Every sensor present, enabled and healthy, and the pre-arm checks passed.
SENSORS = 0x3FFFFF | M.MAV_SYS_STATUS_PREARM_CHECK
CELLS = 4
UNUSED_CELL_MV = 65535


class Telemetry:
    """The streams of one vehicle (``v``: the SimVehicle)."""

    def __init__(self, vehicle):
        self.v = vehicle
        self._last = {"hb": -1.0, "log": -1.0}
        self._state = None
        slow = SLOW_IDS + ((M.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS, M.MAVLINK_MSG_ID_WIND_COV)
                           if vehicle.px4 else (M.MAVLINK_MSG_ID_WIND,))
        # message id -> seconds between two (0: stopped); the defaults to restore
        self.default_s = {**{i: FAST_S for i in FAST_IDS}, **{i: SLOW_S for i in slow}}
        self.interval_s = dict(self.default_s)
        self._sent_at = {i: -1.0 for i in self.default_s}

    def set_interval(self, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL; returns the MAV_RESULT."""
        if msg_id not in self.default_s:
            return M.MAV_RESULT_FAILED  # not streamed here (HEARTBEAT included)
        if interval_us == 0:
            self.interval_s[msg_id] = self.default_s[msg_id]
        elif interval_us == -1 or (interval_us < 0 and self.v.px4):
            self.interval_s[msg_id] = 0.0
        else:
            self.interval_s[msg_id] = min(MAX_INTERVAL_S, max(MIN_INTERVAL_S, interval_us / 1e6))
        return M.MAV_RESULT_ACCEPTED

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL's value: -1 stopped, 0 not streamed here, else microseconds."""
        if msg_id not in self.interval_s:
            return 0
        s = self.interval_s[msg_id]
        return -1 if s == 0.0 else int(round(s * 1e6))

    def _due_ids(self, wall_s: float) -> set[int]:
        due = set()
        for i, period in self.interval_s.items():
            if period > 0.0 and wall_s - self._sent_at[i] >= period:
                self._sent_at[i] = wall_s
                due.add(i)
        return due

    def _due(self, name: str, wall_s: float, period_s: float) -> bool:
        if wall_s - self._last[name] >= period_s:
            self._last[name] = wall_s
            return True
        return False

    def state_changed(self) -> None:
        """A change of mode, arming or landed state is sent at once (at any speed-up a
        ground station sees every state the vehicle went through)."""
        state = (self.v.mode, self.v.armed, self.v.landed_state())
        if state != self._state:
            self._state = state
            self.v.broadcast(self.heartbeat())
            self.v.broadcast(M.MAVLink_extended_sys_state_message(
                M.MAV_VTOL_STATE_UNDEFINED, state[2]))

    def periodic(self, wall_s: float) -> None:
        self.state_changed()
        if self._due("hb", wall_s, HEARTBEAT_S):
            self.v.broadcast(self.heartbeat())
            for compid, hb in component_heartbeats():
                self.v.broadcast(hb, compid)
        due = self._due_ids(wall_s)
        log = self._due("log", wall_s, FAST_S) and self.v.onboard is not None
        if log or not _FAST.isdisjoint(due):
            self.fast(due, log)
        if not due <= _FAST:
            self.slow(due)

    # --- messages ----------------------------------------------------------------
    def heartbeat(self):
        v = self.v
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | \
            M.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        ap = M.MAV_AUTOPILOT_PX4 if v.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA
        state = M.MAV_STATE_ACTIVE if v.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, ap, base,
                                           P.custom_mode(v.px4, v.mode), state, 3)

    def autopilot_version(self):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        return M.MAVLink_autopilot_version_message(caps, P.version(self.v.px4), 0, 0, 0,
                                                   [0] * 8, [0] * 8, [0] * 8, 0, 0, 1,
                                                   [0] * 18)

    def home_position(self):
        lat, lon, alt = self.v.home.to_lla(0, 0, 0)
        return M.MAVLink_home_position_message(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                               0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                               int(self.v.t_s * 1e6))

    def attitude_rad(self) -> tuple[float, float, float]:
        roll, pitch = self.v.frame.tilt_deg()
        yaw = (math.radians(self.v.frame.yaw_deg) + math.pi) % (2 * math.pi) - math.pi
        return math.radians(roll), math.radians(pitch), yaw

    def fast(self, due, log: bool = False) -> None:
        """The position, attitude, gimbal and GPS messages among ``due`` (ids), and with
        ``log`` the onboard log's state record (at its own rate, whatever is streamed),
        from one reading of the state."""
        v, f, g = self.v, self.v.frame, self.v.gimbal
        e, n, u = f.estimate_enu_m()
        lat, lon, alt = v.home.to_lla(e, n, u)
        tb = int(v.t_s * 1000)
        roll, pitch, yaw = self.attitude_rad()
        if M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT in due:
            vel = f.vel_enu_m_s
            v.broadcast(M.MAVLink_global_position_int_message(
                tb, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(u * 1000),
                int(vel[1] * 100), int(vel[0] * 100), int(-vel[2] * 100),
                int((f.yaw_deg % 360.0) * 100)))
        if M.MAVLINK_MSG_ID_ATTITUDE in due:
            v.broadcast(M.MAVLink_attitude_message(tb, roll, pitch, yaw, 0, 0, 0))
        if M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION in due:
            q = v.quaternion(math.degrees(roll), math.degrees(pitch), math.degrees(yaw))
            v.broadcast(M.MAVLink_attitude_quaternion_message(tb, *q, 0, 0, 0, [0, 0, 0, 0]))
        if M.MAVLINK_MSG_ID_GIMBAL_DEVICE_ATTITUDE_STATUS in due:
            gq = v.quaternion(*g.reported_rpy_deg(math.degrees(roll), math.degrees(pitch),
                                                  f.yaw_deg))
            v.broadcast(M.MAVLink_gimbal_device_attitude_status_message(
                0, 0, tb, g.device_flags(), gq, 0, 0, 0, 0, 0, 0, 1))
        if M.MAVLINK_MSG_ID_GPS_RAW_INT in due:
            self._gps_raw(e, n, u)
        if log:
            v.onboard.state(v.t_s, v._utc0 + v.t_s, lat, lon, alt, u, math.degrees(roll),
                            math.degrees(pitch), math.degrees(yaw), g.pitch_deg, g.yaw_deg,
                            g.yaw_locked, g.reported_rpy_deg(math.degrees(roll),
                                                             math.degrees(pitch), f.yaw_deg)
                            if g.servo is not None else None)

    def _gps_raw(self, e: float, n: float, u: float) -> None:
        """GPS_RAW_INT: the receiver's own fix, which a GPS glitch moves (the estimate
        that flies the vehicle rejects it, as an EKF does)."""
        v, f = self.v, self.v.cfg.faults
        if f.gps_glitch_at_s is not None and \
                f.gps_glitch_at_s <= v.t_s < f.gps_glitch_at_s + f.gps_glitch_for_s:
            e += f.gps_glitch_m
            if not v._glitch_told:
                v._glitch_told = True
                v.statustext(None, M.MAV_SEVERITY_WARNING, "GPS glitch detected")
        lat, lon, alt = v.home.to_lla(e, n, u)
        vel = v.frame.vel_enu_m_s
        v.broadcast(M.MAVLink_gps_raw_int_message(
            int(v.t_s * 1e6), f.gps_fix_type, int(lat * 1e7), int(lon * 1e7),
            int(alt * 1000), 80, 120, int(math.hypot(vel[0], vel[1]) * 100), 0, f.gps_satellites,
            int(alt * 1000)))

    def _wind(self) -> None:
        """The wind estimate: the steady wind once airborne, none on the ground (both
        estimators need flight: ArduPilot's EKF wind states, PX4's wind estimator).

        ArduCopter's EKF3 estimates wind only with drag fusion configured
        (``NavEKF3_core::SampleDragData``: EK3_DRAG_BCOEF_X or _Y above 1, or
        EK3_DRAG_MCOEF above 0.001; all 0 by default) and otherwise sends WIND with a
        zero vector, as the real ArduCopter SITL did holding in 9 m/s
        (tests/golden/transcripts/ardupilot_wind.json). Its direction is
        ``degrees(atan2f(-wind.y, -wind.x))``, where the wind blows from, in -180..180
        (not wrapped: a zero vector reads -180)."""
        v = self.v
        e, n = v.frame.wind_en_m_s if not v.frame.landed else (0.0, 0.0)
        if v.px4:  # WIND_COV: the air's velocity, north and east
            v.broadcast(M.MAVLink_wind_cov_message(int(v.t_s * 1e6), n, e, 0.0, 0.5, 0.5,
                                                   0.0, 0.0, 0.0))
            return
        if not _drag_fusion(v.params):
            e, n = 0.0, 0.0
        v.broadcast(M.MAVLink_wind_message(math.degrees(math.atan2(-e, -n)),
                                           math.hypot(e, n), 0.0))

    def slow(self, due) -> None:
        """The system, battery, landed, home, mission and gimbal-manager messages among
        ``due`` (ids)."""
        v = self.v
        volt = int(1000 * (13.0 + 3.8 * v.battery / 100.0))
        if M.MAVLINK_MSG_ID_SYS_STATUS in due:
            v.broadcast(M.MAVLink_sys_status_message(
                SENSORS, SENSORS, SENSORS, 200, volt, 1500 if v.armed else 100,
                int(v.battery), 0, 0, 0, 0, 0, 0))
        if M.MAVLINK_MSG_ID_BATTERY_STATUS in due:
            v.broadcast(M.MAVLink_battery_status_message(
                0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500,
                [volt // CELLS] * CELLS + [UNUSED_CELL_MV] * 6, 1500, -1, -1, int(v.battery)))
        if M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE in due:
            v.broadcast(M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                             v.landed_state()))
        if M.MAVLINK_MSG_ID_HOME_POSITION in due:
            v.broadcast(self.home_position())
        if M.MAVLINK_MSG_ID_MISSION_CURRENT in due:
            v.send_mission_current()
        if M.MAVLINK_MSG_ID_WIND in due or M.MAVLINK_MSG_ID_WIND_COV in due:
            self._wind()
        if M.MAVLINK_MSG_ID_GIMBAL_MANAGER_STATUS in due:  # PX4: who controls the gimbal
            v.broadcast(M.MAVLink_gimbal_manager_status_message(
                int(v.t_s * 1000), v.gimbal.device_flags(), GIMBAL_DEVICE_ID, 0, 0, 0, 0))


def _drag_fusion(params) -> bool:
    """Whether ArduCopter's EKF3 fuses drag (and so estimates the wind)."""
    def get(name):
        try:
            return float(params.get(name, 0.0))
        except (TypeError, ValueError):
            return 0.0
    return get("EK3_DRAG_BCOEF_X") > 1.0 or get("EK3_DRAG_BCOEF_Y") > 1.0 or \
        get("EK3_DRAG_MCOEF") > 0.001
