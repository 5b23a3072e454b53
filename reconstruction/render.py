"""Ground truth and a simulated camera: what a photo from a pose would show.

The truth is a height grid at full DEM resolution with fine fractal relief added (as the
paper did, so that structure-from-motion finds features) and an albedo: procedural
multi-octave 3D value noise by default, or an orthophoto grid with procedural detail
below its resolution.

:func:`render` rasterises the truth's triangle mesh into each camera with a z-buffer
(so terrain occludes itself), shades it Lambertian under a sun, and adds sensor noise.
The albedo is evaluated per pixel at the visible world point, with the octaves finer
than the pixel's footprint faded out (no aliasing in oblique views).

Cameras follow COLMAP's convention: ``R_cam_from_world`` (n, 3, 3) rows are the image
+x (right), +y (down) and the optical axis, in the local ENU frame; the camera centre
``centre_enu_m`` (n, 3). Pixel (0, 0)'s centre is at (0.5, 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from planner.camera import Camera, camera_axes
from reconstruction.errors import RenderError
from reconstruction.truth import Truth

SKY_DN = 210.0


# --- cameras ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics of the rendered images (square pixels, no skew)."""

    width_px: int
    height_px: int
    focal_px: float
    cx_px: float
    cy_px: float


def intrinsics_for(camera: Camera, scale: float = 0.25) -> Intrinsics:
    """The site camera at ``scale`` of its pixel count per side, same field of view."""
    if not 0 < scale <= 1:
        raise RenderError(f"render scale = {scale!r}: must be in (0, 1]")
    w = max(16, int(round(camera.image_width_px * scale)))
    h = max(16, int(round(camera.image_height_px * scale)))
    f = camera.focal_length_px * w / camera.image_width_px
    return Intrinsics(w, h, f, w / 2.0, h / 2.0)


def rotation_cam_from_world(azimuth_deg, elevation_deg, roll_deg=None) -> np.ndarray:
    """(n, 3, 3) COLMAP rotations for compass azimuth, elevation (-90 nadir) and roll.

    Roll turns the image clockwise about the optical axis (positive: right side down).
    """
    az = np.radians(np.atleast_1d(np.asarray(azimuth_deg, float)))
    el = np.radians(np.atleast_1d(np.asarray(elevation_deg, float)))
    fwd, right, up = camera_axes(az, el)
    if roll_deg is not None:
        r = np.radians(np.atleast_1d(np.asarray(roll_deg, float)))[:, None]
        right, up = (np.cos(r) * right - np.sin(r) * up, np.sin(r) * right + np.cos(r) * up)
    return np.stack([right, -up, fwd], axis=1)


# --- kernels ----------------------------------------------------------------------------
@nb.njit(cache=True, inline="always")
def _hash3(i: int, j: int, k: int, seed: int) -> float:
    h = (i * 374761393 + j * 668265263 + k * 1274126177 + seed * 1442695041) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFFFF) / 16777216.0


@nb.njit(cache=True)
def _value_noise3(x: float, y: float, z: float, seed: int) -> float:
    xi, yi, zi = math.floor(x), math.floor(y), math.floor(z)
    fx, fy, fz = x - xi, y - yi, z - zi
    ux, uy, uz = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy), fz * fz * (3 - 2 * fz)
    i, j, k = int(xi), int(yi), int(zi)
    c000 = _hash3(i, j, k, seed)
    c100 = _hash3(i + 1, j, k, seed)
    c010 = _hash3(i, j + 1, k, seed)
    c110 = _hash3(i + 1, j + 1, k, seed)
    c001 = _hash3(i, j, k + 1, seed)
    c101 = _hash3(i + 1, j, k + 1, seed)
    c011 = _hash3(i, j + 1, k + 1, seed)
    c111 = _hash3(i + 1, j + 1, k + 1, seed)
    a = c000 + ux * (c100 - c000)
    b = c010 + ux * (c110 - c010)
    c = c001 + ux * (c101 - c001)
    d = c011 + ux * (c111 - c011)
    e = a + uy * (b - a)
    f = c + uy * (d - c)
    return e + uz * (f - e)


@nb.njit(cache=True)
def _albedo(x: float, y: float, z: float, footprint_m: float, seed: int,
            base: float) -> float:
    """Multi-octave value noise, 16 m down to the pixel's footprint, mean ``base``."""
    total = 0.0
    amp = 0.5
    wl = 16.0
    for octave in range(12):
        if wl < 1.5 * footprint_m:
            # fade the octave in between 1.5 and 3 footprints, drop it below
            break
        w = min(1.0, (wl - 1.5 * footprint_m) / (1.5 * footprint_m))
        total += w * amp * (_value_noise3(x / wl, y / wl, z / wl, seed + octave) - 0.5)
        amp *= 0.72
        wl *= 0.5
    return min(1.0, max(0.02, base + 1.1 * total))


