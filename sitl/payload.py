"""The payload: a gimbal (pitch rate-limited, yaw follow or lock) and a camera.

Both are MAVLink components of their own, as MAVSDK expects them: the camera
(``MAV_COMP_ID_CAMERA``, ``MAV_TYPE_CAMERA``) heartbeats and answers a request for
CAMERA_INFORMATION, so MAVSDK's ``has_camera`` is true; the gimbal device
(``MAV_COMP_ID_GIMBAL``, ``MAV_TYPE_GIMBAL``) heartbeats and answers
GIMBAL_DEVICE_INFORMATION, so ``has_gimbal`` is true; the autopilot is the gimbal
manager (GIMBAL_MANAGER_INFORMATION). A photo is reported as the autopilot reports it:
PX4 sends CAMERA_IMAGE_CAPTURED carrying the *camera* attitude, ArduPilot sends
CAMERA_FEEDBACK carrying the *vehicle* attitude
(``AP_Camera_Backend::prep_mavlink_msg_camera_feedback`` reads the AHRS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as M

PITCH_MIN_DEG, PITCH_MAX_DEG = -90.0, 30.0
CAMERA_COMPID, GIMBAL_COMPID = M.MAV_COMP_ID_CAMERA, M.MAV_COMP_ID_GIMBAL
GIMBAL_DEVICE_ID = GIMBAL_COMPID  # the MAVLink gimbal device is its component id
PX4_CAMERA_ID = 1  # PX4's camera trigger reports camera_id 1
VENDOR, MODEL = b"fly-plan", b"sitl camera"


def _name(text: bytes, n: int = 32) -> list[int]:
    return list(text[:n].ljust(n, b"\0"))


class Gimbal:
    """Gimbal state: pitch stabilised in the earth frame; yaw relative to the vehicle
    unless locked (then earth frame)."""

    def __init__(self, pitch_rate_deg_s: float):
        self.rate_deg_s = pitch_rate_deg_s
        self.pitch_deg = 0.0
        self.yaw_deg = 0.0
        self.yaw_locked = False
        self.pitch_target_deg = 0.0
        self.yaw_target_deg = 0.0
        self.servo = None  # sitl.mount.ServoMount: ArduPilot's MNT1_TYPE 1 (no feedback)

    def point(self, pitch_deg: float | None, yaw_deg: float | None, yaw_locked: bool) -> None:
        """New targets; a NaN/None angle keeps its current target (MAVLink "not used")."""
        if pitch_deg is not None and pitch_deg == pitch_deg:
            self.pitch_target_deg = max(PITCH_MIN_DEG, min(PITCH_MAX_DEG, float(pitch_deg)))
        if yaw_deg is not None and yaw_deg == yaw_deg:
            self.yaw_target_deg = float(yaw_deg)
        self.yaw_locked = yaw_locked

    def step(self, dt_s: float) -> None:
        step = self.rate_deg_s * dt_s
        d = self.pitch_target_deg - self.pitch_deg
        self.pitch_deg += max(-step, min(step, d))
        if not self.yaw_locked and abs(self.yaw_target_deg) <= 1e-9:
            self.yaw_deg = 0.0
            return
        dy = (self.yaw_target_deg - self.yaw_deg + 180.0) % 360.0 - 180.0
        self.yaw_deg = (self.yaw_deg + max(-step, min(step, dy))) % 360.0

    def camera_attitude_deg(self, vehicle_yaw_deg: float, vehicle_roll_deg: float = 0.0,
                            vehicle_pitch_deg: float = 0.0) -> tuple[float, float, float]:
        """(azimuth, elevation, roll) of the camera: a gimbal holds its pitch in the earth
        frame; a servo mount turns the leaning vehicle's camera by its clamped servos."""
        if self.servo is not None:
            return self.servo.camera_deg(self.reported_rpy_deg(vehicle_roll_deg,
                                                               vehicle_pitch_deg,
                                                               vehicle_yaw_deg),
                                         (vehicle_roll_deg, vehicle_pitch_deg, vehicle_yaw_deg))
        yaw = self.yaw_deg if self.yaw_locked else vehicle_yaw_deg + self.yaw_deg
        return yaw % 360.0, self.pitch_deg, 0.0

    def reported_rpy_deg(self, vehicle_roll_deg: float = 0.0, vehicle_pitch_deg: float = 0.0,
                         vehicle_yaw_deg: float = 0.0) -> tuple[float, float, float]:
        """The (roll, pitch, yaw) the mount reports: a gimbal its earth-frame attitude, a
        servo mount its body-frame demand (AP_Mount_Servo::get_attitude_quaternion, PX4's
        AUX output angles)."""
        if self.servo is not None:
            yaw_body = (self.yaw_deg - vehicle_yaw_deg + 180.0) % 360.0 - 180.0 \
                if self.yaw_locked else self.yaw_deg
            return self.servo.demand_deg(self.pitch_deg, yaw_body, vehicle_roll_deg,
                                         vehicle_pitch_deg)
        return 0.0, self.pitch_deg, self.yaw_deg

    def device_flags(self) -> int:
        return (M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                | (M.GIMBAL_DEVICE_FLAGS_YAW_LOCK if self.yaw_locked else 0))

    def manager_information(self, t_boot_ms: int):
        caps = (M.GIMBAL_MANAGER_CAP_FLAGS_HAS_PITCH_AXIS | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_AXIS
                | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_FOLLOW
                | M.GIMBAL_MANAGER_CAP_FLAGS_HAS_YAW_LOCK)
        return M.MAVLink_gimbal_manager_information_message(
            t_boot_ms, caps, GIMBAL_DEVICE_ID, 0.0, 0.0, _rad(PITCH_MIN_DEG),
            _rad(PITCH_MAX_DEG), -3.14159, 3.14159)

    def device_information(self, t_boot_ms: int):
        caps = (M.GIMBAL_DEVICE_CAP_FLAGS_HAS_PITCH_AXIS | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_AXIS
                | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_FOLLOW
                | M.GIMBAL_DEVICE_CAP_FLAGS_HAS_YAW_LOCK)
        return M.MAVLink_gimbal_device_information_message(
            t_boot_ms, VENDOR, b"sitl gimbal", b"", 0, 0, 0, caps, 0, 0.0, 0.0,
            _rad(PITCH_MIN_DEG), _rad(PITCH_MAX_DEG), -3.14159, 3.14159)


