"""Baseline view plans: grid (lawnmower), noisy grid, grid plus arcs, and the two plans
pilots fly for 3D: a tilted double grid and a 5-way oblique.

All return views (n, 5) [east_m, north_m, up_m, azimuth_deg, elevation_deg] in flight
order.

The practitioners' plans (:func:`double_grid`, :func:`five_way`) come at two counts: the
grid's image count (``n_images``, the comparison at equal budget; the stations thin out by
one scale on both the line and the photo spacing, and the surplus of the last station's
photos is left off), or their own natural count from the survey's overlaps
(``natural=True``: two passes of the grid; five photos at each grid station).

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
from typing import Callable

import numpy as np

from planner.errors import PlanError
from planner.geometry import long_axis_azimuth_deg, polygon_centroid_m
from planner.site import Site

ARC_TILT_DEG = 20.0
ARC_SPAN_DEG = 120.0
# QGroundControl's Survey with "Refly at 90 deg offset" and the camera tilted off nadir
# along track, as pilots set it for 3D (10-30 degrees; the measured case 20).
DOUBLE_GRID_TILT_DEG = 20.0
# Five-camera rigs and DJI Smart Oblique: nadir plus four obliques, 45-60 degrees below
# the horizon. 60: at the grid height a 45-degree oblique sees its centre 1.41x as far as
# nadir, at the edge of the usual max_gsd (1.5x the grid's) and beyond it off-centre.
FIVE_WAY_ELEVATION_DEG = -60.0
FIVE_WAY_TURNS_DEG = (None, 0.0, 90.0, 180.0, 270.0)  # nadir, forward, right, back, left
BASELINE_NAMES = ("grid", "noisy_grid", "arc", "double_grid", "five_way")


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


def _stations(site: Site, azimuth_deg: float, front_scale: float = 1.0,
              side_scale: float = 1.0) -> list[tuple[float, float, float]]:
    """Grid stations (east_m, north_m, heading_deg) of lines along ``azimuth_deg``, flown
    serpentine, the spacings stretched by the scales."""
    cam, sv = site.camera, site.survey
    fp_w, fp_h = cam.footprint_m(site.grid_agl_m)
    side_step = (1.0 - sv.side_overlap) * fp_w * side_scale
    front_step = (1.0 - sv.front_overlap) * fp_h * front_scale
    along, across = _axes(azimuth_deg)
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
        heading = azimuth_deg % 360.0
        if k % 2 == 1:
            stations = stations[::-1]
            heading = (azimuth_deg + 180.0) % 360.0
        for s in stations:
            xy = s * along + line * across
            rows.append((float(xy[0]), float(xy[1]), heading))
    return rows


def _views(site: Site, rows: list[list[float]]) -> np.ndarray:
    """Rows [east_m, north_m, -, azimuth_deg, elevation_deg] at the grid height (draped
    in terrain mode), clipped to the site's bounds (n, 5)."""
    views = np.array(rows, dtype=np.float64).reshape(-1, 5)
    views[:, 2] = _heights_m(site, views[:, :2])
    return site.clip_views(views)


def grid(site: Site, front_scale: float = 1.0) -> np.ndarray:
    """The lawnmower grid of ``site`` (n, 5).

    ``front_scale`` > 1 stretches the photo spacing (used by :func:`arc` to free images).
    """
    rows = [[x, y, 0.0, hdg, -90.0]
            for x, y, hdg in _stations(site, line_azimuth_deg(site), front_scale)]
    return _views(site, rows)


def _double_grid_rows(site: Site, scale: float, tilt_deg: float) -> list[list[float]]:
    az = line_azimuth_deg(site)
    return [[x, y, 0.0, hdg, -90.0 + tilt_deg]
            for pass_az in (az, az + 90.0)
            for x, y, hdg in _stations(site, pass_az, scale, scale)]


