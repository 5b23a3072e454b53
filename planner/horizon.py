"""Horizon maps: occlusion as a lookup, an approximation of the sweep (numba).

Per terrain point, per azimuth sector and per distance band, the steepest terrain
elevation seen from the point (as a quantised angle). A camera is hidden from a point
when, in the camera's sector, some band nearer than the camera (or the band it is in)
rises above the camera's elevation seen from the point. No sweep per camera: its cost
is the frustum test plus one lookup per candidate cell. Measured against the exact
sweep and the line of sight in benchmarks/score_kernel.py and tests/test_visibility.py.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from planner.visibility import _row_bits, _row_ranges, _summarise


HORIZON_SECTORS = 64
HORIZON_BANDS = 3
_HORIZON_LEVELS = 255  # uint8 level q > 0: angle -90 + (q - 0.5) * 180 / 254 degrees


@nb.njit(cache=True, inline="always")
def _diamond(dx, dy):
    """A pseudo-angle in [0, 4) that grows with the azimuth of (dx, dy) (one division,
    no atan): the sector index of a direction."""
    if dy >= 0.0:
        if dx >= 0.0:
            return dy / (dx + dy + 1e-300)
        return 1.0 - dx / (dy - dx)
    if dx < 0.0:
        return 2.0 - dy / (-dx - dy)
    return 3.0 + dx / (dx - dy)


@nb.njit(cache=True, parallel=True)
def _horizon_map(height, point_cell, res, range_m, tol, band_edges, n_sectors):
    """(T, n_sectors, bands) uint8 quantised horizon angles (0 = nothing above -90)."""
    ny, nx = height.shape
    n_bands = band_edges.size - 1
    n_pts = point_cell.shape[0]
    out = np.zeros((n_pts, n_sectors, n_bands), dtype=np.uint8)
    for p in nb.prange(n_pts):
        j0, i0 = point_cell[p, 0], point_cell[p, 1]
        z0 = height[j0, i0] + tol
        for s in range(n_sectors):
            a = (s + 0.5) * 4.0 / n_sectors
            q = int(a)
            f = a - q
            # The direction whose pseudo-angle is a (inverse of _diamond).
            if q == 0:
                dx, dy = 1.0 - f, f
            elif q == 1:
                dx, dy = -f, 1.0 - f
            elif q == 2:
                dx, dy = -(1.0 - f), -f
            else:
                dx, dy = f, -(1.0 - f)
            norm = math.sqrt(dx * dx + dy * dy)
            dx /= norm
            dy /= norm
            r = res
            b = 0
            best = -1.0e30
            while r <= range_m:
                while b < n_bands - 1 and r >= band_edges[b + 1]:
                    if best > -1.0e30:
                        out[p, s, b] = _quantise(best)
                    best = -1.0e30
                    b += 1
                # Bilinear height where the ray is, as the line-of-sight test samples it.
                fx = i0 + dx * r / res
                fy = j0 + dy * r / res
                ii = int(math.floor(fx))
                jj = int(math.floor(fy))
                if ii < 0 or jj < 0 or ii >= nx - 1 or jj >= ny - 1:
                    break
                wx = fx - ii
                wy = fy - jj
                z = ((height[jj, ii] * (1.0 - wx) + height[jj, ii + 1] * wx) * (1.0 - wy)
                     + (height[jj + 1, ii] * (1.0 - wx) + height[jj + 1, ii + 1] * wx) * wy)
                t = (z - z0) / r
                if t > best:
                    best = t
                r += max(0.5 * res, 0.04 * r)  # finer near the point, where occluders matter
            if best > -1.0e30:
                out[p, s, b] = _quantise(best)
    return out


@nb.njit(cache=True, inline="always")
def _quantise(tan_elev):
    deg = math.degrees(math.atan(tan_elev))
    q = int((deg + 90.0) * (_HORIZON_LEVELS - 1) / 180.0) + 1
    return np.uint8(min(max(q, 1), _HORIZON_LEVELS))


def horizon_tan_table() -> np.ndarray:
    """tan of each quantised level's angle (256,), level 0 = -inf (never occludes)."""
    q = np.arange(256, dtype=np.float64)
    deg = -90.0 + (q - 0.5) * 180.0 / (_HORIZON_LEVELS - 1)
    t = np.tan(np.radians(np.clip(deg, -89.999, 89.999)))
    t[0] = -np.inf
    return t


