"""The flight in Rerun: terrain, planned and executed cameras, tour, track, coverage maps.

ENU with Z up (``rr.ViewCoordinates.RIGHT_HAND_Z_UP``), metres, at the site's origin.
Entities: ``world/terrain`` (mesh coloured by planned reconstructability: green
reconstructable, red seen only, grey unseen), ``world/terrain_executed`` (the same for the
executed poses), ``world/plan/camera_k`` (pinhole frustums), ``world/plan/tour``,
``world/flight/track`` (over the ``flight_time`` timeline), ``world/flight/camera_k``.
"""

from __future__ import annotations

import numpy as np

from planner.camera import camera_axes

_COLOURS = np.array([[40, 170, 60], [220, 40, 30], [150, 150, 150]], dtype=np.uint8)


def _point_colours(score) -> np.ndarray:
    idx = np.where(score.functional, 0, np.where(score.seen, 1, 2))
    return _COLOURS[idx]


MESH_VERTICES_MAX = 250_000  # a viewer stays fluid below this many terrain vertices


def mesh_step(n_cells: int) -> int:
    """Every how many cells a terrain mesh keeps a vertex, to stay under the cap."""
    return max(1, int(np.ceil(np.sqrt(n_cells / MESH_VERTICES_MAX))))


def grid_mesh(height_m: np.ndarray, x0_m: float, y0_m: float, resolution_m: float,
              step: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float32 and triangles (F, 3) uint32 of every ``step``-th cell of a
    south-to-north height grid (two triangles per cell, split along the SW-NE diagonal)."""
    h = height_m[::step, ::step]
    ny, nx = h.shape
    r = resolution_m * step
    gx, gy = np.meshgrid(x0_m + r * np.arange(nx), y0_m + r * np.arange(ny))
    verts = np.column_stack([gx.ravel(), gy.ravel(), h.ravel()]).astype(np.float32)
    i = np.arange(ny * nx).reshape(ny, nx)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    tris = np.concatenate([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    return verts, tris.astype(np.uint32)


def _terrain_mesh(terrain, colours_points: np.ndarray, step: int = 1):
    """Vertices (V, 3), triangles (F, 3) and vertex colours of the height grid."""
    verts, tris = grid_mesh(terrain.height_m, terrain.x0_m, terrain.y0_m,
                            terrain.resolution_m, step)
    pidx = terrain.point_index[::step, ::step]
    cols = np.full(pidx.shape + (3,), 200, dtype=np.uint8)
    has = pidx >= 0
    cols[has] = colours_points[pidx[has]]
    return verts, tris, cols.reshape(-1, 3)


def _camera_transform(view: np.ndarray):
    """Rerun transform of a camera: its pose in ENU (camera x right, y down, z forward)."""
    import rerun as rr
    f, r, u = camera_axes(np.radians(view[3]), np.radians(view[4]))
    rot = np.column_stack([r, -u, f])  # columns: camera axes in the world
    return rr.Transform3D(translation=view[:3], mat3x3=rot)


def log_flight(path, site, planned_views: np.ndarray, planned_score,
               executed_views: np.ndarray | None, executed_score, track: list[dict]) -> None:
    """Write ``path`` (.rrd) with everything above."""
    import rerun as rr

    rec = rr.RecordingStream("fly-plan", recording_id=f"{site.name}")
    rec.save(str(path))
    log_all(rec, site, planned_views, planned_score, executed_views, executed_score, track)
    rec.flush()
    rec.disconnect()


def log_all(rec, site, planned_views: np.ndarray, planned_score,
            executed_views: np.ndarray | None, executed_score, track: list[dict]) -> None:
    """Everything above into the recording stream ``rec`` (a file, or a viewer)."""
    import rerun as rr

    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    t = site.terrain
    step = mesh_step(t.height_m.size)
    cam = site.camera
    pin = dict(focal_length=cam.focal_length_px, width=cam.image_width_px,
               height=cam.image_height_px, image_plane_distance=3.0)
    for name, score in (("terrain", planned_score), ("terrain_executed", executed_score)):
        if score is None:
            continue
        v, f, c = _terrain_mesh(t, _point_colours(score), step)
        rec.log(f"world/{name}", rr.Mesh3D(vertex_positions=v, triangle_indices=f,
                                           vertex_colors=c), static=True)
    for k, view in enumerate(planned_views):
        rec.log(f"world/plan/camera_{k}", _camera_transform(view), static=True)
        rec.log(f"world/plan/camera_{k}/frustum", rr.Pinhole(**pin), static=True)
    tour = np.vstack([site.home_enu_m[None], planned_views[:, :3],
                      site.home_enu_m[None]])
    rec.log("world/plan/tour", rr.LineStrips3D([tour], colors=[[255, 220, 0]]), static=True)
    if executed_views is not None:
        for k, view in enumerate(executed_views):
            rec.log(f"world/flight/camera_{k}", _camera_transform(view), static=True)
            rec.log(f"world/flight/camera_{k}/frustum", rr.Pinhole(**pin), static=True)
    if track:
        pts = np.array([[p["east_m"], p["north_m"], p["alt_amsl_m"]] for p in track])
        for k, p in enumerate(pts):
            rec.set_time("flight_time", duration=k * 0.2)
            rec.log("world/flight/vehicle", rr.Points3D([p], radii=0.5, colors=[[0, 120, 255]]))
        rec.log("world/flight/track", rr.LineStrips3D([pts], colors=[[0, 120, 255]]),
                static=True)


DEFAULT_PORT = 9876  # the Rerun viewer's own default


def viewer_url(url: str | None) -> tuple[str, int]:
    """(gRPC URL, port) of the viewer: ``url`` (rerun+http://HOST:PORT/proxy) or the local
    default."""
    if not url:
        return f"rerun+http://127.0.0.1:{DEFAULT_PORT}/proxy", DEFAULT_PORT
    tail = url.split("://", 1)[-1].split("/", 1)[0]
    port = tail.rpartition(":")[2]
    return url, int(port) if port.isdigit() else DEFAULT_PORT


class LiveView:
    """The operator's live view: the plan at once, then the vehicle and each photo as the
    flight record receives them, streamed to a Rerun viewer (``spawn``: started here,
    unless one already listens on the port; ``connect``: one at ``url``); after landing,
    the whole flight as in flight.rrd."""

    def __init__(self, mode: str, url: str | None, site, planned_views: np.ndarray):
        import rerun as rr
        self.url, port = viewer_url(url)
        if mode == "spawn":
            rr.spawn(port=port, connect=False, hide_welcome_screen=True)
        self.rec = rr.RecordingStream("fly-plan", recording_id=f"{site.name}-live")
        self.rec.connect_grpc(self.url)
        self.site, self.t0 = site, None
        self.photos = 0
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for k, view in enumerate(planned_views):
            self.rec.log(f"world/plan/camera_{k}", _camera_transform(view), static=True)
        tour = np.vstack([site.home_enu_m[None], planned_views[:, :3], site.home_enu_m[None]])
        self.rec.log("world/plan/tour", rr.LineStrips3D([tour], colors=[[255, 220, 0]]),
                     static=True)

    def listener(self, kind: str, rec: dict) -> None:
        """A flight-record listener (called from the recorder's thread)."""
        import time
        import rerun as rr
        if kind not in ("track", "captures"):
            return
        now = time.monotonic()
        self.t0 = self.t0 if self.t0 is not None else now
        self.rec.set_time("flight_time", duration=now - self.t0)
        if kind == "track":
            self.rec.log("world/flight/vehicle", rr.Points3D(
                [[rec["east_m"], rec["north_m"], rec["alt_amsl_m"]]], radii=0.5,
                colors=[[0, 120, 255]]))
        else:
            view = np.array([rec["east_m"], rec["north_m"], rec["up_m"], rec["azimuth_deg"],
                             rec["elevation_deg"]])
            self.rec.log(f"world/flight/live_camera_{self.photos}", _camera_transform(view))
            self.photos += 1

    def finish(self, planned_views, planned_score, executed_views, executed_score,
               track) -> None:
        log_all(self.rec, self.site, planned_views, planned_score, executed_views,
                executed_score, track)
        self.rec.flush()
        self.rec.disconnect()
