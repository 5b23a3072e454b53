"""Small writers of the files drones bring home, for the log-reader tests.

Each writes the layout as its autopilot or camera defines it, from the format
definitions in the vendors' sources and documents (no real flight data is copied):

- :class:`Ulog`: PX4 ULog v1 (header, formats, subscriptions, data; optionally a data
  message for an id nobody subscribed, which makes pyulog warn);
- :class:`Dataflash`: ArduPilot DataFlash binary, any FMT layout (``DF_LAYOUTS`` holds
  CAM/TRIG/GPS/POS/ATT/MNT as ArduPilot's LogStructure declared them, 3.2 to 4.5+);
- :func:`write_jpeg`: a JPEG with EXIF (+ GPS IFD) written by Pillow and an XMP packet.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

from mission.frames import GPS_EPOCH, GPS_UTC_LEAP_S

GPS_EPOCH_S = GPS_EPOCH.timestamp()


def quaternion_ned(roll_deg: float, pitch_deg: float, yaw_deg: float) -> list[float]:
    """(w, x, y, z) of Z-Y-X Euler angles, degrees."""
    r, p, y = (math.radians(a) / 2 for a in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                              math.cos(y), math.sin(y))
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def quat_mul(a, b) -> list[float]:
    """Hamilton product a * b of (w, x, y, z) quaternions."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return [w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2]


