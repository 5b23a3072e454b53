"""What a leg between two waypoints costs when it must follow the terrain.

The mission keeps every leg inside a band of heights above the ground (at least the
minimum clearance, at most the ceiling): where the straight line between two waypoints
leaves the band, pass-through waypoints make the vehicle climb over the ridge or sink
into the valley and come back. A tour ordered on straight-line distances does not see
that; :func:`terrain_following_matrix` gives the tour solver the length of the path
that stays in the band instead: the straight line moved up or down into the band at
every sample. A leg that stays inside costs its straight length.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from planner.errors import PlanError


@nb.njit(cache=True)
def _height(h, x0, y0, res, x, y):
    """Bilinear height of the grid h (rows south to north) at (x, y), clamped at the
    edges (as planner.terrain's own interpolation)."""
    ny, nx = h.shape
    fx = min(max((x - x0) / res, 0.0), nx - 1.0)
    fy = min(max((y - y0) / res, 0.0), ny - 1.0)
    i0 = min(int(math.floor(fx)), max(nx - 2, 0))
    j0 = min(int(math.floor(fy)), max(ny - 2, 0))
    i1, j1 = min(i0 + 1, nx - 1), min(j0 + 1, ny - 1)
    wx, wy = fx - i0, fy - j0
    return ((h[j0, i0] * (1 - wx) + h[j0, i1] * wx) * (1 - wy)
            + (h[j1, i0] * (1 - wx) + h[j1, i1] * wx) * wy)


@nb.njit(cache=True)
def _leg_length(a, b, h, x0, y0, res, lo, hi, step):
    dx, dy, dz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    k = max(2, int(math.ceil(math.sqrt(dx * dx + dy * dy) / step)) + 1)
    total, px, py, pz = 0.0, 0.0, 0.0, 0.0
    for s in range(k):
        t = s / (k - 1)
        x, y = a[0] + t * dx, a[1] + t * dy
        g = _height(h, x0, y0, res, x, y)
        z = min(max(a[2] + t * dz, g + lo), g + hi)
        if s > 0:
            total += math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)
        px, py, pz = x, y, z
    return total


@nb.njit(cache=True)
def _matrix(p, h, x0, y0, res, lo, hi, step):
    n = p.shape[0]
    out = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            out[i, j] = out[j, i] = _leg_length(p[i], p[j], h, x0, y0, res, lo, hi, step)
    return out


def terrain_following_matrix(points_enu_m: np.ndarray, height_m: np.ndarray, x0_m: float,
                             y0_m: float, resolution_m: float, band_m: tuple[float, float],
                             step_m: float | None = None) -> np.ndarray:
    """(n, n) symmetric lengths in metres of the legs between points (n, 3) when each
    keeps inside ``band_m`` = (lowest, highest) height above the ground.

    Ground: the grid ``height_m`` (ny, nx), rows south to north, cell (j, i) centred at
    (``x0_m + i * resolution_m``, ``y0_m + j * resolution_m``), bilinear between cells.
    Each leg is sampled every ``step_m`` (default: half a cell, as the mission's safety
    check samples); at every sample the straight line's height is moved into the band,
    and the leg costs the length of the polyline through the moved samples.
    """
    lo, hi = float(band_m[0]), float(band_m[1])
    if not lo <= hi:
        raise PlanError(f"band_m {band_m}: the lowest height must not exceed the highest")
    step = float(step_m or 0.5 * resolution_m)
    p = np.ascontiguousarray(points_enu_m, dtype=np.float64)
    h = np.ascontiguousarray(height_m, dtype=np.float64)
    return _matrix(p, h, float(x0_m), float(y0_m), float(resolution_m), lo, hi, step)
