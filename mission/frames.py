"""All frame and datum conversions of fly-plan, in one place.

The local frame ("ENU") is the site's projected CRS (the DEM's own, or the UTM zone of a
geographic DEM or of a synthetic site) translated so that its origin is the ROI's
centroid: x east, y north along the projection's grid, metres; z is the DEM's vertical
datum, taken to be orthometric height ("AMSL"). Grid north and true north differ by the
meridian convergence (a fraction of a degree inside a UTM zone);
:meth:`LocalFrame.grid2true_azimuth_deg` converts azimuths at the MAVLink boundary.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from functools import cached_property

import numpy as np

GPS_EPOCH = datetime(1980, 1, 6, tzinfo=timezone.utc)
GPS_UTC_LEAP_S = 18  # GPS time runs ahead of UTC by this since 2017


@dataclass(frozen=True)
class LocalFrame:
    """A projected CRS (WKT) with a local origin (``origin_e_m``, ``origin_n_m``) in it."""

    crs_wkt: str
    origin_e_m: float
    origin_n_m: float

    @cached_property
    def _to_proj(self):
        from pyproj import CRS, Transformer
        return Transformer.from_crs(CRS.from_epsg(4326), CRS.from_wkt(self.crs_wkt),
                                    always_xy=True)

    @cached_property
    def _to_geo(self):
        from pyproj import CRS, Transformer
        return Transformer.from_crs(CRS.from_wkt(self.crs_wkt), CRS.from_epsg(4326),
                                    always_xy=True)

    @property
    def origin_lonlat_deg(self) -> tuple[float, float]:
        lon, lat = self._to_geo.transform(self.origin_e_m, self.origin_n_m)
        return float(lon), float(lat)

    def lonlat2enu(self, lon_deg, lat_deg) -> tuple[np.ndarray, np.ndarray]:
        """WGS84 lon/lat (degrees, any shape) -> local east, north (metres)."""
        e, n = self._to_proj.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.asarray(e) - self.origin_e_m, np.asarray(n) - self.origin_n_m

    def enu2lonlat(self, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
        """Local east, north (metres) -> WGS84 lon/lat (degrees)."""
        lon, lat = self._to_geo.transform(np.asarray(east_m, float) + self.origin_e_m,
                                          np.asarray(north_m, float) + self.origin_n_m)
        return np.asarray(lon), np.asarray(lat)

    def meridian_convergence_deg(self, east_m=0.0, north_m=0.0) -> np.ndarray:
        """Angle from true north to grid north, degrees (pyproj's convention)."""
        from pyproj import CRS, Proj
        lon, lat = self.enu2lonlat(east_m, north_m)
        factors = Proj(CRS.from_wkt(self.crs_wkt)).get_factors(lon, lat)
        return np.asarray(factors.meridian_convergence)

    def grid2true_azimuth_deg(self, azimuth_grid_deg, east_m=0.0, north_m=0.0) -> np.ndarray:
        """Azimuth from grid north (local frame) -> from true north (compass, MAVLink)."""
        conv = self.meridian_convergence_deg(east_m, north_m)
        return (np.asarray(azimuth_grid_deg, float) + conv) % 360.0

    def true2grid_azimuth_deg(self, azimuth_true_deg, east_m=0.0, north_m=0.0) -> np.ndarray:
        conv = self.meridian_convergence_deg(east_m, north_m)
        return (np.asarray(azimuth_true_deg, float) - conv) % 360.0


def utm_crs_wkt(lon_deg: float, lat_deg: float) -> str:
    """WKT of the WGS84 UTM zone containing lon/lat."""
    from pyproj import CRS
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    return CRS.from_epsg((32600 if lat_deg >= 0 else 32700) + zone).to_wkt()


def alt_rel_m(alt_amsl_m, home_alt_amsl_m: float):
    """Altitude above home from altitude above mean sea level."""
    return np.asarray(alt_amsl_m, float) - home_alt_amsl_m


def alt_amsl_m(alt_rel_m_, home_alt_amsl_m: float):
    """Altitude above mean sea level from altitude above home."""
    return np.asarray(alt_rel_m_, float) + home_alt_amsl_m


def _aeqd(ref_lon_deg: float, ref_lat_deg: float):
    """The azimuthal equidistant CRS centred on a reference point."""
    from pyproj import CRS
    return CRS.from_proj4(f"+proj=aeqd +lat_0={ref_lat_deg} +lon_0={ref_lon_deg} "
                          f"+datum=WGS84 +units=m")


def local_offset_to_lonlat_deg(ref_lon_deg: float, ref_lat_deg: float, east_m, north_m
                               ) -> tuple[np.ndarray, np.ndarray]:
    """WGS84 lon/lat of east/north offsets (metres) from a reference point.

    The azimuthal equidistant projection centred on the reference: the map projection PX4
    uses for ``vehicle_local_position`` (x north, y east of ``ref_lat``/``ref_lon``), exact
    in distance and bearing from the reference, unlike a flat earth of radius 6378137.
    """
    from pyproj import CRS, Transformer
    to_geo = Transformer.from_crs(_aeqd(ref_lon_deg, ref_lat_deg), CRS.from_epsg(4326),
                                  always_xy=True)
    lon, lat = to_geo.transform(np.asarray(east_m, float), np.asarray(north_m, float))
    return np.asarray(lon), np.asarray(lat)


def lonlat_to_local_offset_m(ref_lon_deg: float, ref_lat_deg: float, lon_deg, lat_deg
                             ) -> tuple[np.ndarray, np.ndarray]:
    """East, north offsets (metres) of WGS84 lon/lat from a reference point: the inverse of
    :func:`local_offset_to_lonlat_deg` (the same azimuthal equidistant projection)."""
    from pyproj import CRS, Transformer
    to_local = Transformer.from_crs(CRS.from_epsg(4326), _aeqd(ref_lon_deg, ref_lat_deg),
                                    always_xy=True)
    east, north = to_local.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
    return np.asarray(east), np.asarray(north)


def horizontal_distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float,
                          lon2_deg: float) -> float:
    """Horizontal distance (metres) between two WGS84 points (the projection above)."""
    east, north = lonlat_to_local_offset_m(lon1_deg, lat1_deg, lon2_deg, lat2_deg)
    return math.hypot(float(east), float(north))