NEAR_M = 0.5  # vertices closer to the camera than this are not drawn


@nb.njit(cache=True)
def _project_grid(h, x0, y0, res, C, R, f, cx, cy):
    """Pixel coordinates (U, V) and depth Z of every grid vertex in one camera."""
    ny, nx = h.shape
    U = np.empty((ny, nx))
    V = np.empty((ny, nx))
    Z = np.empty((ny, nx))
    for j in range(ny):
        for i in range(nx):
            dx = x0 + i * res - C[0]
            dy = y0 + j * res - C[1]
            dz = h[j, i] - C[2]
            pz = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
            Z[j, i] = pz
            if pz > NEAR_M:
                U[j, i] = f * (R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz) / pz + cx
                V[j, i] = f * (R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz) / pz + cy
    return U, V, Z


@nb.njit(cache=True)
def _shade_pixels(depth, wx, wy, wz, shade, f, seed, ortho, ox0, oy0, ores, out):
    """Each pixel's DN: sky, or the albedo at its world point times its triangle's shade."""
    H, W = depth.shape
    has_ortho = ortho.shape[0] > 1
    my, mx = ortho.shape
    for v in range(H):
        for u in range(W):
            if not np.isfinite(depth[v, u]):
                out[v, u] = SKY_DN
                continue
            foot = depth[v, u] / f
            base = 0.5
            if has_ortho:
                fi = (wx[v, u] - ox0) / ores
                fj = (wy[v, u] - oy0) / ores
                i0 = min(max(int(math.floor(fi)), 0), mx - 2)
                j0 = min(max(int(math.floor(fj)), 0), my - 2)
                ti = min(max(fi - i0, 0.0), 1.0)
                tj = min(max(fj - j0, 0.0), 1.0)
                base = ((1 - ti) * (1 - tj) * ortho[j0, i0] + ti * (1 - tj) * ortho[j0, i0 + 1]
                        + (1 - ti) * tj * ortho[j0 + 1, i0] + ti * tj * ortho[j0 + 1, i0 + 1])
                foot = max(foot, 0.0)
            a = _albedo(wx[v, u], wy[v, u], wz[v, u], foot, seed, base)
            out[v, u] = 255.0 * a * shade[v, u]


@nb.njit(cache=True)
def _render_one(h, x0, y0, res, C, R, f, cx, cy, W, H, sun, ambient, seed, ortho, ox0,
                oy0, ores, out):
    ny, nx = h.shape
    near = NEAR_M
    U, V, Z = _project_grid(h, x0, y0, res, C, R, f, cx, cy)
    depth = np.full((H, W), np.inf)
    wx = np.zeros((H, W))
    wy = np.zeros((H, W))
    wz = np.zeros((H, W))
    shade = np.zeros((H, W))
    tri = np.empty((3, 2), np.int64)
    for j in range(ny - 1):
        for i in range(nx - 1):
            for t in range(2):
                if t == 0:
                    tri[0, 0], tri[0, 1] = j, i
                    tri[1, 0], tri[1, 1] = j, i + 1
                    tri[2, 0], tri[2, 1] = j + 1, i + 1
                else:
                    tri[0, 0], tri[0, 1] = j, i
                    tri[1, 0], tri[1, 1] = j + 1, i + 1
                    tri[2, 0], tri[2, 1] = j + 1, i
                ja, ia = tri[0, 0], tri[0, 1]
                jb, ib = tri[1, 0], tri[1, 1]
                jc, ic = tri[2, 0], tri[2, 1]
                za, zb, zc = Z[ja, ia], Z[jb, ib], Z[jc, ic]
                if za <= near or zb <= near or zc <= near:
                    continue
                ua, va = U[ja, ia], V[ja, ia]
                ub, vb = U[jb, ib], V[jb, ib]
                uc, vc = U[jc, ic], V[jc, ic]
                umin = max(0, int(math.floor(min(ua, ub, uc) - 0.5)))
                umax = min(W - 1, int(math.ceil(max(ua, ub, uc) - 0.5)))
                vmin = max(0, int(math.floor(min(va, vb, vc) - 0.5)))
                vmax = min(H - 1, int(math.ceil(max(va, vb, vc) - 0.5)))
                if umin > umax or vmin > vmax:
                    continue
                area = (ub - ua) * (vc - va) - (vb - va) * (uc - ua)
                if abs(area) < 1e-12:
                    continue
                # the triangle's world corners and its normal (for shading)
                xa, ya, ha = x0 + ia * res, y0 + ja * res, h[ja, ia]
                xb, yb, hb = x0 + ib * res, y0 + jb * res, h[jb, ib]
                xc, yc, hc = x0 + ic * res, y0 + jc * res, h[jc, ic]
                e1x, e1y, e1z = xb - xa, yb - ya, hb - ha
                e2x, e2y, e2z = xc - xa, yc - ya, hc - ha
                nxx = e1y * e2z - e1z * e2y
                nyy = e1z * e2x - e1x * e2z
                nzz = e1x * e2y - e1y * e2x
                nn = math.sqrt(nxx * nxx + nyy * nyy + nzz * nzz)
                if nzz < 0:
                    nn = -nn
                lam = (nxx * sun[0] + nyy * sun[1] + nzz * sun[2]) / nn
                s = ambient + (1.0 - ambient) * max(0.0, lam)
                for v in range(vmin, vmax + 1):
                    py = v + 0.5
                    for u in range(umin, umax + 1):
                        px = u + 0.5
                        w0 = ((ub - px) * (vc - py) - (vb - py) * (uc - px)) / area
                        w1 = ((uc - px) * (va - py) - (vc - py) * (ua - px)) / area
                        w2 = 1.0 - w0 - w1
                        if w0 < -1e-9 or w1 < -1e-9 or w2 < -1e-9:
                            continue
                        iz = w0 / za + w1 / zb + w2 / zc
                        z = 1.0 / iz
                        if z >= depth[v, u]:
                            continue
                        depth[v, u] = z
                        wx[v, u] = z * (w0 * xa / za + w1 * xb / zb + w2 * xc / zc)
                        wy[v, u] = z * (w0 * ya / za + w1 * yb / zb + w2 * yc / zc)
                        wz[v, u] = z * (w0 * ha / za + w1 * hb / zb + w2 * hc / zc)
                        shade[v, u] = s
    _shade_pixels(depth, wx, wy, wz, shade, f, seed, ortho, ox0, oy0, ores, out)