def _rad(deg: float) -> float:
    return deg * 3.141592653589793 / 180.0


@dataclass
class Shot:
    """What the vehicle knew at the shutter instant (positions: reported, with GPS error)."""

    index: int
    t_boot_s: float
    t_utc_us: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    camera_deg: tuple[float, float, float]    # azimuth, elevation, roll
    vehicle_deg: tuple[float, float, float]   # roll, pitch, yaw


class Camera:
    """The camera component: image counter and the messages that describe it."""

    def __init__(self):
        self.image_index = 0

    def next_index(self) -> int:
        idx = self.image_index
        self.image_index += 1
        return idx

    @staticmethod
    def information(t_boot_ms: int):
        return M.MAVLink_camera_information_message(
            t_boot_ms, _name(VENDOR), _name(MODEL), 0, float("nan"), float("nan"),
            float("nan"), 0, 0, 0, M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE, 0, b"",
            GIMBAL_DEVICE_ID)

    @staticmethod
    def image_captured(shot: Shot, q: list[float]):
        """PX4: CAMERA_IMAGE_CAPTURED with the camera attitude."""
        return M.MAVLink_camera_image_captured_message(
            int(shot.t_boot_s * 1000), shot.t_utc_us, PX4_CAMERA_ID, int(shot.lat_deg * 1e7),
            int(shot.lon_deg * 1e7), int(shot.alt_amsl_m * 1000), int(shot.alt_rel_m * 1000),
            q, shot.index, 1, f"sitl_{shot.index:04d}.jpg".encode())

    @staticmethod
    def feedback(shot: Shot):
        """ArduPilot: CAMERA_FEEDBACK with the vehicle attitude, image numbers from 1."""
        roll, pitch, yaw = shot.vehicle_deg
        return M.MAVLink_camera_feedback_message(
            shot.t_utc_us, 0, 0, shot.index + 1, int(shot.lat_deg * 1e7),
            int(shot.lon_deg * 1e7), shot.alt_amsl_m, shot.alt_rel_m, roll, pitch,
            yaw % 360.0, 0.0, M.CAMERA_FEEDBACK_PHOTO, shot.index + 1)


def component_heartbeats() -> list[tuple[int, object]]:
    """(compid, HEARTBEAT) of the camera and the gimbal device."""
    return [(CAMERA_COMPID, M.MAVLink_heartbeat_message(
                M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3)),
            (GIMBAL_COMPID, M.MAVLink_heartbeat_message(
                M.MAV_TYPE_GIMBAL, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE, 3))]


def report_shot(v, shot: Shot, demand_deg, camera_deg) -> None:
    """Send a photo as the vehicle's autopilot reports it. ``demand_deg``: the mount's
    reported (roll, pitch, yaw) angles; ``camera_deg``: the camera's (azimuth, elevation,
    roll).

    PX4 with a MAVLink gimbal: CAMERA_IMAGE_CAPTURED with the camera's attitude; on an AUX
    mount with the output angles and the heading (camera_feedback), after an ATTITUDE of
    the shutter. ArduPilot: the mount's attitude (what it logs as the MNT beside CAM), then
    CAMERA_FEEDBACK with the vehicle's. Our telemetry runs at a wall-clock rate, so at a
    high speed-up the last streamed sample could be seconds of simulated time old when the
    shutter fires: the attitudes go first."""
    az, el, roll = camera_deg
    g, yaw_v = v.gimbal, v.frame.yaw_deg
    t_ms = int(v.t_s * 1000)
    if v.px4 and g.servo is not None:
        v_roll, v_pitch, _ = shot.vehicle_deg
        v.broadcast(M.MAVLink_attitude_message(
            t_ms, math.radians(v_roll), math.radians(v_pitch),
            math.radians((yaw_v + 180.0) % 360.0 - 180.0), 0, 0, 0))
        q = v.quaternion(demand_deg[0], demand_deg[1], yaw_v + demand_deg[2])
        v.broadcast(Camera.image_captured(shot, q))
    elif v.px4:
        v.broadcast(Camera.image_captured(shot, v.quaternion(roll, el, az)))
    else:
        yaw = az if g.yaw_locked else (az - yaw_v + 180.0) % 360.0 - 180.0
        q = v.quaternion(*demand_deg) if g.servo is not None else v.quaternion(0.0, el, yaw)
        v.broadcast(M.MAVLink_gimbal_device_attitude_status_message(
            0, 0, t_ms, g.device_flags(), q, 0, 0, 0, 0, 0, 0, 1))
        v.broadcast(Camera.feedback(shot))
