"""Small planar geometry helpers on ENU arrays (metres)."""

from __future__ import annotations

import math

import numpy as np


def points_in_polygon(xy_m: np.ndarray, polygon_m: np.ndarray, tolerance_m: float = 1e-6
                      ) -> np.ndarray:
    """Even-odd point-in-polygon test; points within ``tolerance_m`` of an edge are inside.

    ``xy_m``: (n, 2) points; ``polygon_m``: (k, 2) vertices, open or closed ring.
    Returns a bool array (n,). Vectorised over points, loops over the k edges.
    """
    x, y = xy_m[:, 0], xy_m[:, 1]
    inside = np.zeros(len(xy_m), dtype=bool)
    px, py = polygon_m[:, 0], polygon_m[:, 1]
    qx, qy = np.roll(px, -1), np.roll(py, -1)
    for x1, y1, x2, y2 in zip(px, py, qx, qy):
        if y1 == y2:
            continue
        crosses = (y1 > y) != (y2 > y)
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        inside ^= crosses & (x < x_at)
    return inside | (_distance_to_ring(xy_m, polygon_m) <= tolerance_m)


def _distance_to_ring(xy_m: np.ndarray, polygon_m: np.ndarray) -> np.ndarray:
    """Distance (n,) from each point to the nearest edge of the closed ring."""
    best = np.full(len(xy_m), np.inf)
    for a, b in zip(polygon_m, np.roll(polygon_m, -1, axis=0)):
        d = b - a
        L2 = float(d @ d)
        t = np.zeros(len(xy_m)) if L2 == 0 else np.clip((xy_m - a) @ d / L2, 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(xy_m - (a + t[:, None] * d), axis=1))
    return best


def polygon_area_m2(polygon_m: np.ndarray) -> float:
    """Unsigned area of a simple polygon (k, 2)."""
    x, y = polygon_m[:, 0], polygon_m[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def polygon_centroid_m(polygon_m: np.ndarray) -> np.ndarray:
    """Area centroid (2,) of a simple polygon (k, 2); vertex mean if degenerate."""
    x, y = polygon_m[:, 0], polygon_m[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area2 = cross.sum()
    if abs(area2) < 1e-12:
        return polygon_m.mean(axis=0)
    return np.array([((x + xn) * cross).sum(), ((y + yn) * cross).sum()]) / (3.0 * area2)


def long_axis_azimuth_deg(xy_m: np.ndarray) -> float:
    """Compass azimuth (0..180) of the long side of the minimum-area bounding rectangle.

    ``xy_m``: (n, 2) points (a polygon's vertices will do). Survey lines flown along this
    axis need the fewest turns.
    """
    from scipy.spatial import ConvexHull

    pts = np.unique(np.asarray(xy_m, dtype=float), axis=0)
    if len(pts) < 3:
        d = pts[-1] - pts[0]
        return math.degrees(math.atan2(d[0], d[1])) % 180.0
    hull = pts[ConvexHull(pts).vertices]
    best = (math.inf, 0.0)
    for a, b in zip(hull, np.roll(hull, -1, axis=0)):
        theta = math.atan2(b[1] - a[1], b[0] - a[0])  # edge direction, math angle
        c, s = math.cos(theta), math.sin(theta)
        u = hull @ np.array([c, s])
        v = hull @ np.array([-s, c])
        lu, lv = u.max() - u.min(), v.max() - v.min()
        area = lu * lv
        if area < best[0] - 1e-9:
            long_theta = theta if lu >= lv else theta + math.pi / 2
            best = (area, long_theta)
    # math angle (from east, counter-clockwise) -> compass azimuth (from north, clockwise)
    return (90.0 - math.degrees(best[1])) % 180.0
