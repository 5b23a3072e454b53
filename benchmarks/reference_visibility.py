"""The scoring kernel as it was before issue 17's speed-ups (planner/visibility.py at
commit aefe39a, unchanged below this note): benchmarks/score_kernel.py times the
current kernel against it in the same run and counts where their visibility differs.
Only the population kernel is used; its grid is the first six arrays of
``Scorer._grid`` and its horizon buffer ``(2 * max_range_m / resolution_m + 6) ** 2``.

Visibility and scoring kernels (numba).

A terrain point is seen by an image when it is (DESIGN.md, "Visibility")

1. in front of the camera and inside its frustum (sensor size, focal length, pixels),
2. within ``max_range_m`` (the distance at which the GSD equals ``max_gsd_m``),
3. facing the camera (normal . (camera - point) > 0), and
4. not occluded by the terrain.

Occlusion is decided per camera by an XDraw line-of-sight sweep over the height grid
(Franklin & Ray 1994): cells are visited outward from the camera's ground cell, each
cell's line-of-sight horizon height is interpolated from the two cells one ring closer
and projected out from the camera, and a cell is visible when it rises above it. The
sweep only covers the bounding box of the camera's footprint (and the camera itself), so
the cost per image is proportional to the cells it can see, not to the site.

The angle between a point's normal and the direction to the camera falls into one of the
bins with edges 0-10-20-30-40 degrees (beyond 40 degrees counts for coverage only). A
point is *functionally covered* when its images fall into at least 3 of the 4 bins.

Per-point results are packed in one byte: bits 0-3 are the four angle bins, bit 4 says
"seen at all".
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from planner.camera import camera_axes

SEEN_BIT = np.uint8(16)
BIN_EDGES_DEG = (10.0, 20.0, 30.0, 40.0)
MIN_BINS_FUNCTIONAL = 3
_FAR_BELOW = -1.0e20  # heights outside the grid: never occlude


def cameras_from_views(views: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Kernel camera rows from views.

    ``views``: (..., 5) [east_m, north_m, up_m, azimuth_deg, elevation_deg]; a row with
    any NaN is an absent image. Returns ``cams`` (..., 12) = position, forward, right, up
    and ``valid`` (...,) bool.
    """
    views = np.asarray(views, dtype=np.float64)
    valid = np.all(np.isfinite(views), axis=-1)
    safe = np.where(valid[..., None], views, 0.0)
    fwd, right, up = camera_axes(np.radians(safe[..., 3]), np.radians(safe[..., 4]))
    cams = np.concatenate([safe[..., :3], fwd, right, up], axis=-1)
    return np.ascontiguousarray(cams), valid


@nb.njit(cache=True, fastmath=True)
def _footprint_hull(cam, tan_w, tan_h, rng, zmin, zmax, hull):
    """Convex hull (in place, counter-clockwise) of the camera's ground position and the
    points where its four corner rays cross the terrain's height slab [zmin, zmax].

    Returns the hull's vertex count, 0 when a corner ray never descends to ``zmin``
    (the footprint is then bounded by the range circle alone).
    """
    pts = np.empty((9, 2))
    pts[0, 0] = cam[0]
    pts[0, 1] = cam[1]
    k = 1
    for su in (-1.0, 1.0):
        for sv in (-1.0, 1.0):
            dx = cam[3] + su * tan_w * cam[6] + sv * tan_h * cam[9]
            dy = cam[4] + su * tan_w * cam[7] + sv * tan_h * cam[10]
            dz = cam[5] + su * tan_w * cam[8] + sv * tan_h * cam[11]
            if dz >= 0.0:
                return 0
            t0 = max((zmax - cam[2]) / dz, 0.0)
            t1 = (zmin - cam[2]) / dz
            for t in (t0, t1):
                pts[k, 0] = cam[0] + t * dx
                pts[k, 1] = cam[1] + t * dy
                k += 1
    # Andrew's monotone chain on 9 points (insertion sort by x, then y).
    for a in range(1, 9):
        x, y = pts[a, 0], pts[a, 1]
        b = a - 1
        while b >= 0 and (pts[b, 0] > x or (pts[b, 0] == x and pts[b, 1] > y)):
            pts[b + 1, 0] = pts[b, 0]
            pts[b + 1, 1] = pts[b, 1]
            b -= 1
        pts[b + 1, 0] = x
        pts[b + 1, 1] = y
    m = 0
    for rev in range(2):
        start = m
        for q in range(9):
            a = q if rev == 0 else 8 - q
            while m >= start + 2 and (
                    (hull[m - 1, 0] - hull[m - 2, 0]) * (pts[a, 1] - hull[m - 2, 1])
                    - (hull[m - 1, 1] - hull[m - 2, 1]) * (pts[a, 0] - hull[m - 2, 0])) <= 0.0:
                m -= 1
            hull[m, 0] = pts[a, 0]
            hull[m, 1] = pts[a, 1]
            m += 1
        m -= 1  # the last point of each chain starts the other
    return m


