"""Baseline view plans: grid (lawnmower), noisy grid, and grid plus arcs.

All return views (n, 5) [east_m, north_m, up_m, azimuth_deg, elevation_deg] in flight
order.

Grid geometry (as QGroundControl's Survey and Mission Planner fly it): lines along the
ROI's long axis (or ``grid_azimuth_deg``), the outer lines on the ROI's edges and the
first and last photo of each line on the ROI's edge, so that the ROI's rim is seen in
overlapping images too. Line spacing is at most (1 - side_overlap) x footprint width,
photo spacing at most (1 - front_overlap) x footprint height, at the height that gives
``gsd_m`` for nadir photos. The camera's long side lies across track. Lines are flown
serpentine.

Heights follow the site's altitude mode (:attr:`planner.site.Site.altitude_mode`): in
``terrain`` mode every photo sits at the grid height above the raw ground under it (a
grid draped over the DEM, as QGroundControl's terrain follow flies it); in ``constant``
mode at the grid height above the ROI's mean ground. Every baseline then goes through
:meth:`planner.site.Site.clip_views`, so no photo is closer to the raw ground than the
survey's limits allow.
"""

from __future__ import annotations

import math

import numpy as np

from planner.errors import PlanError
from planner.geometry import long_axis_azimuth_deg, polygon_centroid_m
from planner.site import Site

ARC_TILT_DEG = 20.0
ARC_SPAN_DEG = 120.0


def _axes(azimuth_deg: float) -> tuple[np.ndarray, np.ndarray]:
    a = math.radians(azimuth_deg)
    along = np.array([math.sin(a), math.cos(a)])
    across = np.array([math.cos(a), -math.sin(a)])
    return along, across


def line_azimuth_deg(site: Site) -> float:
    """Survey line azimuth of the site's grid."""
    if site.survey.grid_azimuth_deg is not None:
        return float(site.survey.grid_azimuth_deg) % 360.0
    return long_axis_azimuth_deg(site.terrain.roi_enu_m)


def _heights_m(site: Site, xy: np.ndarray) -> np.ndarray:
    """Grid-height ``up_m`` for photos at xy (n, 2) in the site's altitude mode."""
    h = site.grid_agl_m
    if site.altitude_mode == "terrain":
        return site.ground_m(xy[:, 0], xy[:, 1]) + h
    return np.full(len(xy), site.ground_ref_m + h)


def _spaced(lo: float, hi: float, max_step: float) -> np.ndarray:
    """Evenly spaced positions from lo to hi, both included, steps <= max_step."""
    if hi - lo <= 1e-9:
        return np.array([(lo + hi) / 2])
    n = int(math.ceil((hi - lo) / max_step - 1e-9)) + 1
    return np.linspace(lo, hi, n)


def grid(site: Site, front_scale: float = 1.0) -> np.ndarray:
    """The lawnmower grid of ``site`` (n, 5).

    ``front_scale`` > 1 stretches the photo spacing (used by :func:`arc` to free images).
    """
    cam, sv = site.camera, site.survey
    h = site.grid_agl_m
    fp_w, fp_h = cam.footprint_m(h)
    side_step = (1.0 - sv.side_overlap) * fp_w
    front_step = (1.0 - sv.front_overlap) * fp_h * front_scale
    az = line_azimuth_deg(site)
    along, across = _axes(az)
    pts = site.terrain.point_enu_m[:, :2]
    u, v = pts @ along, pts @ across
    lines = _spaced(v.min(), v.max(), side_step)
    half_band = (lines[1] - lines[0]) / 2 if len(lines) > 1 else fp_w / 2
    rows = []
    for k, line in enumerate(lines):
        band = np.abs(v - line) <= half_band + 1e-9
        if not band.any():
            continue
        stations = _spaced(u[band].min(), u[band].max(), front_step)
        heading = az
        if k % 2 == 1:
            stations = stations[::-1]
            heading = (az + 180.0) % 360.0
        for s in stations:
            xy = s * along + line * across
            rows.append([xy[0], xy[1], 0.0, heading, -90.0])
    views = np.array(rows, dtype=np.float64)
    views[:, 2] = _heights_m(site, views[:, :2])
    return site.clip_views(views)


