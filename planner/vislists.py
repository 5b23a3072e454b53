"""Per-image visibility lists and the incremental plan state (numba).

A plan's score only depends on, per terrain point, which angle bins its images reach.
Keeping per bin the number of images that reach it, (T, 5), lets a plan change one
image at the cost of that image's own pass and its list of points, not a whole plan:
the local refinement of the optimiser (:class:`planner.ga.Refiner`) is built on it. The
lists come from the exact kernel's camera pass (:mod:`planner.visibility`).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from planner.visibility import MIN_BINS_FUNCTIONAL, _camera_pass, _row_ranges, _scratch


@nb.njit(cache=True)
def _cell_bound(cam, camt, x0, y0, res, nx, ny, zmin, zmax, tan_w, tan_h, rng, lo, hi, lo_t,
                hi_t):
    """An upper bound on the points one camera pass can list: the cells of its row
    ranges in both sweep halves (each tested cell lies in one of them)."""
    box = np.empty(4, dtype=np.int64)
    total = 0
    if _row_ranges(cam, tan_w, tan_h, rng, x0, y0, res, nx, ny, zmin, zmax, lo, hi, box):
        for j in range(box[2], box[3] + 1):
            total += max(hi[j] - lo[j] + 1, 0)
    if _row_ranges(camt, tan_w, tan_h, rng, y0, x0, res, ny, nx, zmin, zmax, lo_t, hi_t, box):
        for j in range(box[2], box[3] + 1):
            total += max(hi_t[j] - lo_t[j] + 1, 0)
    return total


@nb.njit(cache=True)
def _swap_xy(cam, camt):
    for k in range(4):
        camt[3 * k] = cam[3 * k + 1]
        camt[3 * k + 1] = cam[3 * k]
        camt[3 * k + 2] = cam[3 * k + 2]


@nb.njit(cache=True)
def _list_bounds_kernel(cams, valid, grid, n_points, x0, y0, res, zmin, zmax, tan_w, tan_h,
                        rng, cos2, occlusion, tol, hbuf_size):
    """Per image (m,), the list-length bound of :func:`_cell_bound` (0 when absent).
    Serial: it is a few row ranges per image, cheaper than starting the threads."""
    ny, nx = grid[0].shape
    m = cams.shape[0]
    out = np.zeros(m, dtype=np.int64)
    camt = np.empty(12)
    lo, hi = np.empty(ny, np.int64), np.empty(ny, np.int64)
    lo_t, hi_t = np.empty(nx, np.int64), np.empty(nx, np.int64)
    for c in range(m):
        if valid[c]:
            _swap_xy(cams[c], camt)
            out[c] = min(_cell_bound(cams[c], camt, x0, y0, res, nx, ny, zmin, zmax, tan_w,
                                     tan_h, rng, lo, hi, lo_t, hi_t), n_points)
    return out


@nb.njit(cache=True, parallel=True)
def _image_lists_kernel(cams, valid, offsets, n_chunks, grid, n_points, x0, y0, res, zmin, zmax,
                        tan_w, tan_h, rng, cos2, occlusion, tol, hbuf_size):
    """Each image's visible points and their mask bits, image c in ``[offsets[c],
    offsets[c] + length[c])`` of the returned ``idx`` (int32) and ``bits`` (uint8).

    ``offsets`` (m + 1,) come from the bounds of :func:`_list_bounds_kernel`. Images are
    split into ``n_chunks`` chunks (one per thread); each chunk keeps one zeroed mask and
    resets only the points it touched, so no pass pays for the whole terrain.
    """
    m = cams.shape[0]
    idx = np.empty(offsets[m], dtype=np.int32)
    bits = np.empty(offsets[m], dtype=np.uint8)
    length = np.zeros(m, dtype=np.int64)
    for t in nb.prange(n_chunks):
        mask = np.zeros(n_points, dtype=np.uint8)
        scratch = _scratch(grid, hbuf_size)
        camt = np.empty(12)
        for c in range(t, m, n_chunks):
            if not valid[c]:
                continue
            buf = np.empty(offsets[c + 1] - offsets[c] + 1, dtype=np.int32)
            buf[0] = 0
            _swap_xy(cams[c], camt)
            _camera_pass(cams[c], camt, grid, x0, y0, res, zmin, zmax, tan_w, tan_h, rng,
                         cos2, occlusion, tol, scratch, mask, buf, mask, buf, 2)
            k = buf[0]
            o = offsets[c]
            for e in range(k):
                p = buf[e + 1]
                idx[o + e] = p
                bits[o + e] = mask[p]
                mask[p] = 0
            length[c] = k
    return idx, bits, length


@nb.njit(cache=True, inline="always")
def _bin_of(b):
    """Angle bin 0-3 of a mask byte's single bin bit, -1 when it has none (> 40 deg)."""
    if b & 1:
        return 0
    if b & 2:
        return 1
    if b & 4:
        return 2
    if b & 8:
        return 3
    return -1


