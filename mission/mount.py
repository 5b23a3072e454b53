"""What a camera mount reports, per autopilot and mount type, and the camera's true direction.

ArduPilot (``libraries/AP_Mount``):

* ``MNT1_TYPE 1`` (Servo) has no feedback. ``AP_Mount_Servo::update_angle_outputs`` turns
  the earth-frame target into body-frame servo angles by subtracting the vehicle's roll and
  pitch (``requires_stabilization``), and ``get_attitude_quaternion`` reports those
  *demanded* body-frame angles, before ``move_servo`` clamps them to ``MNT1_PITCH_MIN/MAX``
  (``MNT1_ROLL_MIN/MAX``, ``MNT1_YAW_MIN/MAX``). That quaternion is what
  GIMBAL_DEVICE_ATTITUDE_STATUS carries and DataFlash ``MNT`` logs, although
  ``get_gimbal_device_flags`` claims roll and pitch lock. A roll or pan axis moves only
  where a servo has that function (``SERVOn_FUNCTION`` 8 mount roll, 6 mount pan; 7 tilt).
  The camera's direction is then the vehicle's attitude (CAMERA_FEEDBACK / ``CAM``, from
  ``AP_Camera_Backend``) composed with the clamped servo angles.
* ``MNT1_TYPE 7`` (BrushlessPWM) is a gimbal that stabilises itself
  (``requires_stabilization`` false): the reported angles are earth-frame pitch and roll.
* Every other type talks to a gimbal with its own attitude feedback: earth-frame pitch.

PX4 (``src/modules/gimbal``, ``src/modules/camera_feedback``):

* ``MNT_MODE_OUT 0`` (AUX: servos on PWM outputs, no feedback). ``OutputBase::
  _calculate_angle_output`` gives body-frame output angles: the setpoint, minus the
  vehicle's attitude only for the axes ``MNT_DO_STAB`` stabilises (default 0: none);
  ``OutputRC`` publishes them as ``gimbal_device_attitude_status`` (with roll, pitch and
  yaw lock flags it does not have) and ``camera_feedback`` copies that into
  ``camera_capture.q`` (composed with the heading only). On a real PX4 SIH in calm air the
  ULog's ``camera_capture`` has roll 0 and the setpoint pitch while the vehicle leans 1-2
  deg. The camera is the vehicle's attitude composed with those output angles.
* ``MNT_MODE_OUT 1/2`` (a MAVLink gimbal): the gimbal's own earth-frame attitude.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mission.frames import angle_between_deg, camera_direction_deg

AP_SERVO, AP_BRUSHLESS_PWM = 1, 7  # MNT1_TYPE
SERVO_MOUNT_PAN, SERVO_MOUNT_TILT, SERVO_MOUNT_ROLL = 6, 7, 8  # SERVOn_FUNCTION
AT_LIMIT_DEG = 0.5  # a demand this far past a limit is clamped: the servo sits at it
TILT_WARN_DEG = 3.0  # a miss this large gets a reason
LEAN_NOTED_DEG = 1.0  # a lean this large is named as a miss's cause


@dataclass(frozen=True)
class MountModel:
    """How a mount's reported angles relate to the camera. ``kind``: "servo" (body-frame
    servo angles, demanded, clamped to the limits), "earth" (a gimbal stabilising pitch
    and roll: its pitch is the camera's elevation)."""

    kind: str = "earth"
    pitch_min_deg: float = -90.0
    pitch_max_deg: float = 90.0
    roll_axis: bool = True
    pan_axis: bool = True
    roll_min_deg: float = -30.0
    roll_max_deg: float = 30.0
    stabilised: bool = True  # the autopilot takes the lean out of the servo angles
    yaw_from_north: bool = False  # the reported pan includes the heading (PX4's capture q)

    @property
    def servo(self) -> bool:
        return self.kind == "servo"


def ardupilot_mount(params: dict) -> MountModel | None:
    """The mount of an ArduPilot vehicle from its parameters (None without MNT1_TYPE)."""
    kind = params.get("MNT1_TYPE")
    if kind is None or not math.isfinite(kind) or int(kind) == 0:
        return None
    if int(kind) != AP_SERVO:
        return MountModel("earth", params.get("MNT1_PITCH_MIN", -90.0),
                          params.get("MNT1_PITCH_MAX", 90.0))
    functions = {int(v) for k, v in params.items()
                 if k.startswith("SERVO") and k.endswith("_FUNCTION") and v is not None}
    return MountModel("servo", params.get("MNT1_PITCH_MIN", -90.0),
                      params.get("MNT1_PITCH_MAX", 90.0),
                      roll_axis=SERVO_MOUNT_ROLL in functions,
                      pan_axis=SERVO_MOUNT_PAN in functions,
                      roll_min_deg=params.get("MNT1_ROLL_MIN", -30.0),
                      roll_max_deg=params.get("MNT1_ROLL_MAX", 30.0))


def px4_mount(params: dict) -> MountModel | None:
    """The mount of a PX4 vehicle from its parameters (None without MNT_MODE_OUT)."""
    out = params.get("MNT_MODE_OUT")
    if out is None or not math.isfinite(out):
        return None
    lo, hi = params.get("MNT_MIN_PITCH", -90.0), params.get("MNT_MAX_PITCH", 90.0)
    if int(out) != 0:
        return MountModel("earth", lo, hi)
    half_roll = params.get("MNT_RANGE_ROLL", 90.0) / 2.0
    return MountModel("servo", lo, hi, roll_axis=True, pan_axis=True,
                      roll_min_deg=-half_roll, roll_max_deg=half_roll,
                      stabilised=int(params.get("MNT_DO_STAB", 0)) == 1,
                      yaw_from_north=True)


@dataclass(frozen=True)
class CameraPose:
    """The camera's true direction and what limited it (servo limit, unstabilised roll)."""

    azimuth_deg: float
    elevation_deg: float
    roll_deg: float
    why: tuple[str, ...] = ()


def servo_angles_deg(roll_deg: float, pitch_deg: float, yaw_deg: float
                     ) -> tuple[float, float, float]:
    """Servo (roll, tilt, pan) of a reported attitude. A demand past -90 deg (the servo
    asked to tilt back beyond nadir) comes back from the quaternion as the other Euler
    triple, (r + 180, 180 - p, y + 180), pitch inside +-90: a servo roll never nears
    180 deg, so that one is turned back (-106 tilt is logged as roll 180, pitch -74)."""
    if abs(roll_deg) <= 90.0:
        return roll_deg, pitch_deg, yaw_deg
    def wrap(a):
        return (a + 180.0) % 360.0 - 180.0
    return wrap(roll_deg + 180.0), wrap(180.0 - pitch_deg), wrap(yaw_deg + 180.0)


def servo_camera(model: MountModel, vehicle_rpy_deg, demand_rpy_deg) -> CameraPose:
    """The camera on a servo mount: the vehicle's (roll, pitch, yaw) composed with the
    demanded body-frame servo (roll, tilt, pan), each clamped or dropped as the servos
    are."""
    v_roll, v_pitch, v_yaw = vehicle_rpy_deg
    d_roll, d_tilt, d_pan = servo_angles_deg(*demand_rpy_deg)
    if model.yaw_from_north:
        d_pan = (d_pan - v_yaw + 180.0) % 360.0 - 180.0
    why = []
    lean = max(abs(v_roll), abs(v_pitch))
    if not model.stabilised and lean > TILT_WARN_DEG:
        why.append(f"mount not stabilised (MNT_DO_STAB 0; airframe lean {lean:.1f} deg)")
    tilt = min(max(d_tilt, model.pitch_min_deg), model.pitch_max_deg)
    if abs(tilt - d_tilt) > AT_LIMIT_DEG:
        why.append(f"tilt servo at its limit ({tilt:.0f} deg; {d_tilt:.1f} demanded)")
    elif model.stabilised and _held_at_limit(model, tilt, v_pitch):
        # the real ArduCopter reports the clamped angle: a stabilising servo sitting at a
        # limit while the airframe leans the way that needs more travel is stopped there
        why.append(f"tilt servo at its limit ({tilt:.0f} deg; airframe pitch "
                   f"{v_pitch:+.1f} deg)")
    roll = min(max(d_roll, model.roll_min_deg), model.roll_max_deg) if model.roll_axis else 0.0
    if model.stabilised and not model.roll_axis and abs(v_roll) > TILT_WARN_DEG:
        why.append(f"roll not stabilised (no roll servo; airframe roll {v_roll:+.1f} deg)")
    pan = d_pan if model.pan_axis else 0.0
    az, el, cam_roll = camera_direction_deg(v_roll, v_pitch, v_yaw, roll, tilt, pan)
    return CameraPose(az, el, cam_roll, tuple(why))


def _held_at_limit(model: MountModel, tilt_deg: float, vehicle_pitch_deg: float) -> bool:
    low = tilt_deg <= model.pitch_min_deg + AT_LIMIT_DEG and vehicle_pitch_deg > LEAN_NOTED_DEG
    high = tilt_deg >= model.pitch_max_deg - AT_LIMIT_DEG and \
        vehicle_pitch_deg < -LEAN_NOTED_DEG
    return low or high


def miss_reasons(pose_why: tuple[str, ...], vehicle_rpy_deg, miss_deg: float) -> list[str]:
    """Why a photo's direction is off the plan: the mount's limits, else the airframe."""
    if miss_deg < TILT_WARN_DEG:
        return []
    if pose_why:
        return list(pose_why)
    lean = max(abs(vehicle_rpy_deg[0]), abs(vehicle_rpy_deg[1]))
    if lean > LEAN_NOTED_DEG:
        return [f"airframe tilt ({lean:.0f} deg)"]
    return ["unexplained (the gimbal or the heading still moving?)"]


__all__ = ["AP_BRUSHLESS_PWM", "AP_SERVO", "CameraPose", "MountModel", "angle_between_deg",
           "ardupilot_mount", "px4_mount", "miss_reasons", "servo_angles_deg", "servo_camera"]