@nb.njit(cache=True, fastmath=True)
def _row_ranges(cam, tan_w, tan_h, rng, x0, y0, res, nx, ny, zmin, zmax, lo, hi, box):
    """Per grid row j, the cells lo[j]..hi[j] this camera may see (footprint hull of the
    frustum over the terrain's height slab and the camera's own cell, inside the range
    circle, one cell of margin). ``box`` gets [i0, i1, j0, j1]; False when empty.
    """
    cx, cy, cz = cam[0], cam[1], cam[2]
    if cz <= zmin:
        return False
    hull = np.empty((20, 2))
    m = _footprint_hull(cam, tan_w, tan_h, rng, zmin, zmax, hull)
    ya, yb = cy - rng, cy + rng
    if m > 0:
        hy0, hy1 = hull[0, 1], hull[0, 1]
        for a in range(1, m):
            hy0 = min(hy0, hull[a, 1])
            hy1 = max(hy1, hull[a, 1])
        ya, yb = max(ya, hy0), min(yb, hy1)
    j0 = max(int(math.floor((ya - y0) / res)) - 1, 0)
    j1 = min(int(math.ceil((yb - y0) / res)) + 1, ny - 1)
    i_min, i_max = nx, -1
    for j in range(j0, j1 + 1):
        y = y0 + j * res
        dy = y - cy
        half = rng * rng - dy * dy
        if half < 0.0:
            half = 0.0 if abs(dy) < rng + res else -1.0
        if half < 0.0:
            lo[j], hi[j] = 1, 0
            continue
        half = math.sqrt(half)
        xa, xb = cx - half, cx + half
        if m > 0:
            # The hull's x-extent on this row, from the edges that cross it (rows just
            # outside the hull take the extent of its nearest vertex row).
            ha, hb = np.inf, -np.inf
            yc = min(max(y, hy0), hy1)
            for a in range(m):
                b = a + 1 if a + 1 < m else 0
                ay, by = hull[a, 1], hull[b, 1]
                if (ay <= yc <= by) or (by <= yc <= ay):
                    if ay == by:
                        xs0, xs1 = hull[a, 0], hull[b, 0]
                    else:
                        t = (yc - ay) / (by - ay)
                        xs0 = xs1 = hull[a, 0] + t * (hull[b, 0] - hull[a, 0])
                    ha = min(ha, xs0, xs1)
                    hb = max(hb, xs0, xs1)
            xa, xb = max(xa, ha), min(xb, hb)
        ia = max(int(math.floor((xa - x0) / res)) - 1, 0)
        ib = min(int(math.ceil((xb - x0) / res)) + 1, nx - 1)
        lo[j], hi[j] = ia, ib
        if ia <= ib:
            i_min = min(i_min, ia)
            i_max = max(i_max, ib)
    if i_min > i_max:
        return False
    box[0], box[1], box[2], box[3] = i_min, i_max, j0, j1
    return True


