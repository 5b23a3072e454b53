"""Dense reconstruction on the CPU: OpenCV semi-global matching, fused by depth consistency.

COLMAP's PatchMatch stereo needs CUDA. Without it, each photo (the *reference*) is paired
with its best neighbours — the photos that see most of what it sees, at a triangulation
angle between ``min_angle_deg`` and ``max_angle_deg`` — and for each pair:

1. the pair is rectified from the estimated poses (``cv2.stereoRectify``; a pair displaced
   mostly vertically in the image is rectified vertically and transposed, a pair whose
   second camera lies on the "left" is mirrored, so semi-global matching always searches
   positive disparities along rows);
2. ``cv2.StereoSGBM`` gives a disparity map (left-right checked, uniqueness-filtered),
   its search range from the scene's depth range (the sparse points);
3. every matched pixel is triangulated (depth = |P2 baseline term| / disparity) and
   re-projected into the reference photo: one depth map per pair, z-buffered.

Fusion: a reference pixel is kept where at least ``min_consistent`` of its pairs agree on
its depth within ``depth_tolerance`` (relative) of their median — the same point seen from
three or more photos; the kept depth is the mean of the agreeing pairs. Every
``stride_px``-th pixel is back-projected to the world: one cloud over all references.

Poses are ``R_cam_from_world`` (n, 3, 3) and ``centre`` (n, 3) in any frame (COLMAP's own
after incremental mapping); the cloud comes out in that frame. Pinhole, no distortion
(the rendered photos have none). OpenCV is imported only here.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np


SGBM_MODES = {"sgbm": 0, "hh": 1, "3way": 2, "hh4": 3}  # cv2.STEREO_SGBM_MODE_*


@dataclass(frozen=True)
class DenseOptions:
    """Neighbour choice, matching and fusion settings (defaults for rendered photos)."""

    max_neighbours: int = 6        # 4 left the optimised plan of case 2 at 78.6 % (86.2 with 6)
    min_angle_deg: float = 4.0
    max_angle_deg: float = 40.0
    min_overlap: float = 0.3       # share of the reference's scene points the neighbour sees
    block_size_px: int = 5
    uniqueness_ratio: int = 10
    lr_max_diff_px: int = 1
    max_disparities: int = 512
    depth_tolerance: float = 0.01  # relative depth agreement between pairs
    min_consistent: int = 2        # pairs that must agree (>= 3 photos see the point)
    stride_px: int = 3             # every 3rd pixel: points 3 GSD apart, within the 5-GSD completeness radius
    depth_margin: float = 0.15     # the pair's depth search: co-visible sparse depths -+15 %
    mode: str = "3way"             # cv2 SGBM mode: "3way" (fast, parallel) or "sgbm" (5 paths)
    downscale: int = 1             # match at 1/downscale of the photos' pixels per side

    def __post_init__(self) -> None:
        from reconstruction.errors import DenseOptionsError
        if self.mode not in SGBM_MODES:
            raise DenseOptionsError(f"dense mode {self.mode!r}: use one of {', '.join(SGBM_MODES)}")
        for name in ("downscale", "stride_px", "max_neighbours", "min_consistent"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 1:
                raise DenseOptionsError(f"dense {name} = {v!r}: an integer >= 1")
        if not 0.0 <= self.depth_margin < 1.0:
            raise DenseOptionsError(f"dense depth_margin = {self.depth_margin!r}: in [0, 1)")


@dataclass(frozen=True, eq=False)
class DenseCloud:
    """Fused points (k, 3) in the poses' frame; pairs matched; seconds."""

    points: np.ndarray
    n_pairs: int
    n_references: int
    seconds: float


def camera_matrix(focal_px: float, cx_px: float, cy_px: float) -> np.ndarray:
    return np.array([[focal_px, 0.0, cx_px], [0.0, focal_px, cy_px], [0.0, 0.0, 1.0]])


