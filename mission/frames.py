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

# The flat-earth approximation (MAVLink local frames, PX4's local position reference)
# uses a sphere of the WGS84 semi-major axis.
EARTH_RADIUS_M = 6378137.0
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


def flat_earth_enu_m(lat0_deg, lon0_deg, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
    """East, north (metres) of lat/lon from the reference lat0/lon0, flat-earth (valid
    within a few kilometres; the frame of MAVLink's local positions)."""
    k = EARTH_RADIUS_M * math.pi / 180.0
    north = (np.asarray(lat_deg, float) - lat0_deg) * k
    east = (np.asarray(lon_deg, float) - lon0_deg) * k * math.cos(math.radians(lat0_deg))
    return east, north


def flat_earth_lla(lat0_deg, lon0_deg, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
    """Latitude, longitude (degrees) of east/north metres from lat0/lon0: the inverse of
    :func:`flat_earth_enu_m`."""
    lat = lat0_deg + np.degrees(np.asarray(north_m, float) / EARTH_RADIUS_M)
    lon = lon0_deg + np.degrees(np.asarray(east_m, float)
                                / (EARTH_RADIUS_M * math.cos(math.radians(lat0_deg))))
    return lat, lon


def gps_to_unix_s(week: int, ms_of_week: float) -> float:
    """GPS week + milliseconds of week -> UTC seconds since the Unix epoch."""
    return (GPS_EPOCH + timedelta(weeks=int(week), milliseconds=float(ms_of_week))
            ).timestamp() - GPS_UTC_LEAP_S