@nb.njit(cache=True, fastmath=True)
def _row_bits(gj, ia, n, x0, y0, res, cam, height, normal, tan_w, tan_h, rng2, c0, c1, c2, c3,
              bits):
    """Mask bits of the n cells (gj, ia..ia+n-1) into ``bits[:n]``: 0 when outside the
    frustum or the range or facing away, else the seen bit (16) plus the angle-bin bit
    (1, 2, 4, 8; none beyond 40 degrees). Occlusion is the caller's. Branch-free, so
    that LLVM can vectorise it; normals are planes (3, ny, nx).
    """
    cx, cy, cz = cam[0], cam[1], cam[2]
    fx, fy, fz = cam[3], cam[4], cam[5]
    rx, ry, rz = cam[6], cam[7], cam[8]
    ux, uy, uz = cam[9], cam[10], cam[11]
    vy = y0 + gj * res - cy
    for c in range(n):
        i = ia + c
        vx = x0 + i * res - cx
        vz = height[gj, i] - cz
        depth = vx * fx + vy * fy + vz * fz
        xr = vx * rx + vy * ry + vz * rz
        yu = vx * ux + vy * uy + vz * uz
        d2 = vx * vx + vy * vy + vz * vz
        fac = -(vx * normal[0, gj, i] + vy * normal[1, gj, i] + vz * normal[2, gj, i])
        ok = ((depth > 0.0) & (abs(xr) <= tan_w * depth) & (abs(yu) <= tan_h * depth)
              & (d2 <= rng2) & (fac > 0.0))
        q = fac * fac
        v = np.int32(16)
        if q >= c3 * d2:
            v = np.int32(24)
        if q >= c2 * d2:
            v = np.int32(20)
        if q >= c1 * d2:
            v = np.int32(18)
        if q >= c0 * d2:
            v = np.int32(17)
        bits[c] = v if ok else np.int32(0)


@nb.njit(cache=True, inline="always")
def _merge_row(gj, ia, n, pidx, bits, keep, mask, count, with_count):
    """OR a row's bits into the per-point mask where the cell is a point (and visible).

    ``with_count``: 0 mask only; 1 also ``count[p] += 1``; 2 also append each point seen
    for the first time to the list ``count[1:]`` (``count[0]`` its length), so that a
    per-image pass can read and reset only the points it touched.
    """
    for c in range(n):
        b = bits[c]
        if b and keep[c]:
            p = pidx[gj, ia + c]
            if p >= 0:
                if with_count == 2 and mask[p] == 0:
                    k = count[0] + 1
                    count[k] = p
                    count[0] = k
                mask[p] |= np.uint8(b)
                if with_count == 1:
                    count[p] += 1


@nb.njit(cache=True, fastmath=True)
def _camera_pass(cam, camt, grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng, cos2, occlusion,
                 tol, scratch, mask, count, with_count):
    """Mark every terrain point this camera sees in ``mask`` (and ``count``).

    ``grid`` = (height, normal, pidx, height.T, normal.T, pidx.T): the transposed copies
    let the occlusion sweep run row by row in both halves (see :func:`_half_sweep`);
    ``camt`` is the camera with x and y swapped. ``scratch`` = (hbuf, hbuf_t, inv, lo, hi,
    lo_t, hi_t, bits, keep) per thread.
    """
    height, normal, pidx, height_t, normal_t, pidx_t = grid
    hbuf, hbuf_t, inv, lo, hi, lo_t, hi_t, bits, keep = scratch
    ny, nx = height.shape
    box = np.empty(4, dtype=np.int64)
    if not _row_ranges(cam, tan_w, tan_h, rng, x0, y0, res, nx, ny, zmin, zmax, lo, hi, box):
        return
    oi = int(round((cam[0] - x0) / res))
    oj = int(round((cam[1] - y0) / res))
    if 0 <= oi < nx and 0 <= oj < ny and cam[2] <= height[oj, oi]:
        return  # a camera under the terrain sees nothing
    c0, c1, c2, c3 = cos2[0], cos2[1], cos2[2], cos2[3]
    rng2 = rng * rng
    if occlusion:
        # Rows outward from the camera for cells with |dy| >= |dx|; the same on the
        # transposed grid (columns of the original) for |dx| > |dy|.
        _half_sweep(cam, oi, oj, box, lo, hi, height, normal, pidx, x0, y0, res, tan_w, tan_h,
                    rng2, c0, c1, c2, c3, tol, hbuf, inv, bits, keep, mask, count, with_count,
                    False)
        boxt = np.empty(4, dtype=np.int64)
        if _row_ranges(camt, tan_w, tan_h, rng, y0, x0, res, ny, nx, zmin, zmax, lo_t, hi_t,
                       boxt):
            _half_sweep(camt, oj, oi, boxt, lo_t, hi_t, height_t, normal_t, pidx_t, y0, x0,
                        res, tan_w, tan_h, rng2, c0, c1, c2, c3, tol, hbuf_t, inv, bits, keep,
                        mask, count, with_count, True)
        return
    keep[:] = True
    for gj in range(box[2], box[3] + 1):
        n = hi[gj] - lo[gj] + 1
        if n > 0:
            _row_bits(gj, lo[gj], n, x0, y0, res, cam, height, normal, tan_w, tan_h, rng2,
                      c0, c1, c2, c3, bits)
            _merge_row(gj, lo[gj], n, pidx, bits, keep, mask, count, with_count)