def gps_week_ms(t_unix_s: float) -> tuple[int, int]:
    g = t_unix_s + GPS_UTC_LEAP_S - GPS_EPOCH_S
    week = int(g // (7 * 86400))
    return week, int(round((g - week * 7 * 86400) * 1000))


# --- PX4 ULog -------------------------------------------------------------------------
class Ulog:
    """ULog v1: ``topics`` maps a name to [(type, field)], e.g. ("float[4]", "q")."""

    _T = {"uint64_t": "Q", "int64_t": "q", "uint32_t": "I", "int32_t": "i", "uint16_t": "H",
          "int16_t": "h", "uint8_t": "B", "int8_t": "b", "float": "f", "double": "d",
          "bool": "?"}

    def __init__(self, path: Path, topics: dict[str, list[tuple[str, str]]]):
        self.f = open(path, "wb")
        self.f.write(b"ULog\x01\x12\x35\x01" + struct.pack("<Q", 0))
        self._msg("B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
        self.structs, self.ids = {}, {}
        for k, (name, fields) in enumerate(topics.items()):
            self._msg("F", f"{name}:{''.join(f'{t} {n};' for t, n in fields)}".encode())
            fmt = "<"
            for t, _ in fields:
                base, _, n = t.partition("[")
                fmt += n.rstrip("]") + self._T[base]
            self.structs[name], self.ids[name] = struct.Struct(fmt), k
        for name, k in self.ids.items():
            self._msg("A", struct.pack("<BH", 0, k) + name.encode())

    def _msg(self, kind: str, payload: bytes) -> None:
        self.f.write(struct.pack("<HB", len(payload), ord(kind)) + payload)

    def write(self, name: str, *values) -> None:
        flat = []
        for v in values:
            flat.extend(v if isinstance(v, (list, tuple)) else [v])
        self._msg("D", struct.pack("<H", self.ids[name]) + self.structs[name].pack(*flat))

    def write_unsubscribed(self, msg_id: int = 77) -> None:
        """A data message for an id without subscription (pyulog warns on stdout)."""
        self._msg("D", struct.pack("<H", msg_id) + bytes(8))

    def close(self) -> None:
        self.f.close()


PX4_TOPICS = {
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
                       ("float", "ground_distance"), ("float[4]", "q"), ("uint32_t", "seq"),
                       ("int8_t", "result")],
}


# --- ArduPilot DataFlash ----------------------------------------------------------------
_DF = {"a": "64s", "b": "b", "B": "B", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f",
       "d": "d", "n": "4s", "N": "16s", "Z": "64s", "c": "h", "C": "H", "e": "i", "E": "I",
       "L": "i", "M": "b", "q": "q", "Q": "Q"}
_DF_SCALE = {"c": 100, "C": 100, "e": 100, "E": 100, "L": 1e7}

# (format, columns) as ArduPilot's LogStructure declared them, by vintage.
DF_LAYOUTS = {
    # ArduCopter 3.2 / early 3.3: times in ms; GPS TimeMS is GPS time of week, T boot ms.
    "copter-3.2": {
        "GPS": ("BIHBcLLeeEefI", "Status,TimeMS,Week,NSats,HDop,Lat,Lng,RelAlt,Alt,Spd,GCrs,VZ,T"),
        "ATT": ("IccccCCCC", "TimeMS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        "CAM": ("IHLLeeccC", "GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,Roll,Pitch,Yaw"),
    },
    # 3.3 / 3.4 with TimeUS: POS appears, CAM gains TimeUS.
    "copter-3.4": {
        "GPS": ("QBIHBcLLeeEefB",
                "TimeUS,Status,GMS,GWk,NSats,HDop,Lat,Lng,RAlt,Alt,Spd,GCrs,VZ,U"),
        "POS": ("QLLff", "TimeUS,Lat,Lng,Alt,RelAlt"),
        "ATT": ("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        "CAM": ("QIHLLeeccC", "TimeUS,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,Roll,Pitch,Yaw"),
    },
    # ArduPlane 3.8 / ArduCopter 3.5-3.6: GPSAlt, TRIG, POS with RelHomeAlt.
    "plane-3.8": {
        "GPS": ("QBIHBcLLefffB", "TimeUS,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,U"),
        "POS": ("QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt"),
        "ATT": ("QccccCCCC", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw"),
        "CAM": ("QIHLLeeeccC", "TimeUS,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,Roll,Pitch,Yaw"),
        "TRIG": ("QIHLLeeeccC", "TimeUS,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,Roll,Pitch,Yaw"),
    },
    # 4.1-4.3: instance and image number, R/P/Y; MNT (4.3) with Des* names.
    "copter-4.3": {
        "GPS": ("QBBIHBcLLeffffB",
                "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
        "POS": ("QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt"),
        "ATT": ("QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
        "CAM": ("QBHIHLLeeeccC", "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,R,P,Y"),
        "MNT": ("QBffffffff", "TimeUS,I,DesRoll,Roll,DesPitch,Pitch,DesYawB,YawB,DesYawE,YawE"),
    },
    # 4.5+: float R/P/Y, MNT with D* names and Dist.
    "copter-4.5": {
        "GPS": ("QBBIHBcLLeffffB",
                "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
        "POS": ("QLLfff", "TimeUS,Lat,Lng,Alt,RelHomeAlt,RelOriginAlt"),
        "ATT": ("QccccCCCCB", "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
        "CAM": ("QBHIHLLeeefff", "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,GPSAlt,R,P,Y"),
        "MNT": ("QBfffffffff", "TimeUS,I,DRoll,Roll,DPitch,Pitch,DYawB,YawB,DYawE,YawE,Dist"),
    },
}


class Dataflash:
    """A DataFlash .bin with the given {name: (format, columns)}; values by column name."""

    def __init__(self, path: Path, formats: dict[str, tuple[str, str]]):
        self.f = open(path, "wb")
        self.fmts = {}
        self.f.write(b"\xa3\x95\x80" + struct.pack("<BB4s16s64s", 128, 89, b"FMT", b"BBnNZ",
                                                   b"Type,Length,Name,Format,Columns"))
        for k, (name, (fmt, cols)) in enumerate(formats.items()):
            st = struct.Struct("<" + "".join(_DF[c] for c in fmt))
            self.fmts[name] = (129 + k, fmt, cols.split(","), st)
            self.f.write(b"\xa3\x95\x80" + struct.pack(
                "<BB4s16s64s", 129 + k, 3 + st.size, name.encode(), fmt.encode(), cols.encode()))

    def write(self, name: str, **values) -> None:
        """One record; columns not given are 0."""
        type_id, fmt, cols, st = self.fmts[name]
        out = []
        for c, col in zip(fmt, cols):
            v = values.get(col, 0)
            if c in _DF_SCALE:
                v = int(round(v * _DF_SCALE[c]))
            out.append(v)
        self.f.write(b"\xa3\x95" + bytes([type_id]) + st.pack(*out))

    def close(self) -> None:
        self.f.close()


# --- photos -----------------------------------------------------------------------------
def _dms(x: float) -> tuple[float, float, float]:
    x = abs(x)
    d = int(x)
    m = int((x - d) * 60)
    return float(d), float(m), round((x - d - m / 60) * 3600, 4)


def write_jpeg(path: Path, lat: float | None = None, lon: float | None = None,
               alt_m: float | None = None, when: str | None = "2024:05:01 10:00:00",
               offset: str | None = None, xmp: str | None = None, make: str = "Test") -> Path:
    """A 64 x 48 JPEG with EXIF (Make, DateTimeOriginal, OffsetTimeOriginal), a GPS IFD
    (lat/lon, GPSAltitude only when ``alt_m`` is given) and ``xmp`` as an XMP packet."""
    from PIL import ExifTags, Image
    im = Image.new("RGB", (64, 48), (90, 120, 60))
    exif = Image.Exif()
    exif[ExifTags.Base.Make] = make
    sub = exif.get_ifd(ExifTags.IFD.Exif)
    if when:
        sub[ExifTags.Base.DateTimeOriginal] = when
    if offset:
        sub[ExifTags.Base.OffsetTimeOriginal] = offset
    if lat is not None:
        gps = exif.get_ifd(ExifTags.IFD.GPSInfo)
        gps[ExifTags.GPS.GPSLatitudeRef] = "N" if lat >= 0 else "S"
        gps[ExifTags.GPS.GPSLatitude] = _dms(lat)
        gps[ExifTags.GPS.GPSLongitudeRef] = "E" if lon >= 0 else "W"
        gps[ExifTags.GPS.GPSLongitude] = _dms(lon)
        if alt_m is not None:
            gps[ExifTags.GPS.GPSAltitudeRef] = 0
            gps[ExifTags.GPS.GPSAltitude] = float(alt_m)
    kw = {"exif": exif}
    if xmp:
        kw["xmp"] = xmp_packet(xmp).encode()
    im.save(path, "JPEG", **kw)
    return Path(path)


def xmp_packet(body: str, namespaces: dict[str, str] | None = None) -> str:
    """An XMP packet whose rdf:Description holds ``body`` (attributes or elements)."""
    ns = {"drone-dji": "http://www.dji.com/drone-dji/1.0/",
          "Camera": "http://pix4d.com/camera/1.0/",
          "drone-parrot": "http://www.parrot.com/drone-parrot/1.0/",
          "drone-skydio": "https://www.skydio.com/drone-skydio/1.0/",
          "DLS": "http://micasense.com/DLS/1.0/", **(namespaces or {})}
    decl = " ".join(f'xmlns:{k}="{v}"' for k, v in ns.items())
    attrs, elems = (body, "") if not body.lstrip().startswith("<") else ("", body)
    return ('<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>'
            '<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF '
            'xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">'
            f'<rdf:Description rdf:about="" {decl} {attrs}>{elems}</rdf:Description>'
            '</rdf:RDF></x:xmpmeta><?xpacket end="w"?>')
