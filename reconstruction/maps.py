"""Maps of a simulated reconstruction: the error of every point (the paper's Fig. 13),
completeness, and a Rerun recording of truth, cloud and cameras."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from reconstruction import evaluate as ev
from reconstruction.render import Intrinsics
from reconstruction.truth import Truth


def _hillshade(truth: Truth) -> np.ndarray:
    gy, gx = np.gradient(truth.height_m, truth.resolution_m)
    return np.clip(0.6 + 0.4 * (-gx * 0.5 + gy * 0.5) / np.sqrt(1 + gx ** 2 + gy ** 2), 0, 1)


def _map_axes(truth: Truth, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ny, nx = truth.shape
    r = truth.resolution_m
    ext = (truth.x0_m - r / 2, truth.x0_m + (nx - 0.5) * r, truth.y0_m - r / 2,
           truth.y0_m + (ny - 0.5) * r)
    aspect = (ext[3] - ext[2]) / max(ext[1] - ext[0], 1e-9)
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect) + 0.8))
    ax.imshow(_hillshade(truth), origin="lower", extent=ext, cmap="gray", vmin=0, vmax=1.3)
    roi = np.vstack([truth.roi_enu_m, truth.roi_enu_m[:1]])
    ax.plot(roi[:, 0], roi[:, 1], "-", color="k", lw=1)
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title, fontsize=10)
    return fig, ax, plt


def figure_png(fig) -> bytes:
    """A matplotlib figure as PNG bytes (120 dpi, tight), for the atomic writers."""
    import io
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120, bbox_inches="tight")
    return buf.getvalue()


def _png(fig, plt) -> bytes:
    data = figure_png(fig)
    plt.close(fig)
    return data


def error_png(truth: Truth, pts: np.ndarray, dist: np.ndarray, label: str, gsd: float
               ) -> bytes:
    """Fig. 13: the spatial distribution of the error (unsigned, cm)."""
    fig, ax, plt = _map_axes(truth, f"{label}: distance of each reconstructed point to the "
                                    f"true surface")
    vmax = max(float(np.percentile(np.abs(dist), 95)) * 100, 0.1)
    order = np.argsort(np.abs(dist))
    sc = ax.scatter(pts[order, 0], pts[order, 1], c=np.abs(dist[order]) * 100, s=1.5,
                    cmap="turbo", vmin=0, vmax=vmax, linewidths=0)
    fig.colorbar(sc, ax=ax, label="error (cm)", shrink=0.8)
    return _png(fig, plt)


def completeness_png(truth: Truth, ref: ev.Reference, done: np.ndarray, label: str,
                      comp: float, tol: float) -> bytes:
    fig, ax, plt = _map_axes(truth, f"{label}: {100 * comp:.1f} % of the surface within "
                                    f"{100 * tol:.0f} cm of a point (green)")
    m = ref.in_roi
    col = np.where(done[m, None], [[0.1, 0.65, 0.2]], [[0.85, 0.15, 0.1]])
    ax.scatter(ref.points[m, 0], ref.points[m, 1], c=col, s=0.6, linewidths=0, marker="s")
    return _png(fig, plt)


def rerun_recording(path: Path, truth: Truth, ref: ev.Reference, done: np.ndarray, pts: np.ndarray,
           dist: np.ndarray, C: np.ndarray, R: np.ndarray, intr: Intrinsics,
           label: str) -> None:
    """The truth mesh coloured by completeness, the cloud by error, the cameras."""
    import matplotlib
    import rerun as rr
    rec = rr.RecordingStream("fly-plan-sim", recording_id=f"sim-{label}")
    rec.save(str(path))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    from mission.flight.rerun_log import grid_mesh, mesh_step
    step = mesh_step(truth.height_m.size)
    verts, tris = grid_mesh(truth.height_m, truth.x0_m, truth.y0_m, truth.resolution_m, step)
    n_cells = truth.height_m.size
    grid_done = done[:n_cells].reshape(truth.shape)[::step, ::step].ravel()
    grid_roi = ref.in_roi[:n_cells].reshape(truth.shape)[::step, ::step].ravel()
    cols = np.where(grid_roi[:, None], np.where(grid_done[:, None], [[40, 170, 60]],
                                                [[220, 40, 30]]), [[170, 170, 170]])
    rec.log("world/truth", rr.Mesh3D(vertex_positions=verts, triangle_indices=tris,
                                     vertex_colors=cols.astype(np.uint8)), static=True)
    e = np.abs(dist)
    cmap = matplotlib.colormaps["turbo"]
    rgb = (cmap(np.clip(e / max(np.percentile(e, 95), 1e-6), 0, 1))[:, :3] * 255).astype(np.uint8)
    rec.log("world/cloud", rr.Points3D(pts.astype(np.float32), colors=rgb, radii=0.03),
            static=True)
    for k in range(len(C)):
        rec.log(f"world/cameras/{k}", rr.Transform3D(translation=C[k], mat3x3=R[k].T),
                static=True)
        rec.log(f"world/cameras/{k}/frustum", rr.Pinhole(
            focal_length=intr.focal_px, width=intr.width_px, height=intr.height_px,
            image_plane_distance=2.0), static=True)
    rec.flush()
    rec.disconnect()