@nb.njit(cache=True, fastmath=True)
def _half_sweep(cam, oi, oj, box, lo, hi, height, normal, pidx, x0, y0, res, tan_w, tan_h,
                rng2, c0, c1, c2, c3, tol, hbuf, inv, bits, keep, mask, count, with_count,
                strict):
    """XDraw line-of-sight sweep over the cells with |dy| >= |dx| from the camera's cell
    (oi, oj), row by row outward (Franklin & Ray 1994).

    A cell's horizon height is interpolated on the previous row where the line of sight
    from the camera crosses it, and projected out from the camera; the cell is visible
    when it rises above it (within ``tol``). Each row depends only on the previous one,
    so the inner loop carries no dependency. ``hbuf`` holds the horizon heights over the
    box of the footprint rows and the camera's cell (padded by a column): no read needs
    a bounds check, and cells not visited keep "far below" and never occlude. With
    ``strict``, diagonal cells (|dy| == |dx|) are swept but not tested: the other half
    tests them.
    """
    bi0, bi1 = min(box[0], oi), max(box[1], oi)
    bj0, bj1 = min(box[2], oj), max(box[3], oj)
    bw = bi1 - bi0 + 2
    if (bj1 - bj0 + 1) * bw > hbuf.size:
        return
    hbuf[:(bj1 - bj0 + 1) * bw] = _FAR_BELOW
    cz = cam[2]
    rj0, rj1 = box[2], box[3]
    for half in range(2):
        sy = 1 if half == 0 else -1
        ja = max(oj, rj0) if sy > 0 else min(oj, rj1)
        nrows = (rj1 - ja + 1) if sy > 0 else (ja - rj0 + 1)
        for r in range(nrows):
            gj = ja + sy * r
            jj = abs(gj - oj)
            if jj == 0 and sy < 0:
                continue  # the camera's row belongs to the northern half
            ia = max(lo[gj], oi - jj)
            ib = min(hi[gj], oi + jj)
            n = ib - ia + 1
            if n <= 0:
                continue
            row = (gj - bj0) * bw - bi0
            prev = (gj - sy - bj0) * bw - bi0
            if jj <= 1:
                for c in range(n):
                    hbuf[row + ia + c] = height[gj, ia + c]
                    keep[c] = True
            else:
                f = (jj - 1) * inv[jj]
                g = jj * inv[jj - 1]
                for c in range(n):
                    gi = ia + c
                    col = oi + (gi - oi) * f
                    k0 = int(math.floor(col))
                    w = col - k0
                    ha = hbuf[prev + k0]
                    hprev = ha + w * (hbuf[prev + k0 + 1] - ha)
                    hproj = cz + (hprev - cz) * g
                    z = height[gj, gi]
                    hbuf[row + gi] = z if z > hproj else hproj
                    keep[c] = z >= hproj - tol
            if strict and jj > 0:
                if oi - jj >= ia:
                    keep[oi - jj - ia] = False
                if oi + jj <= ib:
                    keep[oi + jj - ia] = False
            _row_bits(gj, ia, n, x0, y0, res, cam, height, normal, tan_w, tan_h, rng2,
                      c0, c1, c2, c3, bits)
            _merge_row(gj, ia, n, pidx, bits, keep, mask, count, with_count)


