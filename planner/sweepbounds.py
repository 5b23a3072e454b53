"""What the occlusion sweep of :mod:`planner.visibility` may skip, and the per-grid tables
it reads: each row's point span, the points numbered column by column, and per tile of
``SLOPE_TILE`` cells the steepest slope and the highest cell (bounds that decide, exactly,
where no line of sight can be blocked)."""

from __future__ import annotations

import math

import numba as nb
import numpy as np

SLOPE_TILE = 16  # cells per side of a tile of the slope bound (:func:`slope_tiles`)
_SQRT2 = math.sqrt(2.0)


@nb.njit(cache=True, inline="always")
def row_free(cz, z_prev, slope_bound, jj, res):
    """Whether every cell of sweep row ``jj`` (>= 2) is certainly visible, given that the
    rows before it are: the sight line to a cell crosses row jj - 1 at most
    (jj - 1) * sqrt(2) cells from the camera and at most ``z_prev`` high, and from there
    to the cell the terrain cannot rise faster than ``slope_bound`` (m/m). When the sight
    line there descends more steeply than that, the cell rises above its horizon (also in
    the sweep, whose horizon there is the terrain of row jj - 1 interpolated). A 0.1 %
    margin keeps rounding out of it."""
    return cz - z_prev > slope_bound * (jj - 1) * _SQRT2 * res * 1.001 + 1e-6


@nb.njit(cache=True)
def all_free(cz, tiles, top, row_max, res, box, oi, oj):
    """Whether every row of a half sweep over ``box`` from the camera cell (oi, oj) is
    certainly visible (:func:`row_free` for the farthest row, with the steepest slope
    and the highest cell of the tiles it reads)."""
    j0, j1 = min(box[2], oj), max(box[3], oj)
    jj = max(oj - j0, j1 - oj)
    if jj < 2:
        return True
    z = row_max[j0]
    for j in range(j0 + 1, j1 + 1):
        z = max(z, row_max[j])
    z = min(z, box_max(top, box, oi, oj))
    return row_free(cz, z, box_max(tiles, box, oi, oj), jj, res)


@nb.njit(cache=True)
def square_max(tiles, oi, oj, r):
    """The greatest value of the tiles (:func:`slope_tiles`) that meet the square of
    half-side ``r`` cells around the cell (oi, oj)."""
    ty, tx = tiles.shape
    a0, a1 = max((oj - r) // SLOPE_TILE, 0), min((oj + r) // SLOPE_TILE, ty - 1)
    b0, b1 = max((oi - r) // SLOPE_TILE, 0), min((oi + r) // SLOPE_TILE, tx - 1)
    s = -np.inf
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            s = max(s, tiles[a, b])
    return s


@nb.njit(cache=True)
def box_max(tiles, box, oi, oj):
    """The greatest value of the tiles (:func:`slope_tiles`) over the cells a half sweep
    of ``box`` from the camera cell (oi, oj) reads (with a margin of two cells for the
    interpolation's neighbours)."""
    ty, tx = tiles.shape
    a0 = max((min(box[2], oj) - 2) // SLOPE_TILE, 0)
    a1 = min((max(box[3], oj) + 2) // SLOPE_TILE, ty - 1)
    b0 = max((min(box[0], oi) - 2) // SLOPE_TILE, 0)
    b1 = min((max(box[1], oi) + 2) // SLOPE_TILE, tx - 1)
    s = -np.inf
    for a in range(a0, a1 + 1):
        for b in range(b0, b1 + 1):
            s = max(s, tiles[a, b])
    return s


def point_spans(pidx: np.ndarray) -> np.ndarray:
    """Per grid row j of ``pidx`` (ny, nx), (ny, 6) int64: the first and last column
    holding a terrain point, then the least first and greatest last column over the rows
    >= j, then over the rows <= j (nx and -1 where there is none).

    The frustum test and the merge only run between a row's first and last point. The
    sweep outward from a camera only needs, in a row, the columns that a point in a row
    further out can look back through: a sight line from the camera's column to a cell
    crosses the rows between at columns between the two, so a row needs no column beyond
    the extremes of the points further out (the suffix columns here).
    """
    has = pidx >= 0
    ny, nx = pidx.shape
    any_ = has.any(axis=1)
    first = np.where(any_, has.argmax(axis=1), nx)
    last = np.where(any_, nx - 1 - has[:, ::-1].argmax(axis=1), -1)
    out = np.empty((ny, 6), dtype=np.int64)
    out[:, 0], out[:, 1] = first, last
    out[:, 2] = np.minimum.accumulate(first[::-1])[::-1]
    out[:, 3] = np.maximum.accumulate(last[::-1])[::-1]
    out[:, 4] = np.minimum.accumulate(first)
    out[:, 5] = np.maximum.accumulate(last)
    return out


def column_ranks(pidx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points of ``pidx`` (ny, nx) numbered column by column: (the transposed index
    grid (nx, ny) int32 with those numbers, -1 off the points; per point p its number
    (T,) int32). Along a row of the transposed grid the numbers are consecutive, as the
    original's are along its rows, so both sweep halves merge into a mask contiguously."""
    has_t = pidx.T >= 0
    out = np.full(has_t.shape, -1, dtype=np.int32)
    ii, jj = np.nonzero(has_t)
    out[ii, jj] = np.arange(len(ii), dtype=np.int32)
    rank = np.empty(len(ii), dtype=np.int32)
    rank[pidx.T[ii, jj]] = np.arange(len(ii), dtype=np.int32)
    return np.ascontiguousarray(out), rank


def tile_max(values: np.ndarray, tile: int = SLOPE_TILE) -> np.ndarray:
    """The greatest of ``values`` (ny, nx) per tile of ``tile`` x ``tile`` cells,
    (ceil(ny / tile), ceil(nx / tile)) (NaN counts as +inf)."""
    ny, nx = values.shape
    ty, tx = -(-ny // tile), -(-nx // tile)
    pad = np.full((ty * tile, tx * tile), -np.inf)
    pad[:ny, :nx] = np.nan_to_num(values, nan=np.inf)
    return np.ascontiguousarray(pad.reshape(ty, tile, tx, tile).max(axis=(1, 3)))


def slope_tiles(height: np.ndarray, res: float, tile: int = SLOPE_TILE) -> np.ndarray:
    """Per tile of ``tile`` x ``tile`` cells, the steepest slope (m/m) of the terrain's
    bilinear surface over the cell patches that start in it, (ceil(ny / tile),
    ceil(nx / tile)): within a patch the slope is at most the hypotenuse of its steepest
    x edge and its steepest y edge, so this bounds how fast the terrain can rise along any
    segment in the tile. NaN heights (none in a planning grid) count as infinitely steep."""
    h = np.asarray(height, dtype=np.float64)
    ny, nx = h.shape
    sx = np.zeros((ny, nx))
    sy = np.zeros((ny, nx))
    if nx > 1:
        dx = np.abs(np.diff(h, axis=1)) / res
        sx[:, :-1] = dx
        sx[:-1, :-1] = np.maximum(dx[:-1], dx[1:])
    if ny > 1:
        dy = np.abs(np.diff(h, axis=0)) / res
        sy[:-1, :] = dy
        sy[:-1, :-1] = np.maximum(dy[:, :-1], dy[:, 1:])
    return tile_max(np.hypot(sx, sy), tile)