def gps_to_unix_s(week: int, ms_of_week: float) -> float:
    """GPS week + milliseconds of week -> UTC seconds since the Unix epoch."""
    return (GPS_EPOCH + timedelta(weeks=int(week), milliseconds=float(ms_of_week))
            ).timestamp() - GPS_UTC_LEAP_S


# --- the camera's direction: vehicle attitude composed with a body-frame mount ------------
def _rot_zyx(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """NED rotation Rz(yaw) Ry(pitch) Rx(roll) (aerospace order: body -> earth)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def camera_direction_deg(vehicle_roll_deg: float, vehicle_pitch_deg: float,
                         vehicle_yaw_deg: float, mount_roll_deg: float = 0.0,
                         mount_tilt_deg: float = -90.0, mount_pan_deg: float = 0.0
                         ) -> tuple[float, float, float]:
    """(azimuth, elevation, roll) in degrees of a camera on a body-frame mount.

    The camera's rotation is the vehicle's (NED, Rz(yaw) Ry(pitch) Rx(roll)) times the
    mount's in the body frame, outer axis first: pan, roll, tilt (a roll servo carries the
    tilt servo; ``AP_Mount_Servo`` takes the vehicle's roll out on the roll servo and its
    pitch on the tilt servo); its optical axis is the rotated body x,
    so with no lean ``d = (cos t, 0, -sin t)`` for a tilt ``t`` (-90: straight down).
    Azimuth is compass (of the optical axis), elevation -90 is nadir; the roll is the
    camera's Euler roll about its axis; looking straight down the azimuth is the direction
    of the image's top."""
    pan, roll, tilt = np.radians([mount_pan_deg, mount_roll_deg, mount_tilt_deg])
    r = _rot_zyx(*np.radians([vehicle_roll_deg, vehicle_pitch_deg, vehicle_yaw_deg])) @ \
        _rot_zyx(0.0, 0.0, pan) @ _rot_zyx(roll, 0.0, 0.0) @ _rot_zyx(0.0, tilt, 0.0)
    d = r[:, 0]  # the optical axis, NED
    el = math.degrees(math.asin(max(-1.0, min(1.0, -d[2]))))
    if math.hypot(d[0], d[1]) < 1e-6:  # straight down: the image's top is the azimuth
        up = -r[:, 2] if d[2] > 0 else r[:, 2]
        return math.degrees(math.atan2(up[1], up[0])) % 360.0, el, 0.0
    # The axis's azimuth, also near nadir where it turns with any lean: the direction is
    # what the re-score's geometry needs (the planner's camera has no roll, so the image's
    # turn about its axis, the Euler roll, is recorded but not scored).
    roll = math.degrees(math.atan2(r[2, 1], r[2, 2]))
    return math.degrees(math.atan2(d[1], d[0])) % 360.0, el, roll