@nb.njit(cache=True)
def _reciprocals(n):
    inv = np.zeros(n)
    for k in range(1, n):
        inv[k] = 1.0 / k
    return inv


@nb.njit(cache=True)
def _scratch(grid, hbuf_size):
    """Per-thread work arrays of the camera pass (see :func:`_camera_pass`)."""
    height = grid[0]
    ny, nx = height.shape
    side = int(math.sqrt(hbuf_size)) + 4
    return (np.empty(hbuf_size + 2 * side, dtype=np.float64),
            np.empty(hbuf_size + 2 * side, dtype=np.float64), _reciprocals(side),
            np.empty(ny, dtype=np.int64), np.empty(ny, dtype=np.int64),
            np.empty(nx, dtype=np.int64), np.empty(nx, dtype=np.int64),
            np.empty(max(nx, ny), dtype=np.int32), np.empty(max(nx, ny), dtype=np.bool_))


@nb.njit(cache=True)
def _plan_pass(cams, valid, grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng, cos2, occlusion,
               tol, scratch, mask, count, with_count):
    """Run every valid camera of one plan (n, 12) over ``mask`` (T,) and ``count`` (T,)."""
    camt = np.empty(12)
    for c in range(cams.shape[0]):
        if valid[c]:
            cam = cams[c]
            for k in range(4):
                camt[3 * k] = cam[3 * k + 1]
                camt[3 * k + 1] = cam[3 * k]
                camt[3 * k + 2] = cam[3 * k + 2]
            _camera_pass(cam, camt, grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng, cos2,
                         occlusion, tol, scratch, mask, count, with_count)


@nb.njit(cache=True)
def _summarise(mask):
    """(points seen, points functionally covered) of one plan's mask (T,)."""
    seen = 0
    functional = 0
    for p in range(mask.size):
        m = mask[p]
        if m & 16:
            seen += 1
            nbins = (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1) + ((m >> 3) & 1)
            if nbins >= 3:
                functional += 1
    return seen, functional


@nb.njit(cache=True, parallel=True)
def _population_kernel(cams, valid, grid, n_points, x0, y0, res, zmin, zmax, tan_w, tan_h, rng,
                       cos2, occlusion, tol, hbuf_size):
    """(seen, functional) point counts (P, 2) for a population of plans (P, n, 12)."""
    n_plans = cams.shape[0]
    out = np.zeros((n_plans, 2), dtype=np.int64)
    for q in nb.prange(n_plans):
        mask = np.zeros(n_points, dtype=np.uint8)
        count = np.zeros(1, dtype=np.uint16)
        scratch = _scratch(grid, hbuf_size)
        _plan_pass(cams[q], valid[q], grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng, cos2,
                   occlusion, tol, scratch, mask, count, 0)
        s, f = _summarise(mask)
        out[q, 0] = s
        out[q, 1] = f
    return out


@nb.njit(cache=True)
def _detail_kernel(cams, valid, grid, n_points, x0, y0, res, zmin, zmax, tan_w, tan_h, rng,
                   cos2, occlusion, tol, hbuf_size):
    """Per-point mask (T,) uint8 and image count (T,) uint16 of one plan (n, 12)."""
    mask = np.zeros(n_points, dtype=np.uint8)
    count = np.zeros(n_points, dtype=np.uint16)
    scratch = _scratch(grid, hbuf_size)
    _plan_pass(cams, valid, grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng, cos2, occlusion,
               tol, scratch, mask, count, 1)
    return mask, count


def cos2_bin_edges() -> np.ndarray:
    """Squared cosines of the angle-bin upper edges (4,), as the kernels compare them."""
    return np.cos(np.radians(np.array(BIN_EDGES_DEG))) ** 2