def _visible(points: np.ndarray, K: np.ndarray, R: np.ndarray, C: np.ndarray,
             size: tuple[int, int]) -> np.ndarray:
    """(n, k) bool: point k in front of camera n and inside its frame."""
    cam = np.einsum("nij,nkj->nki", R, points[None] - C[:, None])
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * cam[..., 0] / z + K[0, 2]
        v = K[1, 1] * cam[..., 1] / z + K[1, 2]
    w, h = size
    return (z > 0) & (u >= 0) & (u < w) & (v >= 0) & (v < h)


def choose_neighbours(K: np.ndarray, R: np.ndarray, C: np.ndarray, size: tuple[int, int],
                      scene_points: np.ndarray, options: DenseOptions = DenseOptions(),
                      visible: np.ndarray | None = None) -> list[list[int]]:
    """For each photo, up to ``max_neighbours`` partners, best first.

    Score: shared scene points x a triangulation-angle weight that is 1 from 10 to 30
    degrees and falls off linearly to 0 at ``min_angle_deg`` / ``max_angle_deg``.
    """
    vis = (_visible(scene_points, K, R, C, size) if visible is None else visible
           ).astype(np.float32)
    shared = vis @ vis.T
    own = np.maximum(vis.sum(axis=1), 1.0)
    out = []
    for i in range(len(C)):
        scored = []
        for j in range(len(C)):
            if j == i or shared[i, j] < options.min_overlap * own[i]:
                continue
            common = scene_points[(vis[i] > 0) & (vis[j] > 0)]
            p = np.median(common, axis=0)
            a, b = p - C[i], p - C[j]
            ang = math.degrees(math.acos(np.clip(a @ b / (np.linalg.norm(a) *
                                                          np.linalg.norm(b)), -1, 1)))
            w = np.interp(ang, [options.min_angle_deg, 10.0, 30.0, options.max_angle_deg],
                          [0.0, 1.0, 1.0, 0.0])
            if w > 0:
                scored.append((shared[i, j] / own[i] * w, j))
        out.append([j for _, j in sorted(scored, reverse=True)[:options.max_neighbours]])
    return out