def fold_elevation(views: np.ndarray) -> np.ndarray:
    """Fold elevations below -90 back over the nadir (az + 180), in place; returns views."""
    low = views[:, 4] < -90.0
    views[low, 4] = -180.0 - views[low, 4]
    views[low, 3] += 180.0
    views[:, 3] %= 360.0
    return views


def perturb(views: np.ndarray, rng: np.random.Generator, noise_m: float,
            noise_deg: float) -> np.ndarray:
    """Copy of ``views`` with uniform +-noise_m on position and +-noise_deg on angles.

    An elevation pushed past nadir is folded back over it (the camera really tilts the
    other way), so nadir images get the same angular error as the others.
    """
    out = np.array(views, dtype=np.float64, copy=True)
    n = len(out)
    out[:, :3] += rng.uniform(-noise_m, noise_m, (n, 3))
    out[:, 3:] += rng.uniform(-noise_deg, noise_deg, (n, 2))
    fold_elevation(out)
    out[:, 4] = np.minimum(out[:, 4], 90.0)
    return out


def noisy_grid(site: Site, seed: int, noise_m: float = 5.0, noise_deg: float = 5.0
               ) -> np.ndarray:
    """The grid with uniform +-5 m / +-5 degree noise, reproducible from ``seed``, clipped
    to the site's bounds and height band."""
    return site.clip_views(perturb(grid(site), np.random.default_rng(seed), noise_m,
                                   noise_deg))


def arc(site: Site, n_images: int | None = None) -> np.ndarray:
    """Grid plus two arcs of oblique images (after James & Robson 2014), (n, 5).

    Same image count as the grid (or ``n_images``). About a sixth of the images go on
    each of two arcs; the nadir grid's photo spacing is stretched until the rest fit.
    Each arc is a circular arc at the grid height (draped in terrain mode), centred on the ROI's
    centroid, spanning 120 degrees around the across-track direction on its side of the
    site, its cameras tilted 20 degrees from nadir towards the centroid. Its radius puts
    the optical axes' ground points halfway between the centroid and the outer lines.
    """
    n = len(grid(site)) if n_images is None else int(n_images)
    n_arc = max(2, int(round(n / 6)))
    n_grid = n - 2 * n_arc
    if n_grid < 1:
        raise PlanError(f"an arc plan needs at least 5 images, got {n}")
    scale = 1.0
    base = grid(site)
    while len(base) > n_grid:
        scale *= 1.05
        base = grid(site, front_scale=scale)
    n_arc_total = n - len(base)
    az = line_azimuth_deg(site)
    along, across = _axes(az)
    centre = polygon_centroid_m(site.terrain.roi_enu_m)
    pts = site.terrain.point_enu_m[:, :2]
    half_width = 0.5 * np.ptp(pts @ across)
    h = site.grid_agl_m
    radius = 0.5 * half_width + h * math.tan(math.radians(ARC_TILT_DEG))
    rows = []
    counts = (n_arc_total // 2, n_arc_total - n_arc_total // 2)
    for side, count in zip((1.0, -1.0), counts):
        side_bearing = math.degrees(math.atan2(side * across[0], side * across[1]))
        offsets = np.linspace(-ARC_SPAN_DEG / 2, ARC_SPAN_DEG / 2, count) if count > 1 \
            else np.zeros(1)
        for off in offsets:
            b = math.radians(side_bearing + off)
            xy = centre + radius * np.array([math.sin(b), math.cos(b)])
            rows.append([xy[0], xy[1], 0.0, (math.degrees(b) + 180.0) % 360.0,
                         -90.0 + ARC_TILT_DEG])
    arcs = np.array(rows)
    arcs[:, 2] = _heights_m(site, arcs[:, :2])
    return np.concatenate([base, site.clip_views(arcs)], axis=0)