def angle_between_deg(az1_deg: float, el1_deg: float, az2_deg: float, el2_deg: float) -> float:
    """The angle between two view directions (azimuth, elevation), degrees."""
    a1, e1, a2, e2 = np.radians([az1_deg, el1_deg, az2_deg, el2_deg])
    c = math.sin(e1) * math.sin(e2) + math.cos(e1) * math.cos(e2) * math.cos(a1 - a2)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def wind_components_m_s(speed_m_s: float, from_deg: float) -> tuple[float, float]:
    """(east, north) m/s of the air's velocity for a wind blowing from compass ``from_deg``."""
    a = math.radians(from_deg)
    return -speed_m_s * math.sin(a), -speed_m_s * math.cos(a)


def roll_free_deg(azimuth_deg: float, elevation_deg: float, roll_deg: float
                  ) -> tuple[float, float]:
    """The (azimuth, elevation) of the camera without roll (as the planner models every
    camera) nearest, by rotation angle, to one at (azimuth, elevation, roll).

    Near nadir a small lean gives the axis any azimuth and a large Euler roll although
    the image hardly turned; the nearest roll-free camera then keeps the image's
    orientation and moves the axis by about the lean. Solved exactly over the elevation
    (the trace of ``R_true^T Rz(a) Ry(e)`` is a sinusoid in e) and on a 0.25 deg grid,
    then refined, over the azimuth."""
    if abs(roll_deg) < 1e-3:
        return azimuth_deg, elevation_deg
    true = _rot_zyx(*np.radians([roll_deg, elevation_deg, azimuth_deg]))
    best = None
    for lo, hi, n in ((-180.0, 180.0, 1441), (-0.3, 0.3, 61)):
        centre = 0.0 if best is None else best[0]
        d = np.radians(centre + np.linspace(lo, hi, n))
        cz, sz = np.cos(d), np.sin(d)
        # M = true^T Rz(az + d) = true^T Rz(az) Rz(d); its columns 0 and 2 give the trace
        t = true.T @ _rot_zyx(0.0, 0.0, math.radians(azimuth_deg))
        m00 = t[0, 0] * cz + t[0, 1] * sz
        m20 = t[2, 0] * cz + t[2, 1] * sz
        m11 = -t[1, 0] * sz + t[1, 1] * cz
        m02, m22 = t[0, 2], t[2, 2]
        value = np.hypot(m00 + m22, m20 - m02) + m11
        k = int(np.argmax(value))
        e = math.degrees(math.atan2(m20[k] - m02, m00[k] + m22))
        best = (math.degrees(d[k]), e)
    return (azimuth_deg + best[0]) % 360.0, best[1]
