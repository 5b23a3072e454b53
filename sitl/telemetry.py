"""What the vehicle streams: heartbeats (autopilot, camera, gimbal), position, attitude,
gimbal attitude, GPS, system and battery state, landed state, home, mission current.

Paced by the wall clock (as a real autopilot's streams are), never by simulated steps:
what is sent reads the state of the last step and draws nothing, so the stream rate
cannot change the flight.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import personality as P
from sitl.payload import GIMBAL_DEVICE_ID, component_heartbeats

HEARTBEAT_S, FAST_S, SLOW_S = 1.0, 0.1, 1.0
# Every sensor present, enabled and healthy, and the pre-arm checks passed.
SENSORS = 0x3FFFFF | M.MAV_SYS_STATUS_PREARM_CHECK
CELLS = 4
UNUSED_CELL_MV = 65535


class Telemetry:
    """The streams of one vehicle (``v``: the SimVehicle)."""

    def __init__(self, vehicle):
        self.v = vehicle
        self._last = {"hb": -1.0, "fast": -1.0, "slow": -1.0}
        self._state = None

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
        if self._due("fast", wall_s, FAST_S):
            self.fast()
        if self._due("slow", wall_s, SLOW_S):
            self.slow()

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

    def fast(self) -> None:
        v, f = self.v, self.v.frame
        e, n, u = f.estimate_enu_m()
        lat, lon, alt = v.home.to_lla(e, n, u)
        tb = int(v.t_s * 1000)
        vel = f.vel_enu_m_s
        v.broadcast(M.MAVLink_global_position_int_message(
            tb, int(lat * 1e7), int(lon * 1e7), int(alt * 1000), int(u * 1000),
            int(vel[1] * 100), int(vel[0] * 100), int(-vel[2] * 100),
            int((f.yaw_deg % 360.0) * 100)))
        roll, pitch, yaw = self.attitude_rad()
        v.broadcast(M.MAVLink_attitude_message(tb, roll, pitch, yaw, 0, 0, 0))
        q = v.quaternion(math.degrees(roll), math.degrees(pitch), math.degrees(yaw))
        v.broadcast(M.MAVLink_attitude_quaternion_message(tb, *q, 0, 0, 0, [0, 0, 0, 0]))
        g = v.gimbal
        gq = v.quaternion(0.0, g.pitch_deg, g.yaw_deg)
        v.broadcast(M.MAVLink_gimbal_device_attitude_status_message(
            0, 0, tb, g.device_flags(), gq, 0, 0, 0, 0, 0, 0, 1))
        self._gps_raw(e, n, u)
        if v.onboard is not None:
            v.onboard.state(v.t_s, v._utc0 + v.t_s, lat, lon, alt, u, math.degrees(roll),
                            math.degrees(pitch), math.degrees(yaw), g.pitch_deg, g.yaw_deg,
                            g.yaw_locked)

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

    def slow(self) -> None:
        v = self.v
        volt = int(1000 * (13.0 + 3.8 * v.battery / 100.0))
        v.broadcast(M.MAVLink_sys_status_message(
            SENSORS, SENSORS, SENSORS, 200, volt, 1500 if v.armed else 100, int(v.battery),
            0, 0, 0, 0, 0, 0))
        v.broadcast(M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 2500,
            [volt // CELLS] * CELLS + [UNUSED_CELL_MV] * 6, 1500, -1, -1, int(v.battery)))
        v.broadcast(M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                         v.landed_state()))
        v.broadcast(self.home_position())
        v.send_mission_current()
        if v.px4:  # PX4's gimbal manager reports who controls the gimbal
            v.broadcast(M.MAVLink_gimbal_manager_status_message(
                int(v.t_s * 1000), v.gimbal.device_flags(), GIMBAL_DEVICE_ID, 0, 0, 0, 0))