@nb.njit(cache=True)
def _state_apply(idx, bits, sign, bins, seen):
    """Add (``sign`` 1) or remove (-1) one image's list from a plan state: ``bins``
    (T, 5) int32, images per angle bin in columns 0-3 and the bins reached in column 4,
    ``seen`` (T,) int32 images per point. Returns the change in (points seen, points
    functionally covered). Only a bin that becomes empty or non-empty touches the
    functional count, which most entries of a well-covered plan do not."""
    d_seen = 0
    d_func = 0
    for e in range(idx.size):
        p = idx[e]
        s0 = seen[p]
        seen[p] = s0 + sign
        d_seen += (s0 + sign > 0) - (s0 > 0)
        k = _bin_of(bits[e])
        if k >= 0:
            c = bins[p, k]
            bins[p, k] = c + sign
            if (c == 0) != (c + sign == 0):
                nb0 = bins[p, 4]
                nb1 = nb0 + sign
                bins[p, 4] = nb1
                d_func += (nb1 >= MIN_BINS_FUNCTIONAL) - (nb0 >= MIN_BINS_FUNCTIONAL)
    return d_seen, d_func


@nb.njit(cache=True)
def _state_gain(idx, bits, bins, seen):
    """What adding one image's list would change, (points seen, points functionally
    covered), without changing the state (each point is in a list once)."""
    d_seen = 0
    d_func = 0
    for e in range(idx.size):
        p = idx[e]
        d_seen += seen[p] == 0
        k = _bin_of(bits[e])
        if k >= 0 and bins[p, k] == 0:
            d_func += bins[p, 4] + 1 == MIN_BINS_FUNCTIONAL
    return d_seen, d_func


@nb.njit(cache=True)
def _accept_moves(order, o_idx, o_bits, o_off, o_len, n_idx, n_bits, n_off, n_len, bins, seen,
                  w_cov, w_func):
    """Image by image in ``order``, swap the old list for the new one in the plan state
    (``bins``, ``seen``) when that raises the fitness (weights per point): the old list
    is taken out, the new one's gain read without writing, then either the new one or
    the old one goes in (three list passes either way). Returns (accepted (m,) bool,
    change in points seen, change in points functionally covered)."""
    accepted = np.zeros(o_off.size, dtype=np.bool_)
    d_seen = 0
    d_func = 0
    for i in order:
        a0, a1 = o_off[i], o_off[i] + o_len[i]
        b0, b1 = n_off[i], n_off[i] + n_len[i]
        s1, f1 = _state_apply(o_idx[a0:a1], o_bits[a0:a1], -1, bins, seen)
        s2, f2 = _state_gain(n_idx[b0:b1], n_bits[b0:b1], bins, seen)
        if w_cov * (s1 + s2) + w_func * (f1 + f2) > 0.0:
            _state_apply(n_idx[b0:b1], n_bits[b0:b1], 1, bins, seen)
            accepted[i] = True
            d_seen += s1 + s2
            d_func += f1 + f2
        else:
            _state_apply(o_idx[a0:a1], o_bits[a0:a1], 1, bins, seen)
    return accepted, d_seen, d_func


@nb.njit(cache=True)
def _take_lists(accepted, o_idx, o_bits, o_off, o_len, n_idx, n_bits, n_off, n_len):
    """One packed set of lists: image i's new list where ``accepted[i]``, else its old."""
    m = accepted.size
    off = np.zeros(m, dtype=np.int64)
    length = np.zeros(m, dtype=np.int64)
    total = 0
    for i in range(m):
        length[i] = n_len[i] if accepted[i] else o_len[i]
        off[i] = total
        total += length[i]
    idx = np.empty(total, dtype=np.int32)
    bits = np.empty(total, dtype=np.uint8)
    for i in range(m):
        src_i, src_b = (n_idx, n_bits) if accepted[i] else (o_idx, o_bits)
        s0 = n_off[i] if accepted[i] else o_off[i]
        for e in range(length[i]):
            idx[off[i] + e] = src_i[s0 + e]
            bits[off[i] + e] = src_b[s0 + e]
    return idx, bits, off, length


@nb.njit(cache=True)
def _pack(idx, bits, offsets, length):
    """The lists of :func:`_image_lists_kernel` moved together (no gaps), with their new
    offsets: what is kept between calls is then only what the images see."""
    m = length.size
    off = np.zeros(m, dtype=np.int64)
    total = 0
    for i in range(m):
        off[i] = total
        total += length[i]
    out_i = np.empty(total, dtype=np.int32)
    out_b = np.empty(total, dtype=np.uint8)
    for i in range(m):
        for e in range(length[i]):
            out_i[off[i] + e] = idx[offsets[i] + e]
            out_b[off[i] + e] = bits[offsets[i] + e]
    return out_i, out_b, off