def pair_depth(img_ref: np.ndarray, img_other: np.ndarray, K: np.ndarray,
               R_ref: np.ndarray, C_ref: np.ndarray, R_other: np.ndarray,
               C_other: np.ndarray, depth_range_m: tuple[float, float],
               options: DenseOptions = DenseOptions()) -> np.ndarray:
    """Depth map (h, w) float32 of the reference photo from one pair (NaN where unmatched).

    ``img_*``: grey uint8 (h, w). Depth is along the reference camera's optical axis.
    """
    import cv2
    h, w = img_ref.shape
    R_rel = R_other @ R_ref.T
    t_rel = R_other @ (C_ref - C_other)
    no_dist = np.zeros(5)
    R1, R2, P1, P2, _, _, _ = cv2.stereoRectify(K, no_dist, K, no_dist, (w, h), R_rel,
                                                t_rel.reshape(3, 1),
                                                flags=cv2.CALIB_ZERO_DISPARITY, alpha=-1)
    vertical = abs(P2[1, 3]) > abs(P2[0, 3])
    axis = 1 if vertical else 0
    bf = P2[axis, 3]  # baseline x focal, signed
    f = P1[0, 0]
    maps1 = cv2.initUndistortRectifyMap(K, no_dist, R1, P1, (w, h), cv2.CV_32FC1)
    maps2 = cv2.initUndistortRectifyMap(K, no_dist, R2, P2, (w, h), cv2.CV_32FC1)
    a = cv2.remap(img_ref, *maps1, cv2.INTER_LINEAR, borderValue=0)
    b = cv2.remap(img_other, *maps2, cv2.INTER_LINEAR, borderValue=0)
    valid_a = cv2.remap(np.full((h, w), 255, np.uint8), *maps1, cv2.INTER_NEAREST,
                        borderValue=0) > 0
    if vertical:
        a, b, valid_a = a.T.copy(), b.T.copy(), valid_a.T.copy()
    flip = bf > 0  # the second camera on the "left": mirror so disparities are positive
    if flip:
        a, b, valid_a = a[:, ::-1].copy(), b[:, ::-1].copy(), valid_a[:, ::-1].copy()
    z_lo, z_hi = depth_range_m
    d_min = max(0, int(math.floor(abs(bf) / z_hi)) - 2)
    d_max = int(math.ceil(abs(bf) / z_lo)) + 2
    num = min(options.max_disparities, max(16, int(math.ceil((d_max - d_min) / 16)) * 16))
    bs = options.block_size_px
    # SGBM needs the search to fit in the (rectified) row: a pair whose disparities exceed
    # the image width (a wide baseline at close range) matches a shorter range, or nothing.
    room = a.shape[1] - d_min - bs // 2 - 1
    if room < 16:
        return np.full((h, w), np.nan, np.float32)
    num = min(num, room // 16 * 16)
    sgbm = cv2.StereoSGBM_create(minDisparity=d_min, numDisparities=num, blockSize=bs,
                                 P1=8 * bs * bs, P2=32 * bs * bs,
                                 disp12MaxDiff=options.lr_max_diff_px,
                                 uniquenessRatio=options.uniqueness_ratio,
                                 speckleWindowSize=100, speckleRange=2,
                                 mode=SGBM_MODES[options.mode])
    disp = sgbm.compute(a, b).astype(np.float32) / 16.0
    ok = (disp > d_min) & valid_a
    if flip:
        disp, ok = disp[:, ::-1], ok[:, ::-1]
    if vertical:
        disp, ok = disp.T, ok.T
    rows, cols = np.nonzero(ok)
    z = abs(bf) / disp[rows, cols]
    # Rectified reference camera: pixel (x, y) = P1 [X; 1]; back to the reference camera.
    x_r = np.column_stack([(cols - P1[0, 2]) / f * z, (rows - P1[1, 2]) / P1[1, 1] * z, z])
    x_c = x_r @ R1  # R1.T applied to each row: rectified -> reference camera frame
    depth = np.full((h, w), np.inf, np.float32)
    front = x_c[:, 2] > 0
    x_c = x_c[front]
    u = np.rint(K[0, 0] * x_c[:, 0] / x_c[:, 2] + K[0, 2]).astype(np.int64)
    v = np.rint(K[1, 1] * x_c[:, 1] / x_c[:, 2] + K[1, 2]).astype(np.int64)
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    np.minimum.at(depth, (v[inside], u[inside]), x_c[inside, 2].astype(np.float32))
    depth[~np.isfinite(depth)] = np.nan
    return depth


def _median_finite(depths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel the median of the finite values of ``depths`` (m, h, w) and their count
    (NaN where none): one sort along the few maps (NaN sorts last), cheaper than
    ``np.nanmedian``'s masked arrays by an order of magnitude."""
    s = np.sort(depths, axis=0)
    k = np.isfinite(depths).sum(axis=0)
    lo = np.take_along_axis(s, np.maximum((k - 1) // 2, 0)[None], axis=0)[0]
    hi = np.take_along_axis(s, (k // 2)[None].clip(max=len(depths) - 1), axis=0)[0]
    return np.where(k > 0, 0.5 * (lo + hi), np.nan), k


def fuse(depths: np.ndarray, options: DenseOptions = DenseOptions()) -> np.ndarray:
    """(m, h, w) depth maps of one reference -> (h, w) fused depth, NaN where < min_consistent agree."""
    med, _ = _median_finite(depths)
    with np.errstate(invalid="ignore"):
        agree = np.abs(depths - med) <= options.depth_tolerance * med  # NaN: False
    n = agree.sum(axis=0)
    mean = np.where(agree, depths, 0.0).sum(axis=0) / np.maximum(n, 1)
    return np.where(n >= options.min_consistent, mean, np.nan).astype(np.float32)


def backproject(depth: np.ndarray, K: np.ndarray, R: np.ndarray, C: np.ndarray,
                stride_px: int = 1) -> np.ndarray:
    """World points (k, 3) of the finite pixels of ``depth`` (h, w), every stride-th pixel."""
    d = depth[::stride_px, ::stride_px]
    rows, cols = np.nonzero(np.isfinite(d))
    z = d[rows, cols].astype(np.float64)
    u, v = cols * stride_px, rows * stride_px
    x_c = np.column_stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z])
    return x_c @ R + C  # R.T x + C for each row


def _depth_range(depth_i: np.ndarray, seen: np.ndarray, margin: float
                 ) -> tuple[float, float] | None:
    """The pair's depth search range: the 1st-99th percentile of the sparse points'
    depths in the reference (those both photos see) widened by ``margin``; None when no
    point is in front."""
    z = depth_i[seen & (depth_i > 0)]
    if len(z) == 0:
        return None
    return ((1.0 - margin) * float(np.percentile(z, 1)),
            (1.0 + margin) * float(np.percentile(z, 99)))


def _scaled(images: list[np.ndarray], K: np.ndarray, factor: int
            ) -> tuple[list[np.ndarray], np.ndarray]:
    """The photos and intrinsics at 1/``factor`` of the pixels per side (area-averaged)."""
    if factor <= 1:
        return images, K
    import cv2
    h, w = images[0].shape
    size = (w // factor, h // factor)
    small = [cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in images]
    Ks = K.copy()
    Ks[0, 0], Ks[1, 1] = K[0, 0] * size[0] / w, K[1, 1] * size[1] / h
    Ks[0, 2], Ks[1, 2] = K[0, 2] * size[0] / w, K[1, 2] * size[1] / h
    return small, Ks


def dense_cloud(images: list[np.ndarray], K: np.ndarray, R_cam_from_world: np.ndarray,
                centres: np.ndarray, scene_points: np.ndarray,
                options: DenseOptions = DenseOptions()) -> DenseCloud:
    """The fused cloud of grey photos (each (h, w) uint8) at the given poses.

    ``scene_points`` (k, 3): points known to be on the scene (the sparse cloud) for the
    neighbour choice and each pair's depth range (the points both photos see: a
    reference's whole scene spans far more depth than one overlap, and SGBM's cost grows
    with the disparities searched).
    """
    t0 = time.perf_counter()
    R = np.asarray(R_cam_from_world, float).reshape(-1, 3, 3)
    C = np.asarray(centres, float).reshape(-1, 3)
    images, K = _scaled(images, K, options.downscale)
    h, w = images[0].shape
    vis = _visible(scene_points, K, R, C, (w, h))
    neighbours = choose_neighbours(K, R, C, (w, h), scene_points, options, vis)
    depth_all = np.einsum("nij,nkj->nki", R, scene_points[None] - C[:, None])[..., 2]
    pts, n_pairs, n_refs = [], 0, 0
    for i, nb in enumerate(neighbours):
        if len(nb) < options.min_consistent:
            continue
        maps = []
        for j in nb:
            z_range = _depth_range(depth_all[i], vis[i] & vis[j], options.depth_margin)
            if z_range is not None:
                maps.append(pair_depth(images[i], images[j], K, R[i], C[i], R[j], C[j],
                                       z_range, options))
        if len(maps) < options.min_consistent:
            continue
        n_pairs += len(maps)
        n_refs += 1
        pts.append(backproject(fuse(np.stack(maps), options), K, R[i], C[i],
                               options.stride_px))
    points = np.concatenate(pts) if pts else np.zeros((0, 3))
    return DenseCloud(points, n_pairs, n_refs, time.perf_counter() - t0)
