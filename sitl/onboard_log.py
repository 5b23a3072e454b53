"""The built-in vehicle's own flight log, as the real autopilots write one.

PX4 personality: a ULog (``.ulg``) with ``sensor_gps`` (for the UTC clock),
``vehicle_global_position``, ``vehicle_attitude``, ``gimbal_device_attitude_status`` and
one ``camera_capture`` per photo (vehicle attitude in ``q``, as PX4's camera trigger
logs it; the gimbal's attitude is logged at the same instant).
ArduPilot personality: a DataFlash ``.bin`` with GPS (week/ms clock), POS, ATT, MNT
(gimbal pitch and earth-frame yaw) and one CAM per photo.

Both are flushed after every record so that a vehicle that dies keeps its log, and both
read back with the same tools as real logs (pyulog, pymavlink's DFReader).
"""

from __future__ import annotations

import math
import struct
import time
from datetime import datetime, timezone
from pathlib import Path

GPS_EPOCH_S = datetime(1980, 1, 6, tzinfo=timezone.utc).timestamp()
GPS_UTC_LEAP_S = 18


class UlogWriter:
    """A minimal ULog (format version 1) writer: definitions, then data messages."""

    _TYPES = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i",
              "uint16_t": "H", "int16_t": "h", "uint8_t": "B", "int8_t": "b",
              "float": "f", "double": "d", "bool": "?", "char": "c"}

    def __init__(self, path: Path, topics: dict[str, list[tuple[str, str]]],
                 info: dict[str, str], params: dict[str, float] | None = None):
        self.f = open(path, "wb")
        self.f.write(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", int(time.time() * 1e6)))
        self._msg(ord("B"), bytes(16) + struct.pack("<3Q", 0, 0, 0))
        for key, value in info.items():
            k = f"char[{len(value)}] {key}".encode()
            self._msg(ord("I"), bytes([len(k)]) + k + value.encode())
        for name, v in sorted((params or {}).items()):  # the parameters at boot
            whole = float(v).is_integer()
            k = f"{'int32_t' if whole else 'float'} {name}".encode()
            self._msg(ord("P"), bytes([len(k)]) + k +
                      (struct.pack("<i", int(v)) if whole else struct.pack("<f", float(v))))
        self.structs, self.ids = {}, {}
        for msg_id, (name, fields) in enumerate(topics.items()):
            self._msg(ord("F"), f"{name}:{''.join(f'{t} {n};' for t, n in fields)}".encode())
            fmt = "<"
            for t, _ in fields:
                base, _, count = t.partition("[")
                fmt += (count.rstrip("]") if count else "") + self._TYPES[base]
            self.structs[name] = struct.Struct(fmt)
            self.ids[name] = msg_id
        for name, msg_id in self.ids.items():
            self._msg(ord("A"), struct.pack("<BH", 0, msg_id) + name.encode())
        self.f.flush()

    def _msg(self, kind: int, payload: bytes) -> None:
        self.f.write(struct.pack("<HB", len(payload), kind) + payload)

    def write(self, name: str, *values) -> None:
        flat = []
        for v in values:
            flat.extend(v if isinstance(v, (list, tuple)) else [v])
        self._msg(ord("D"), struct.pack("<H", self.ids[name]) + self.structs[name].pack(*flat))
        self.f.flush()

    def close(self) -> None:
        self.f.close()


class DataflashWriter:
    """An ArduPilot DataFlash binary log writer: FMT records, then messages."""

    _SIZE = {"a": "64s", "b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I",
             "f": "f", "d": "d", "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H",
             "e": "i", "E": "I", "L": "i", "M": "b", "q": "q", "Q": "Q"}
    _SCALE = {"c": 100, "C": 100, "e": 100, "E": 100, "L": 1e7}

    def __init__(self, path: Path, formats: dict[str, tuple[str, str]]):
        self.f = open(path, "wb")
        self.fmts = {}
        self._fmt(128, "FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
        for k, (name, (fmt, cols)) in enumerate(formats.items()):
            self._fmt(129 + k, name, fmt, cols)
        self.f.flush()

    def _fmt(self, type_id: int, name: str, fmt: str, cols: str) -> None:
        st = struct.Struct("<" + "".join(self._SIZE[c] for c in fmt))
        self.fmts[name] = (type_id, fmt, st)
        if name == "FMT":
            payload = struct.pack("<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ",
                                  b"Type,Length,Name,Format,Columns")
        else:
            payload = struct.pack("<BB4s16s64s", type_id, 3 + st.size, name.encode(),
                                  fmt.encode(), cols.encode())
        self.f.write(b"\xa3\x95\x80" + payload)

    def write(self, name: str, *values) -> None:
        type_id, fmt, st = self.fmts[name]
        vals = []
        for c, v in zip(fmt, values):
            if c in self._SCALE:
                v = int(round(v * self._SCALE[c]))
            elif c in "nNZa":
                v = v.encode() if isinstance(v, str) else v
            vals.append(v)
        self.f.write(b"\xa3\x95" + bytes([type_id]) + st.pack(*vals))
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def quaternion_ned(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """NED (w, x, y, z) quaternion of Z-Y-X Euler angles in degrees."""
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), \
        math.cos(y), math.sin(y)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def logged_euler_deg(roll_deg: float, pitch_deg: float, yaw_deg: float
                     ) -> tuple[float, float, float]:
    """Z-Y-X Euler angles as a quaternion gives them back (pitch within +-90 deg)."""
    w, x, y, z = quaternion_ned(roll_deg, pitch_deg, yaw_deg)
    sp = max(-1.0, min(1.0, 2 * (w * y - z * x)))
    return (math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))),
            math.degrees(math.asin(sp)),
            math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))))