@nb.njit(cache=True, parallel=True)
def _render_many(h, x0, y0, res, C, R, f, cx, cy, W, H, sun, ambient, seed, ortho, ox0, oy0,
                 ores, out):
    for k in nb.prange(C.shape[0]):
        _render_one(h, x0, y0, res, C[k], R[k], f, cx, cy, W, H, sun, ambient, seed, ortho,
                    ox0, oy0, ores, out[k])


def sun_vector(azimuth_deg: float = 135.0, elevation_deg: float = 50.0) -> np.ndarray:
    """Unit vector towards the sun (ENU)."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(a) * math.cos(e), math.cos(a) * math.cos(e), math.sin(e)])


def render(truth: Truth, intr: Intrinsics, centre_enu_m: np.ndarray,
           R_cam_from_world: np.ndarray, noise_dn: float = 1.5, seed: int = 0,
           sun_enu: np.ndarray | None = None, ambient: float = 0.35) -> np.ndarray:
    """Grey images (n, height_px, width_px) uint8 of the truth from n cameras.

    ``centre_enu_m`` (n, 3); ``R_cam_from_world`` (n, 3, 3); sensor noise: Gaussian,
    ``noise_dn`` digital numbers, seeded per image.
    """
    C = np.ascontiguousarray(np.atleast_2d(centre_enu_m), dtype=np.float64)
    R = np.ascontiguousarray(R_cam_from_world, dtype=np.float64).reshape(-1, 3, 3)
    if len(C) != len(R):
        raise RenderError(f"{len(C)} camera centres but {len(R)} rotations")
    out = np.empty((len(C), intr.height_px, intr.width_px), np.float64)
    sun = sun_vector() if sun_enu is None else np.asarray(sun_enu, float)
    ortho = truth.ortho if truth.ortho is not None else np.zeros((1, 1))
    _render_many(np.ascontiguousarray(truth.height_m, np.float64), truth.x0_m, truth.y0_m,
                 truth.resolution_m, C, R, intr.focal_px, intr.cx_px, intr.cy_px,
                 intr.width_px, intr.height_px, sun, ambient, truth.texture_seed,
                 np.ascontiguousarray(ortho, np.float64), truth.ortho_x0_m, truth.ortho_y0_m,
                 truth.ortho_resolution_m, out)
    rng = np.random.default_rng(seed)
    if noise_dn > 0:
        out += rng.normal(0.0, noise_dn, out.shape)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


def project(points_enu_m: np.ndarray, intr: Intrinsics, centre_enu_m: np.ndarray,
            R_cam_from_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates (n, k, 2) and depth (n, k) of k points in n cameras."""
    d = points_enu_m[None, :, :] - centre_enu_m[:, None, :]
    cam = np.einsum("nij,nkj->nki", R_cam_from_world, d)
    z = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = intr.focal_px * cam[..., :2] / z[..., None] + [intr.cx_px, intr.cy_px]
    return uv, z
