"""ENU about home <-> latitude/longitude, with pymavlink's own spherical helpers.

The simulator needs nothing of the ground side: positions are offset from home with
``pymavlink.mavextra.gps_offset`` (as MAVProxy does) and turned back by inverting it.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.mavextra import gps_offset
from pymavlink.dialects.v20 import ardupilotmega as M

# Frames whose MISSION_ITEM_INT / COMMAND_INT x/y are degrees * 1e7 (MAVLink's
# MAV_FRAME docs); the others (MISSION, LOCAL_*) carry x/y unscaled.
GLOBAL_FRAMES = frozenset({M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                           M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           M.MAV_FRAME_GLOBAL_TERRAIN_ALT, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
# Frames in which a mission item's x/y is a latitude/longitude (a position the vehicle can
# fly to; LOCAL_* frames are refused by both autopilots: MAV_MISSION_UNSUPPORTED_FRAME).
POSITION_FRAMES_XY = GLOBAL_FRAMES
RELATIVE_FRAMES = frozenset({M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
DEG_E7 = 1e7


def xy_scale(frame: int) -> float:
    """Factor between an item's x/y (degrees) and its int32 x/y on the wire."""
    return DEG_E7 if frame in GLOBAL_FRAMES else 1.0


@dataclass(frozen=True)
class Home:
    """The vehicle's home: the origin of its ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float

    def to_lla(self, east_m: float, north_m: float, up_m: float) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_amsl_m) of an ENU point."""
        lat, lon = gps_offset(self.lat_deg, self.lon_deg, east_m, north_m)
        return lat, lon, self.alt_amsl_m + up_m

    def to_en(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(east_m, north_m) of a latitude/longitude: ``to_lla`` inverted by Newton steps
        on its local Jacobian (exact to well under a millimetre within kilometres)."""
        lat1, lon1 = gps_offset(self.lat_deg, self.lon_deg, 1.0, 0.0)
        lat2, lon2 = gps_offset(self.lat_deg, self.lon_deg, 0.0, 1.0)
        dlon_de, dlat_dn = lon1 - self.lon_deg, lat2 - self.lat_deg
        e = (lon_deg - self.lon_deg) / dlon_de
        n = (lat_deg - self.lat_deg) / dlat_dn
        for _ in range(3):
            lat, lon = gps_offset(self.lat_deg, self.lon_deg, e, n)
            e += (lon_deg - lon) / dlon_de
            n += (lat_deg - lat) / dlat_dn
        return e, n
