"""Pinhole camera model: frustum, GSD <-> distance, footprint, presets.

The sensor's width (``image_width_px``) lies along the camera's right vector, which is
horizontal for a camera without roll, so on a survey line flown with the vehicle heading
along the line the width spans across track (side overlap) and the height along track
(front overlap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from planner.errors import CameraError


@dataclass(frozen=True)
class Camera:
    """A pinhole camera with square pixels.

    ``sensor_height_mm`` defaults to ``sensor_width_mm * image_height_px / image_width_px``.
    """

    sensor_width_mm: float
    focal_length_mm: float
    image_width_px: int
    image_height_px: int
    sensor_height_mm: float | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        for field in ("sensor_width_mm", "focal_length_mm"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise CameraError(f"camera {field} = {value!r}: must be a number > 0")
        for field in ("image_width_px", "image_height_px"):
            value = getattr(self, field)
            if not (isinstance(value, int) and value > 0):
                raise CameraError(f"camera {field} = {value!r}: must be an integer > 0")
        if self.sensor_height_mm is None:
            object.__setattr__(
                self, "sensor_height_mm",
                self.sensor_width_mm * self.image_height_px / self.image_width_px)
        elif not (math.isfinite(self.sensor_height_mm) and self.sensor_height_mm > 0):
            raise CameraError(
                f"camera sensor_height_mm = {self.sensor_height_mm!r}: must be a number > 0")

    # --- geometry -----------------------------------------------------------------
    @property
    def pixel_pitch_mm(self) -> float:
        """Size of one pixel on the sensor (along the width), mm."""
        return self.sensor_width_mm / self.image_width_px

    @property
    def focal_length_px(self) -> float:
        return self.focal_length_mm / self.pixel_pitch_mm

    @property
    def half_fov_width_rad(self) -> float:
        """Half the horizontal (width) field of view."""
        return math.atan(0.5 * self.sensor_width_mm / self.focal_length_mm)

    @property
    def half_fov_height_rad(self) -> float:
        return math.atan(0.5 * self.sensor_height_mm / self.focal_length_mm)

    def gsd_m(self, distance_m: float | np.ndarray) -> float | np.ndarray:
        """Ground sampling distance (m per pixel) at ``distance_m`` along the optical axis."""
        return distance_m * self.pixel_pitch_mm / self.focal_length_mm

    def distance_for_gsd_m(self, gsd_m: float) -> float:
        """Distance at which one pixel spans ``gsd_m`` (the inverse of :meth:`gsd_m`)."""
        if not gsd_m > 0:
            raise CameraError(f"gsd_m = {gsd_m!r}: must be > 0")
        return gsd_m * self.focal_length_mm / self.pixel_pitch_mm

    def footprint_m(self, distance_m: float) -> tuple[float, float]:
        """(width_m, height_m) of a nadir image's ground footprint at ``distance_m``."""
        return (distance_m * self.sensor_width_mm / self.focal_length_mm,
                distance_m * self.sensor_height_mm / self.focal_length_mm)


def camera_axes(azimuth_rad: np.ndarray, elevation_rad: np.ndarray) -> tuple[np.ndarray, ...]:
    """Camera frame in ENU for arrays of azimuth/elevation (roll 0).

    Returns ``(forward, right, up)``, each ``(..., 3)``: forward is the optical axis,
    right is horizontal (image +x), up completes a right-handed image frame (image +y up).
    A nadir camera heading north has right = east and up = north.
    """
    sa, ca = np.sin(azimuth_rad), np.cos(azimuth_rad)
    se, ce = np.sin(elevation_rad), np.cos(elevation_rad)
    forward = np.stack([sa * ce, ca * ce, se], axis=-1)
    right = np.stack([ca, -sa, np.zeros_like(sa)], axis=-1)
    up = np.cross(right, forward)
    return forward, right, up


# Presets: sensor width, focal length and pixel counts as the makers publish them.
PRESETS: dict[str, Camera] = {
    # The paper's Case 1 camera (Table 3).
    "canon_a4000": Camera(6.17, 5.0, 4608, 3456, name="Canon PowerShot A4000 IS"),
    # The paper's Case 2 camera (Table 7).
    "nikon_d7100": Camera(23.5, 35.0, 6000, 4000, 15.6, name="Nikon D7100, 35 mm lens"),
    "dji_phantom4_pro": Camera(13.2, 8.8, 5472, 3648, 8.8, name="DJI Phantom 4 Pro (FC6310)"),
    "dji_mavic2_pro": Camera(13.2, 10.26, 5472, 3648, 8.8, name="DJI Mavic 2 Pro (L1D-20c)"),
    "dji_mavic3_enterprise": Camera(17.3, 12.29, 5280, 3956, 13.0,
                                    name="DJI Mavic 3 Enterprise (wide)"),
    "dji_zenmuse_p1_35mm": Camera(35.9, 35.0, 8192, 5460, 24.0, name="DJI Zenmuse P1, 35 mm"),
    "dji_zenmuse_p1_24mm": Camera(35.9, 24.0, 8192, 5460, 24.0, name="DJI Zenmuse P1, 24 mm"),
    "dji_phantom4_rtk": Camera(13.2, 8.8, 5472, 3648, 8.8, name="DJI Phantom 4 RTK (FC6310R)"),
    "sony_rx1r2": Camera(35.9, 35.0, 7952, 5304, 24.0, name="Sony RX1R II"),
    "micasense_rededge_mx": Camera(4.8, 5.4, 1280, 960, 3.6, name="MicaSense RedEdge-MX"),
}


def preset(name: str) -> Camera:
    """The preset camera called ``name``; :class:`CameraError` lists the known names."""
    try:
        return PRESETS[name]
    except KeyError:
        raise CameraError(
            f"camera preset {name!r} is unknown; known: {', '.join(sorted(PRESETS))}") from None