@nb.njit(cache=True)
def _horizon_camera(cam, grid, hmap, tan_tab, band_edges, x0, y0, res, zmin, zmax, tan_w, tan_h,
                    rng, cos2, lo, hi, bits, mask):
    """One camera over ``mask`` with the horizon map as its occlusion test."""
    height, normal, pidx = grid[0], grid[1], grid[2]
    ny, nx = height.shape
    box = np.empty(4, dtype=np.int64)
    if not _row_ranges(cam, tan_w, tan_h, rng, x0, y0, res, nx, ny, zmin, zmax, lo, hi, box):
        return
    oi = int(round((cam[0] - x0) / res))
    oj = int(round((cam[1] - y0) / res))
    if 0 <= oi < nx and 0 <= oj < ny and cam[2] <= height[oj, oi]:
        return
    n_sec = hmap.shape[1]
    n_bands = hmap.shape[2]
    scale = n_sec / 4.0
    for gj in range(box[2], box[3] + 1):
        n = hi[gj] - lo[gj] + 1
        if n <= 0:
            continue
        ia = lo[gj]
        _row_bits(gj, ia, n, x0, y0, res, cam, height, normal, tan_w, tan_h, rng * rng,
                  cos2[0], cos2[1], cos2[2], cos2[3], bits)
        for c in range(n):
            b = bits[c]
            if b == 0:
                continue
            p = pidx[gj, ia + c]
            if p < 0:
                continue
            dx = cam[0] - (x0 + (ia + c) * res)
            dy = cam[1] - (y0 + gj * res)
            d = math.sqrt(dx * dx + dy * dy)
            if d > 0.0:
                t = (cam[2] - height[gj, ia + c]) / d
                s = min(int(_diamond(dx, dy) * scale), n_sec - 1)
                hidden = False
                for k in range(n_bands):
                    if band_edges[k] >= d:
                        break
                    if t < tan_tab[hmap[p, s, k]]:
                        hidden = True
                        break
                if hidden:
                    continue
            mask[p] |= np.uint8(b)


@nb.njit(cache=True, parallel=True)
def _population_kernel_horizon(cams, valid, grid, hmap, tan_tab, band_edges, n_points, x0, y0,
                               res, zmin, zmax, tan_w, tan_h, rng, cos2):
    """(seen, functional) counts (P, 2) of a population (P, n, 12), horizon occlusion."""
    n_plans = cams.shape[0]
    ny, nx = grid[0].shape
    out = np.zeros((n_plans, 2), dtype=np.int64)
    for q in nb.prange(n_plans):
        mask = np.zeros(n_points, dtype=np.uint8)
        lo, hi = np.empty(ny, np.int64), np.empty(ny, np.int64)
        bits = np.empty(max(nx, ny), dtype=np.int32)
        for c in range(cams.shape[1]):
            if valid[q, c]:
                _horizon_camera(cams[q, c], grid, hmap, tan_tab, band_edges, x0, y0, res,
                                zmin, zmax, tan_w, tan_h, rng, cos2, lo, hi, bits, mask)
        s, f = _summarise(mask)
        out[q, 0] = s
        out[q, 1] = f
    return out


@nb.njit(cache=True)
def _image_masks_horizon(cams, valid, grid, hmap, tan_tab, band_edges, n_points, x0, y0, res,
                         zmin, zmax, tan_w, tan_h, rng, cos2):
    """Per image (n, 12), its own mask (n, T) uint8 with horizon occlusion."""
    ny, nx = grid[0].shape
    out = np.zeros((cams.shape[0], n_points), dtype=np.uint8)
    lo, hi = np.empty(ny, np.int64), np.empty(ny, np.int64)
    bits = np.empty(max(nx, ny), dtype=np.int32)
    for c in range(cams.shape[0]):
        if valid[c]:
            _horizon_camera(cams[c], grid, hmap, tan_tab, band_edges, x0, y0, res, zmin, zmax,
                            tan_w, tan_h, rng, cos2, lo, hi, bits, out[c])
    return out
