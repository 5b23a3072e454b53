"""Servo mounts without feedback, as the autopilots run them, for the built-in vehicle:
ArduPilot's ``AP_Mount_Servo`` (MNT1_TYPE 1) and PX4's AUX gimbal output (MNT_MODE_OUT 0,
``src/modules/gimbal``: body-frame output angles, the vehicle's attitude taken out only on
the axes MNT_DO_STAB stabilises, default none; reported as the gimbal's attitude and
copied, with the heading, into ``camera_capture.q``).

ArduPilot:

``update_angle_outputs`` turns the earth-frame target (roll 0, the commanded pitch, yaw
from the nose) into body-frame servo angles by subtracting the vehicle's roll and pitch;
each is clamped to its limits (``MNT1_PITCH_MIN/MAX``, ``MNT1_ROLL_MIN/MAX``), an axis
without a servo (``SERVOn_FUNCTION`` 8 roll, 6 pan) does not move at all, and
``get_attitude_quaternion`` reports the clamped angles (GIMBAL_DEVICE_ATTITUDE_STATUS, MNT
in the DataFlash log). That is what the real ArduCopter SITL (master 2598e9d4) reported
and logged in wind (tests/golden/transcripts/ardupilot_wind.json); the AP_Mount_Servo.cpp
read at ArduPilot 01ae266b reports ``_angle_bf_output_rad`` with no clamp, so where the
clamp happens in 2598e9d4 was not found. The camera looks along the
vehicle's body x turned by the servos that exist: pan, roll, then tilt (outer first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

SERVO_FUNCTION_PAN, SERVO_FUNCTION_ROLL = 6, 8


def _qmul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def _axis_q(axis: int, angle_deg: float):
    h = math.radians(angle_deg) / 2
    q = [math.cos(h), 0.0, 0.0, 0.0]
    q[1 + axis] = math.sin(h)
    return tuple(q)


def _euler_q(roll_deg: float, pitch_deg: float, yaw_deg: float):
    """NED quaternion of Z-Y-X Euler angles: yaw, then pitch, then roll."""
    return _qmul(_qmul(_axis_q(2, yaw_deg), _axis_q(1, pitch_deg)), _axis_q(0, roll_deg))


def _body_x(q) -> tuple[float, float, float]:
    """Where the quaternion turns the body's x axis (NED)."""
    w, x, y, z = q
    return 1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)


@dataclass(frozen=True)
class ServoMount:
    pitch_min_deg: float = -90.0
    pitch_max_deg: float = 10.0
    roll_servo: bool = False
    pan_servo: bool = False
    roll_min_deg: float = -30.0
    roll_max_deg: float = 30.0
    stabilise: bool = True  # the lean is taken out of the servo angles

    @classmethod
    def from_px4_params(cls, params: dict) -> "ServoMount | None":
        """PX4's AUX output (None for a MAVLink gimbal, MNT_MODE_OUT 1 or 2)."""
        if int(params.get("MNT_MODE_OUT", 0)) != 0:
            return None
        half_roll = params.get("MNT_RANGE_ROLL", 90.0) / 2.0
        return cls(params.get("MNT_MIN_PITCH", -90.0), params.get("MNT_MAX_PITCH", 45.0),
                   True, True, -half_roll, half_roll,
                   int(params.get("MNT_DO_STAB", 0)) == 1)

    @classmethod
    def from_params(cls, params: dict) -> "ServoMount | None":
        """The mount of an ArduPilot vehicle booted with ``params`` (None unless type 1)."""
        if int(params.get("MNT1_TYPE", 0)) != 1:
            return None
        functions = {int(v) for k, v in params.items()
                     if k.startswith("SERVO") and k.endswith("_FUNCTION")}
        return cls(params.get("MNT1_PITCH_MIN", -90.0), params.get("MNT1_PITCH_MAX", 10.0),
                   SERVO_FUNCTION_ROLL in functions, SERVO_FUNCTION_PAN in functions,
                   params.get("MNT1_ROLL_MIN", -30.0), params.get("MNT1_ROLL_MAX", 30.0))

    def demand_deg(self, target_pitch_deg: float, yaw_body_deg: float,
                   vehicle_roll_deg: float, vehicle_pitch_deg: float
                   ) -> tuple[float, float, float]:
        """The body-frame (roll, tilt, pan) the autopilot reports. PX4's AUX output: the
        setpoint (unstabilised: MNT_DO_STAB 0) before its range clamp (OutputRC clamps
        only the normalised controls). AP_Mount_Servo (and its MNT log): target - lean,
        with roll and tilt as the servos take them, clamped to their limits and 0 without
        a roll servo. The real ArduCopter SITL (2598e9d4,
        tests/golden/transcripts/ardupilot_wind.json and its DataFlash MNT) reported tilt
        -90, not -114, leaning back 24 deg with the target at -90, and roll 0 rolled 24 deg
        without a roll servo; the pan is the demand (not observed)."""
        if not self.stabilise:
            return 0.0, target_pitch_deg, yaw_body_deg
        roll, tilt, _ = self.servo_deg((-vehicle_roll_deg, target_pitch_deg - vehicle_pitch_deg,
                                        yaw_body_deg))
        return roll, tilt, yaw_body_deg

    def servo_deg(self, demand) -> tuple[float, float, float]:
        """The angles the servos reach: clamped, zero where no servo has the axis."""
        roll, tilt, pan = demand
        roll = min(max(roll, self.roll_min_deg), self.roll_max_deg) if self.roll_servo else 0.0
        tilt = min(max(tilt, self.pitch_min_deg), self.pitch_max_deg)
        return roll, tilt, (pan if self.pan_servo else 0.0)

    def camera_deg(self, demand, vehicle_rpy_deg) -> tuple[float, float, float]:
        """(azimuth, elevation, 0) of the camera: the vehicle turned by the servos."""
        roll, tilt, pan = self.servo_deg(demand)
        q = _qmul(_qmul(_qmul(_euler_q(*vehicle_rpy_deg), _axis_q(2, pan)), _axis_q(0, roll)),
                  _axis_q(1, tilt))
        n, e, d = _body_x(q)
        el = math.degrees(math.asin(max(-1.0, min(1.0, -d))))
        if math.hypot(n, e) < 1e-6:  # straight down: the heading is the image's top
            return (vehicle_rpy_deg[2] + pan) % 360.0, el, 0.0
        return math.degrees(math.atan2(e, n)) % 360.0, el, 0.0