def _gps_week_ms(t_unix_s: float) -> tuple[int, int]:
    g = t_unix_s + GPS_UTC_LEAP_S - GPS_EPOCH_S
    week = int(g // (7 * 86400))
    return week, int(round((g - week * 7 * 86400) * 1000))


class OnboardLog:
    """The vehicle's log in its autopilot's format (``px4``: ULog, ``ardupilot``: .bin)."""

    def __init__(self, path: Path, autopilot: str, params: dict[str, float] | None = None):
        """``params``: the vehicle's at boot (ULog: its parameter section; DataFlash: the
        PARM records ArduPilot writes when the log starts)."""
        self.px4 = autopilot == "px4"
        self._capture_us = -1
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        if self.px4:
            self.w = UlogWriter(path, {
                "sensor_gps": [("uint64_t", "timestamp"), ("double", "latitude_deg"),
                               ("double", "longitude_deg"), ("double", "altitude_msl_m"),
                               ("uint64_t", "time_utc_usec"), ("uint8_t", "fix_type")],
                "vehicle_global_position": [("uint64_t", "timestamp"), ("double", "lat"),
                                            ("double", "lon"), ("float", "alt")],
                "vehicle_attitude": [("uint64_t", "timestamp"), ("float[4]", "q")],
                "gimbal_device_attitude_status": [("uint64_t", "timestamp"), ("float[4]", "q"),
                                                  ("uint16_t", "device_flags")],
                "camera_capture": [("uint64_t", "timestamp"), ("uint64_t", "timestamp_utc"),
                                   ("double", "lat"), ("double", "lon"), ("float", "alt"),
                                   ("float", "ground_distance"), ("float[4]", "q"),
                                   ("uint32_t", "seq"), ("int8_t", "result")],
            }, {"sys_name": "PX4", "ver_hw": "FLY_PLAN_SITL"}, params)
        else:
            self.w = DataflashWriter(path, {
                "GPS": ("QBBIHBcLLeffffB",
                        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
                "POS": ("QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt"),
                "ATT": ("QccccCCCCB",
                        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
                "MNT": ("QBffffffff", "TimeUS,I,DRoll,Roll,DPitch,Pitch,DYawB,YawB,DYawE,YawE"),
                "CAM": ("QBHIHLLeeeccC",
                        "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,R,P,Y"),
                "PARM": ("QNf", "TimeUS,Name,Value"),
            })
            for name, v in sorted((params or {}).items()):
                self.w.write("PARM", 0, name, float(v))



    def state(self, t_boot_s: float, t_unix_s: float, lat: float, lon: float,
              alt_amsl_m: float, alt_rel_m: float, roll_deg: float, pitch_deg: float,
              yaw_deg: float, gimbal_pitch_deg: float, gimbal_yaw_deg: float,
              gimbal_yaw_earth: bool, mount_demand_deg=None) -> None:
        """One telemetry sample: GPS clock, position, attitude, gimbal (a servo mount:
        ``mount_demand_deg``, its body-frame demand)."""
        us = int(t_boot_s * 1e6)
        yaw = yaw_deg % 360.0
        # A photo taken at this very instant has logged the gimbal already (with the
        # shutter's attitude); a second sample at the same time would make it ambiguous.
        gimbal_logged = us == self._capture_us
        if self.px4:
            self.w.write("sensor_gps", us, lat, lon, alt_amsl_m, int(t_unix_s * 1e6), 3)
            self.w.write("vehicle_global_position", us, lat, lon, alt_amsl_m)
            self.w.write("vehicle_attitude", us, quaternion_ned(roll_deg, pitch_deg, yaw))
            # logged in the earth frame (yaw lock flag), so one series has one meaning
            yaw_e = gimbal_yaw_deg if gimbal_yaw_earth else yaw + gimbal_yaw_deg
            if not gimbal_logged:
                self.w.write("gimbal_device_attitude_status", us,
                             quaternion_ned(0.0, gimbal_pitch_deg, yaw_e % 360.0), 16)
        else:
            week, ms = _gps_week_ms(t_unix_s)
            self.w.write("GPS", us, 0, 3, ms, week, 14, 0.8, lat, lon, alt_amsl_m, 0.0, 0.0,
                         0.0, 0.0, 1)
            self.w.write("POS", us, lat, lon, alt_amsl_m, alt_rel_m, alt_rel_m)
            self.w.write("ATT", us, roll_deg, roll_deg, pitch_deg, pitch_deg, yaw, yaw, 0, 0, 1)
            if mount_demand_deg is not None and not gimbal_logged:
                self.servo_mount(t_boot_s, mount_demand_deg, yaw)
            elif not gimbal_logged:
                self.mount(t_boot_s, gimbal_pitch_deg,
                           gimbal_yaw_deg if not gimbal_yaw_earth else gimbal_yaw_deg - yaw,
                           yaw)

    def mount(self, t_boot_s: float, pitch_deg: float, yaw_body_deg: float,
              vehicle_yaw_deg: float) -> None:
        yaw_e = (vehicle_yaw_deg + yaw_body_deg) % 360.0
        self.w.write("MNT", int(t_boot_s * 1e6), 0, 0.0, 0.0, pitch_deg, pitch_deg,
                     yaw_body_deg, yaw_body_deg, yaw_e, yaw_e)

    def servo_mount(self, t_boot_s: float, demand_deg, vehicle_yaw_deg: float) -> None:
        """A servo mount's MNT: the demanded body-frame angles, as AP_Mount_Backend logs
        them (get_attitude_euler of the quaternion: a tilt past -90 deg comes out as roll
        180, pitch -180 - tilt, yaw + 180)."""
        roll, pitch, yaw_b = logged_euler_deg(*demand_deg)
        yaw_e = (vehicle_yaw_deg + yaw_b) % 360.0
        self.w.write("MNT", int(t_boot_s * 1e6), 0, roll, roll, pitch, pitch, yaw_b, yaw_b,
                     yaw_e, yaw_e)

    def capture(self, t_boot_s: float, t_unix_s: float, image_index: int, lat: float,
                lon: float, alt_amsl_m: float, alt_rel_m: float, vehicle_rpy_deg,
                camera_az_deg: float, camera_el_deg: float, mount_demand_deg=None) -> None:
        """One photo: PX4 the gimbal at the shutter then the capture record; ArduPilot the
        CAM record then the MNT of that instant (AP_Camera logs both, CAM first)."""
        us = int(t_boot_s * 1e6)
        self._capture_us = us
        roll, pitch, yaw = vehicle_rpy_deg
        if self.px4 and mount_demand_deg is not None:
            # AUX output: the output angles are the gimbal's "attitude", and camera_feedback
            # copies them, with the heading, into camera_capture.q; the vehicle's attitude
            # of that instant is the one it read
            d_roll, d_pitch, d_yaw = mount_demand_deg
            q = quaternion_ned(d_roll, d_pitch, (yaw + d_yaw) % 360.0)
            self.w.write("vehicle_attitude", us, quaternion_ned(roll, pitch, yaw))
            self.w.write("gimbal_device_attitude_status", us, q, 16)
            self.w.write("camera_capture", us, int(t_unix_s * 1e6), lat, lon, alt_amsl_m,
                         alt_rel_m, q, image_index, 1)
        elif self.px4:
            self.w.write("gimbal_device_attitude_status", us,
                         quaternion_ned(0.0, camera_el_deg, camera_az_deg), 16)
            self.w.write("camera_capture", us, int(t_unix_s * 1e6), lat, lon, alt_amsl_m,
                         alt_rel_m, quaternion_ned(roll, pitch, yaw), image_index, 1)
        else:  # ArduPilot logs the photo's MNT right after its CAM, at the same time
            week, ms = _gps_week_ms(t_unix_s)
            self.w.write("CAM", us, 0, image_index + 1, ms, week, lat, lon, alt_amsl_m,
                         alt_rel_m, alt_amsl_m, roll, pitch, yaw % 360.0)
            if mount_demand_deg is not None:
                self.servo_mount(t_boot_s, mount_demand_deg, yaw)
            else:
                self.mount(t_boot_s, camera_el_deg, (camera_az_deg - yaw + 180) % 360 - 180,
                           yaw)

    def close(self) -> None:
        self.w.close()