def _five_way_rows(site: Site, scale: float, elevation_deg: float, cycled: bool
                   ) -> list[list[float]]:
    """All five directions at every station, or (``cycled``) one photo a station, the
    directions in turn along the flight."""
    rows = []
    stations = _stations(site, line_azimuth_deg(site), scale, scale)
    for k, (x, y, hdg) in enumerate(stations):
        turns = FIVE_WAY_TURNS_DEG[k % 5:k % 5 + 1] if cycled else FIVE_WAY_TURNS_DEG
        rows += [[x, y, 0.0, hdg, -90.0] if t is None else
                 [x, y, 0.0, (hdg + t) % 360.0, elevation_deg] for t in turns]
    return rows


def _at_count(make: Callable[[float], list], n: int) -> list:
    """``make(scale)``'s rows at the smallest count >= n over the spacing scale (found by
    bisection: the count falls as the scale grows), the surplus left off the end."""
    lo, hi = 1.0, 1.0
    while len(make(lo)) < n and lo > 1e-3:  # a denser survey than the overlaps ask
        lo /= 2.0
    while len(make(hi)) >= n and hi < 1e3:
        hi *= 2.0
    for _ in range(40):  # lo: count >= n; hi: count < n
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if len(make(mid)) >= n else (lo, mid)
    return make(lo)[:n]


def double_grid(site: Site, n_images: int | None = None, natural: bool = False,
                tilt_deg: float = DOUBLE_GRID_TILT_DEG) -> np.ndarray:
    """The tilted double grid ("crosshatch") (n, 5): the grid's lines and lines at 90
    degrees to them, the camera tilted ``tilt_deg`` off nadir along track (forward on
    each line, so alternate lines look opposite ways), at the grid height and in the
    site's altitude mode. Image count: ``n_images`` (default the grid's), or with
    ``natural`` the two passes at the survey's overlaps."""
    make = lambda scale: _double_grid_rows(site, scale, tilt_deg)  # noqa: E731
    return _views(site, make(1.0) if natural else _at_count(make, _count(site, n_images)))


def five_way(site: Site, n_images: int | None = None, natural: bool = False,
             elevation_deg: float = FIVE_WAY_ELEVATION_DEG) -> np.ndarray:
    """The 5-way oblique survey (n, 5): a nadir photo and four obliques at
    ``elevation_deg`` looking forward, right, back and left of the line (a five-camera
    rig, DJI Smart Oblique), at the grid height and in the site's altitude mode.

    With ``natural``, all five at each of the grid's stations. Otherwise ``n_images``
    (default the grid's count) photos, one a station, the five directions in turn along
    the flight (at the grid's count, the grid's own stations): at an equal budget this
    keeps the grid's overlap, where five photos a station would leave a fifth of the
    stations and gaps between them."""
    make = lambda scale: _five_way_rows(site, scale, elevation_deg, True)  # noqa: E731
    if natural:
        return _views(site, _five_way_rows(site, 1.0, elevation_deg, False))
    return _views(site, _at_count(make, _count(site, n_images)))


def _count(site: Site, n_images: int | None) -> int:
    n = len(grid(site)) if n_images is None else int(n_images)
    if n < 1:
        raise PlanError(f"a baseline plan needs at least 1 image, got {n}")
    return n


def natural_count(site: Site, name: str) -> int:
    """The image count of baseline ``name`` at the survey's own overlaps."""
    if name == "double_grid":
        return len(double_grid(site, natural=True))
    if name == "five_way":
        return len(five_way(site, natural=True))
    return len(grid(site))


def baseline(site: Site, name: str, seed: int = 0, n_images: int | None = None
             ) -> np.ndarray:
    """Baseline plan ``name`` (one of :data:`BASELINE_NAMES`) at ``n_images`` (default
    the grid's count; the grid and the noisy grid have only their own)."""
    if name == "grid":
        return grid(site)
    if name == "noisy_grid":
        return noisy_grid(site, seed)
    if name == "arc":
        return arc(site, n_images)
    if name == "double_grid":
        return double_grid(site, n_images)
    if name == "five_way":
        return five_way(site, n_images)
    raise PlanError(f"baseline {name!r} is unknown; use {', '.join(BASELINE_NAMES)}")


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
    return np.concatenate([base, _views(site, rows)], axis=0)
