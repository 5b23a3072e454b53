"""Accuracy and completeness of a reconstructed point cloud against the true surface.

As the paper did in CloudCompare: a similarity alignment (here from the camera centres
the reconstruction estimated to the positions the photos were tagged with, which carry
GPS error), then ICP (point-to-plane, against the true surface); then the distance of
every point to the true surface along the local surface normal, fitted with a Gaussian
(mean, standard deviation) and its 95th percentile; completeness as the area-weighted
share of the true surface that has a reconstructed point within a tolerance, overall and
on steep faces (slope above 45 degrees).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstruction.errors import AlignmentError
from reconstruction.truth import Truth

STEEP_SLOPE_DEG = 45.0


@dataclass(frozen=True)
class Similarity:
    """x' = scale * R @ x + t."""

    scale: float
    R: np.ndarray
    t: np.ndarray

    def apply(self, x: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(x) @ self.R.T + self.t

    def then(self, other: "Similarity") -> "Similarity":
        """``other`` after ``self``."""
        return Similarity(other.scale * self.scale, other.R @ self.R,
                          other.scale * other.R @ self.t + other.t)

    @staticmethod
    def identity() -> "Similarity":
        return Similarity(1.0, np.eye(3), np.zeros(3))


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Similarity:
    """Least-squares similarity taking ``src`` (k, 3) onto ``dst`` (k, 3) (Umeyama 1991)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    if len(src) < 3 or src.shape != dst.shape:
        raise AlignmentError(f"alignment needs >= 3 point pairs, got {len(src)}")
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    cov = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(cov)
    D = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        D[2, 2] = -1
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if with_scale and var > 0 else 1.0
    return Similarity(s, R, md - s * R @ ms)


@dataclass(frozen=True, eq=False)
class Reference:
    """The true surface as a dense cloud with normals and area weights (completeness).

    ``points`` (m, 3), ``normals`` (m, 3), ``area_m2`` (m,), ``steep`` (m,) bool,
    ``in_roi`` (m,) bool; walls (height jumps over a cell) are filled with samples.
    """

    points: np.ndarray
    normals: np.ndarray
    area_m2: np.ndarray
    steep: np.ndarray
    in_roi: np.ndarray


def reference_surface(truth: Truth) -> Reference:
    """Cell centres of the truth with their normals and true areas, plus wall samples."""
    from planner.geometry import points_in_polygon
    h = truth.height_m
    res = truth.resolution_m
    xs, ys = truth.cell_xy()
    gx, gy = np.meshgrid(xs, ys)
    n = truth.normals()
    area = res * res / np.clip(n[..., 2], 1e-3, None)  # the surface's area over the cell
    pts = [np.stack([gx.ravel(), gy.ravel(), h.ravel()], axis=1)]
    nrm = [n.reshape(-1, 3)]
    # The area of a vertical wall is carried by the samples along it, not the cell.
    area = np.minimum(area, res * res * 2.0)
    ar = [area.ravel()]
    for axis in (0, 1):  # wall samples between neighbours with a jump > one cell
        d = np.diff(h, axis=axis)
        jj, ii = np.nonzero(np.abs(d) > 2 * res)
        for j, i in zip(jj, ii):
            j2, i2 = (j + 1, i) if axis == 0 else (j, i + 1)
            z0, z1 = h[j, i], h[j2, i2]
            k = int(abs(z1 - z0) / res)
            zz = np.linspace(z0, z1, k + 2)[1:-1]
            x = 0.5 * (gx[j, i] + gx[j2, i2])
            y = 0.5 * (gy[j, i] + gy[j2, i2])
            sgn = np.sign(z0 - z1)  # the wall faces the low side
            nvec = np.array([0.0, sgn, 0.0]) if axis == 0 else np.array([sgn, 0.0, 0.0])
            pts.append(np.column_stack([np.full(k, x), np.full(k, y), zz]))
            nrm.append(np.tile(nvec, (k, 1)))
            ar.append(np.full(k, res * res))
    P = np.concatenate(pts)
    N = np.concatenate(nrm)
    A = np.concatenate(ar)
    steep = N[:, 2] < np.cos(np.radians(STEEP_SLOPE_DEG))
    roi = points_in_polygon(P[:, :2], truth.roi_enu_m)
    return Reference(P, N, A, steep, roi)


def surface_below(truth: Truth, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The true mesh under each point: (surface point (k, 3), unit normal (k, 3)).

    The truth is the triangle mesh the renderer draws (two triangles per cell, split
    along the south-west to north-east diagonal); a point's triangle is the one its
    (x, y) falls in, so a point on the surface, steep faces included, has distance 0.
    """
    h, res = truth.height_m, truth.resolution_m
    ny, nx = h.shape
    fi = (points[:, 0] - truth.x0_m) / res
    fj = (points[:, 1] - truth.y0_m) / res
    i = np.clip(np.floor(fi).astype(int), 0, nx - 2)
    j = np.clip(np.floor(fj).astype(int), 0, ny - 2)
    fx, fy = np.clip(fi - i, 0, 1), np.clip(fj - j, 0, 1)
    h00, h01, h10, h11 = h[j, i], h[j, i + 1], h[j + 1, i], h[j + 1, i + 1]
    lower = fx >= fy  # triangle (j,i), (j,i+1), (j+1,i+1)
    dzdx = np.where(lower, h01 - h00, h11 - h10) / res
    dzdy = np.where(lower, h11 - h01, h10 - h00) / res
    z = h00 + dzdx * fx * res + dzdy * fy * res
    n = np.stack([-dzdx, -dzdy, np.ones_like(dzdx)], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    q = np.column_stack([points[:, 0], points[:, 1], z])
    return q, n


def surface_distance(truth: Truth, points: np.ndarray) -> np.ndarray:
    """Signed distance (k,) of each point to the true surface along its normal
    (positive above)."""
    q, n = surface_below(truth, points)
    return np.einsum("ij,ij->i", points - q, n)


def icp(truth: Truth, points: np.ndarray, iterations: int = 30,
        max_distance_m: float | None = None, with_scale: bool = True) -> Similarity:
    """Point-to-plane ICP of ``points`` (k, 3) onto the true surface, estimating rotation,
    translation and (``with_scale``, as the paper's ICP) scale; returns the correction.
    Pairs farther than ``max_distance_m`` (default: 3 x the median) are ignored in each
    iteration."""
    total = Similarity.identity()
    cur = np.asarray(points, float)
    for _ in range(iterations):
        q, nq = surface_below(truth, cur)
        r = np.einsum("ij,ij->i", cur - q, nq)
        dist = np.abs(r)
        lim = max_distance_m if max_distance_m is not None else 3.0 * np.median(dist) + 1e-6
        ok = dist <= lim
        if ok.sum() < 6:
            break
        p, nq, r = cur[ok], nq[ok], r[ok]
        c = p.mean(0)
        cols = [np.cross(p - c, nq), nq]
        if with_scale:
            cols.append(np.einsum("ij,ij->i", p - c, nq)[:, None])
        A = np.hstack(cols)
        x, *_ = np.linalg.lstsq(A, -r, rcond=None)
        wx, wy, wz = x[:3]
        Rs = np.array([[1, -wz, wy], [wz, 1, -wx], [-wy, wx, 1]])
        U, _, Vt = np.linalg.svd(Rs)
        Rr = U @ Vt
        sc = 1.0 + (x[6] if with_scale else 0.0)
        # rotate and scale about the centroid, then shift
        step = Similarity(sc, Rr, c - sc * Rr @ c + x[3:6])
        cur = step.apply(cur)
        total = total.then(step)
        if np.linalg.norm(x) < 1e-8:
            break
    return total


def accuracy(distances_m: np.ndarray, outlier_m: float) -> dict:
    """Gaussian fit of the unsigned distances within ``outlier_m`` (as CloudCompare's
    C2C histogram fit), their 95th percentile, and the signed bias."""
    d = np.abs(np.asarray(distances_m, float))
    keep = d <= outlier_m
    if not keep.any():
        return {"mean_error_m": None, "std_error_m": None, "p95_error_m": None,
                "signed_mean_m": None, "n_outliers": int(len(d))}
    dk = d[keep]
    return {"mean_error_m": float(dk.mean()), "std_error_m": float(dk.std()),
            "p95_error_m": float(np.percentile(dk, 95)),
            "signed_mean_m": float(np.asarray(distances_m)[keep].mean()),
            "n_outliers": int((~keep).sum())}


def completeness(ref: Reference, points: np.ndarray, tolerance_m: float
                 ) -> tuple[float, float, np.ndarray]:
    """(share of the ROI's true area within ``tolerance_m`` of a point, the same on
    steep faces, per-sample complete flags (m,))."""
    from scipy.spatial import cKDTree
    if len(points) == 0:
        return 0.0, 0.0, np.zeros(len(ref.points), bool)
    d, _ = cKDTree(points).query(ref.points, k=1, distance_upper_bound=tolerance_m)
    done = np.isfinite(d)
    w = ref.area_m2 * ref.in_roi
    ws = w * ref.steep
    c = float((w * done).sum() / w.sum()) if w.sum() > 0 else 0.0
    cs = float((ws * done).sum() / ws.sum()) if ws.sum() > 0 else float("nan")
    return c, cs, done
