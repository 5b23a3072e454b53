"""``fly-plan simulate``: render every photo of a plan or a flight, rebuild the site with
COLMAP, and measure accuracy and completeness against the truth (the paper's §2.2).

Per plan, into ``DIR/sim/<plan>/``: ``photos/`` (JPEG with GPS EXIF and DJI-style XMP
gimbal/flight angles, readable by ``fly-plan rescore``), ``work/`` (COLMAP database,
sparse model, ``sparse.ply``), ``error.png`` (Fig. 13), ``completeness.png``, ``sim.rrd``
and ``metrics.json``; ``DIR/sim/report.md`` holds the paper's Table 11 for this site
beside the paper's own numbers.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from mission.errors import ConfigError, InputFileError
from mission.planfile import write_bytes_atomic, write_json_atomic, write_text_atomic
from mission.site import SiteBundle
from planner import evaluate as ev
from planner.render import (Intrinsics, Truth, add_detail, intrinsics_for, render,
                            rotation_cam_from_world)

SIM_PLANS = ("grid", "noisy_grid", "arc", "optimized")

# The paper's Table 11 (Martin et al. 2016): cm, cm, cm, %, %. Its Table 5 gives the
# Case 1 grid as 2.8 / 2.4 / 7.4 cm; Table 11 repeats 3.2 / 3.6 / 9.5.
PAPER_TABLE11 = {
    "case1": {"grid": (3.2, 3.6, 9.5, 100, 93.67), "noisy_grid": (1.8, 1.8, 5.3, 100, 93.25),
              "arc": (2.1, 3.8, 6.6, 100, 97.72), "optimized": (1.6, 1.7, 4.8, 100, 99.91)},
    "case2": {"grid": (10.8, 11.1, 33.3, 100, 87.94),
              "noisy_grid": (9.20, 8.90, 25.2, 100, 87.10),
              "arc": (11.1, 20.0, 39.2, 68, 87.64), "optimized": (8.30, 9.00, 24.6, 100, 88.02)},
}


@dataclass(frozen=True)
class SimOptions:
    """Simulation settings. ``scale``: rendered pixels per side as a fraction of the
    camera's; ``detail_m``: std of the fractal relief added to the truth (default: one
    rendered GSD at the grid's distance); ``gps_noise_m``: horizontal GPS error of the
    photos' tags (vertical 1.5x) for plans; ``tolerance_m``: completeness radius (default:
    five rendered GSDs); ``fast``: triangulate from the true poses instead of mapping."""

    scale: float = 0.25
    detail_m: float | None = None
    noise_dn: float = 1.5
    gps_noise_m: float = 0.5
    tolerance_m: float | None = None
    fast: bool = False
    max_features: int = 4096
    threads: int = 2
    seed: int = 1
    max_truth_cells: int = 3_000_000


@dataclass(frozen=True, eq=False)
class SimPose:
    """A photo to render: the true camera (centre (3,), R_cam_from_world (3, 3)) and the
    pose its tags record (WGS84, true azimuth; ``tag_enu_m`` (3,) the same in the frame)."""

    name: str
    centre_enu_m: np.ndarray
    R: np.ndarray
    tag_enu_m: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_rel_m: float
    azimuth_deg: float
    elevation_deg: float
    roll_deg: float = 0.0
    t_unix_s: float = field(default_factory=time.time)


# --- truth ------------------------------------------------------------------------------
def truth_resolution_m(bundle: SiteBundle, options: SimOptions) -> float:
    """The DEM's own resolution, refined to <= 0.5 m (so that coarse DEMs get relief at
    the scale photos resolve), coarsened while the truth would exceed the cell cap."""
    res = float(bundle.dem.resolution_m)
    if res > 0.5:
        res = res / math.ceil(res / 0.5)
    t = bundle.site.terrain
    x0, y0, x1, y1 = t.extent_m
    while (x1 - x0) * (y1 - y0) / res ** 2 > options.max_truth_cells:
        res *= 1.5
    return res


def rendered_gsd_m(bundle: SiteBundle, intr: Intrinsics) -> float:
    """Metres per rendered pixel at the grid's distance (the survey GSD / scale)."""
    d = bundle.site.camera.distance_for_gsd_m(bundle.site.survey.gsd_m)
    return d / intr.focal_px


def make_truth(bundle: SiteBundle, options: SimOptions, intr: Intrinsics) -> Truth:
    """The ground truth of the site: full-resolution terrain + fractal detail + albedo."""
    from planner.terrain import make_terrain
    site = bundle.site
    res = truth_resolution_m(bundle, options)
    t = make_terrain(bundle.dem, site.terrain.roi_enu_m,
                     (bundle.frame.origin_e_m, bundle.frame.origin_n_m), res,
                     site.info.get("margin_m", 10.0))
    detail = options.detail_m if options.detail_m is not None else rendered_gsd_m(bundle, intr)
    h = add_detail(t.height_m, res, detail, options.seed)
    ortho = None
    if bundle.config.terrain.ortho is not None:
        ortho = _ortho_on_grid(bundle, bundle.config.terrain.ortho, t.x0_m, t.y0_m, res,
                               h.shape)
    return Truth(h, t.x0_m, t.y0_m, res, site.terrain.roi_enu_m, options.seed, ortho,
                 t.x0_m, t.y0_m, res)


def _ortho_on_grid(bundle: SiteBundle, path: Path, x0: float, y0: float, res: float,
                   shape: tuple[int, int]) -> np.ndarray:
    """The orthophoto's brightness (0-1) resampled onto the truth grid (rows S to N)."""
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject
    ny, nx = shape
    dst = np.full((ny, nx), np.nan, np.float32)
    ox, oy = bundle.frame.origin_e_m, bundle.frame.origin_n_m
    transform = from_origin(x0 + ox - res / 2, y0 + oy + (ny - 0.5) * res, res, res)
    try:
        with rasterio.open(path) as src:
            bands = src.read(masked=True).astype(np.float32)
            grey = bands[:3].mean(axis=0) if bands.shape[0] >= 3 else bands[0]
            scale = 255.0 if src.dtypes[0] == "uint8" else float(np.nanmax(grey) or 1.0)
            reproject(np.ma.filled(grey, np.nan), dst, src_transform=src.transform,
                      src_crs=src.crs, dst_transform=transform,
                      dst_crs=CRS.from_wkt(bundle.frame.crs_wkt), resampling=Resampling.bilinear,
                      src_nodata=np.nan, dst_nodata=np.nan)
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(f"{path}: cannot read the orthophoto ({exc})") from None
    dst = dst[::-1] / scale
    if not np.isfinite(dst).any():
        raise ConfigError(f"{path}: the orthophoto does not cover the site")
    return np.where(np.isfinite(dst), dst, np.nanmean(dst)).astype(np.float64)


# --- poses ------------------------------------------------------------------------------
def plan_poses(bundle: SiteBundle, views: np.ndarray, options: SimOptions,
               t0_unix_s: float | None = None) -> list[SimPose]:
    """Photos of a plan: rendered at the planned poses, tagged with GPS error."""
    rng = np.random.default_rng(options.seed)
    frame = bundle.frame
    R = rotation_cam_from_world(views[:, 3], views[:, 4])
    err = rng.normal(0.0, options.gps_noise_m, (len(views), 3)) * [1.0, 1.0, 1.5]
    tags = views[:, :3] + err
    lon, lat = frame.enu2lonlat(tags[:, 0], tags[:, 1])
    az_true = frame.grid2true_azimuth_deg(views[:, 3], views[:, 0], views[:, 1])
    t0 = time.time() if t0_unix_s is None else t0_unix_s
    return [SimPose(f"IMG_{k + 1:04d}.jpg", views[k, :3].copy(), R[k], tags[k], float(lat[k]),
                    float(lon[k]), float(tags[k, 2]),
                    float(tags[k, 2] - bundle.home_alt_amsl_m), float(az_true[k]),
                    float(views[k, 4]), 0.0, t0 + 4.0 * k) for k in range(len(views))]


def flight_poses(bundle: SiteBundle, flight_dir: Path) -> list[SimPose]:
    """Photos of a flight: from its captures.jsonl, rendered at the vehicle's true pose
    where the simulator recorded it (``true_*`` keys), tagged with the recorded one."""
    from mission.record import read_captures
    from mission.rescore import captures_to_views
    path = Path(flight_dir) / "captures.jsonl"
    if not path.is_file():
        raise InputFileError(f"{path}: no flight record (give DIR/flight of a flown site)")
    recs = read_captures(path)
    if not recs:
        raise ConfigError(f"{path}: no capture records")
    tagged = captures_to_views(recs, bundle)
    true = tagged.copy()
    truth_path = Path(flight_dir) / "sitl_truth.jsonl"
    if truth_path.is_file():  # the built-in SITL's record of where each photo really was
        by_index = {t["image_index"]: t for t in read_captures(truth_path)}
        recs = [{**r, **{k: v for k, v in by_index.get(r["image_index"], {}).items()
                         if k.startswith("true_")}} for r in recs]
    for k, r in enumerate(recs):
        if "true_lat_deg" in r:
            e, n = bundle.frame.lonlat2enu(r["true_lon_deg"], r["true_lat_deg"])
            true[k, :3] = [float(e), float(n), r["true_alt_amsl_m"]]
    R = rotation_cam_from_world(true[:, 3], true[:, 4], [r.get("roll_deg", 0.0) for r in recs])
    out = []
    for k, r in enumerate(recs):
        t = datetime.fromisoformat(r["time_utc"]).timestamp() if r.get("time_utc") else 0.0
        out.append(SimPose(f"IMG_{r['image_index'] + 1:04d}.jpg", true[k, :3], R[k],
                           tagged[k, :3], r["lat_deg"], r["lon_deg"], r["alt_amsl_m"],
                           r.get("alt_rel_m", r["alt_amsl_m"] - bundle.home_alt_amsl_m),
                           r["azimuth_deg"], r["elevation_deg"], r.get("roll_deg", 0.0), t))
    return out


# --- photos -----------------------------------------------------------------------------
def _dms(x: float) -> tuple[float, float, float]:
    x = abs(x)
    d = math.floor(x)
    m = math.floor((x - d) * 60)
    return float(d), float(m), (x - d - m / 60.0) * 3600.0


def photo_tags(pose: SimPose, camera_name: str, focal_length_mm: float):
    """(Pillow Exif, XMP bytes) carrying the pose as a DJI drone writes it."""
    from PIL import ExifTags, Image
    exif = Image.Exif()
    exif[ExifTags.Base.Make] = "fly-plan"
    exif[ExifTags.Base.Model] = f"simulated {camera_name}"
    t = datetime.fromtimestamp(pose.t_unix_s, tz=timezone.utc)
    exif[ExifTags.IFD.Exif] = {
        ExifTags.Base.DateTimeOriginal: t.strftime("%Y:%m:%d %H:%M:%S"),
        ExifTags.Base.SubsecTimeOriginal: f"{t.microsecond // 1000:03d}",
        ExifTags.Base.OffsetTimeOriginal: "+00:00",
        ExifTags.Base.FocalLength: float(focal_length_mm)}
    exif[ExifTags.IFD.GPSInfo] = {
        0: b"\x02\x03\x00\x00", 1: "N" if pose.lat_deg >= 0 else "S", 2: _dms(pose.lat_deg),
        3: "E" if pose.lon_deg >= 0 else "W", 4: _dms(pose.lon_deg),
        5: b"\x00" if pose.alt_amsl_m >= 0 else b"\x01", 6: abs(float(pose.alt_amsl_m)),
        16: "T", 17: float(pose.azimuth_deg % 360.0)}
    yaw = (pose.azimuth_deg + 180.0) % 360.0 - 180.0
    attrs = {"AbsoluteAltitude": f"{pose.alt_amsl_m:+.3f}",
             "RelativeAltitude": f"{pose.alt_rel_m:+.3f}",
             "GpsLatitude": f"{pose.lat_deg:.9f}", "GpsLongtitude": f"{pose.lon_deg:.9f}",
             "GimbalRollDegree": f"{pose.roll_deg:+.3f}", "GimbalYawDegree": f"{yaw:+.3f}",
             "GimbalPitchDegree": f"{pose.elevation_deg:+.3f}",
             "FlightRollDegree": "+0.000", "FlightYawDegree": f"{yaw:+.3f}",
             "FlightPitchDegree": "+0.000"}
    body = "".join(f'\n   drone-dji:{k}="{v}"' for k, v in attrs.items())
    xmp = ('<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n'
           '<x:xmpmeta xmlns:x="adobe:ns:meta/">\n'
           ' <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
           '  <rdf:Description rdf:about="fly-plan simulated photo"\n'
           '    xmlns:drone-dji="http://www.dji.com/drone-dji/1.0/"' + body + '>\n'
           '  </rdf:Description>\n </rdf:RDF>\n</x:xmpmeta>\n<?xpacket end="w"?>')
    return exif, xmp.encode("utf-8")


def render_photos(bundle: SiteBundle, truth: Truth, poses: list[SimPose], intr: Intrinsics,
                  photo_dir: Path, options: SimOptions,
                  progress: Callable[[int, int], None] = lambda k, n: None) -> list[str]:
    """Render and write every pose's photo (JPEG, EXIF + XMP); returns the file names."""
    from PIL import Image
    photo_dir.mkdir(parents=True, exist_ok=True)
    cam = bundle.site.camera
    batch = max(options.threads, 1) * 2
    for k0 in range(0, len(poses), batch):
        chunk = poses[k0:k0 + batch]
        imgs = render(truth, intr, np.array([p.centre_enu_m for p in chunk]),
                      np.array([p.R for p in chunk]), options.noise_dn,
                      seed=options.seed * 100_003 + k0)
        for p, img in zip(chunk, imgs):
            # earth tones: the same grey in three channels, slightly warm
            rgb = np.stack([img, (img * 0.93).astype(np.uint8), (img * 0.82).astype(np.uint8)],
                           axis=-1)
            exif, xmp = photo_tags(p, cam.name, cam.focal_length_mm)
            tmp = photo_dir / (p.name + ".part")
            Image.fromarray(rgb).save(tmp, format="JPEG", quality=92, exif=exif, xmp=xmp)
            tmp.replace(photo_dir / p.name)
        progress(min(k0 + batch, len(poses)), len(poses))
    return [p.name for p in poses]


# --- one plan ---------------------------------------------------------------------------
def render_flight_photos(bundle: SiteBundle, flight_dir: Path,
                         options: SimOptions = SimOptions(),
                         progress: Callable[[int, int], None] = lambda k, n: None) -> Path:
    """The photos of a flight (``flight_dir/photos/``), rendered at the true poses and
    tagged with the recorded ones, as the drone's camera would have taken them."""
    intr = intrinsics_for(bundle.site.camera, options.scale)
    poses = flight_poses(bundle, flight_dir)
    truth = make_truth(bundle, options, intr)
    photo_dir = Path(flight_dir) / "photos"
    render_photos(bundle, truth, poses, intr, photo_dir, options, progress)
    return photo_dir


def simulate_poses(bundle: SiteBundle, truth: Truth, ref: ev.Reference, poses: list[SimPose],
                   intr: Intrinsics, out_dir: Path, options: SimOptions, label: str,
                   stage: Callable[[str, int, int], None] = lambda s, k, n: None,
                   photo_dir: Path | None = None) -> dict:
    """Render (unless ``photo_dir`` holds the photos), reconstruct, align, evaluate."""
    from mission.reconstruct import ReconstructionError, footprint_pairs, reconstruct
    out_dir.mkdir(parents=True, exist_ok=True)
    timings = {}
    t0 = time.perf_counter()
    if photo_dir is None:
        photo_dir = out_dir / "photos"
        names = render_photos(bundle, truth, poses, intr, photo_dir, options,
                              lambda k, n: stage("rendering", k, n))
    else:
        names = [p.name for p in poses]
        missing = [n for n in names if not (photo_dir / n).is_file()]
        if missing:
            raise InputFileError(f"{photo_dir}: photos missing: {', '.join(missing[:5])}")
    timings["render_s"] = time.perf_counter() - t0
    sample = ref.points[ref.in_roi][:: max(1, int(ref.in_roi.sum() // 20000))]
    C = np.array([p.centre_enu_m for p in poses])
    R = np.array([p.R for p in poses])
    pairs = footprint_pairs(names, intr, C, R, sample)
    known = {p.name: (p.R, p.centre_enu_m) for p in poses} if options.fast else None
    metrics = {"plan": label, "n_images": len(poses), "mode": "fast" if options.fast
               else "incremental", "image_pairs": len(pairs),
               "image_size_px": [intr.width_px, intr.height_px],
               "rendered_gsd_m": rendered_gsd_m(bundle, intr),
               "truth_resolution_m": truth.resolution_m, "cloud": "sparse (COLMAP)"}
    try:
        model = reconstruct(photo_dir, names, intr, out_dir / "work", pairs, known,
                            options.threads, options.max_features,
                            stage=lambda s: stage(s, 0, 0))
    except ReconstructionError as exc:
        metrics.update({"registered_images": 0, "n_points": 0, "error": str(exc),
                        "timings_s": timings})
        write_json_atomic(out_dir / "metrics.json", _clean(metrics))
        return metrics
    timings.update(model.timings_s)
    t0 = time.perf_counter()
    stage("evaluation", 0, 0)
    reg = [p for p in poses if p.name in model.centres]
    metrics["registered_images"] = len(reg)
    if options.fast:
        align = ev.Similarity.identity()
    elif len(reg) >= 3:
        align = ev.umeyama(np.array([model.centres[p.name] for p in reg]),
                           np.array([p.tag_enu_m for p in reg]))
    else:
        align = None
    if align is None or len(model.points) == 0:
        metrics.update({"n_points": int(len(model.points)), "mean_error_m": None,
                        "completeness": 0.0, "completeness_steep": 0.0, "timings_s": timings})
        write_json_atomic(out_dir / "metrics.json", _clean(metrics))
        return metrics
    pts0 = align.apply(model.points)
    fine = ev.icp(truth, pts0)
    pts = fine.apply(pts0)
    icp_shift = float(np.linalg.norm(np.mean(pts - pts0, axis=0)))
    icp_rot = float(np.degrees(np.arccos(np.clip((np.trace(fine.R) - 1) / 2, -1, 1))))
    full = align.then(fine)
    gsd = metrics["rendered_gsd_m"]
    dist = ev.surface_distance(truth, pts)
    tol = options.tolerance_m if options.tolerance_m is not None else 5.0 * gsd
    from planner.geometry import points_in_polygon
    in_roi = points_in_polygon(pts[:, :2], truth.roi_enu_m)  # the survey area, as the paper
    acc = ev.accuracy(dist[in_roi], outlier_m=max(50.0 * gsd, 0.5))
    metrics["n_points_roi"] = int(in_roi.sum())
    comp, comp_steep, done = ev.completeness(ref, pts, tol)
    cam_err = np.linalg.norm(full.apply(np.array([model.centres[p.name] for p in reg]))
                             - np.array([p.centre_enu_m for p in reg]), axis=1)
    timings["evaluation_s"] = time.perf_counter() - t0
    metrics.update({
        "n_points": int(len(pts)), **acc, "completeness": comp,
        "completeness_steep": comp_steep, "completeness_tolerance_m": tol,
        "alignment": {"scale": full.scale, "translation_m": full.t.tolist(),
                      "icp_shift_m": icp_shift, "icp_rotation_deg": icp_rot},
        "camera_centre_error_m": {"median": float(np.median(cam_err)),
                                  "max": float(np.max(cam_err))},
        "mean_reprojection_error_px": float(np.mean(model.error_px)) if len(model.error_px)
        else None,
        "timings_s": {**timings, "total_s": float(sum(timings.values()))}})
    stage("maps", 0, 0)
    write_bytes_atomic(out_dir / "error.png", _error_png(truth, pts, dist, label, gsd))
    write_bytes_atomic(out_dir / "completeness.png",
                       _completeness_png(truth, ref, done, label, comp, tol))
    _rerun(out_dir / "sim.rrd", truth, ref, done, pts, dist, C, R, intr, label)
    np.save(out_dir / "cloud_aligned.npy", pts.astype(np.float32))
    write_json_atomic(out_dir / "metrics.json", _clean(metrics))
    return metrics


def _clean(d):
    """JSON-safe: NaN -> None, numpy -> Python, floats rounded."""
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, (list, tuple)):
        return [_clean(v) for v in d]
    if isinstance(d, (float, np.floating)):
        return None if not math.isfinite(d) else round(float(d), 6)
    if isinstance(d, np.integer):
        return int(d)
    return d


# --- maps -------------------------------------------------------------------------------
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


def _png(fig, plt) -> bytes:
    from mission.planning import _figure_png
    data = _figure_png(fig)
    plt.close(fig)
    return data


def _error_png(truth: Truth, pts: np.ndarray, dist: np.ndarray, label: str, gsd: float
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


def _completeness_png(truth: Truth, ref: ev.Reference, done: np.ndarray, label: str,
                      comp: float, tol: float) -> bytes:
    fig, ax, plt = _map_axes(truth, f"{label}: {100 * comp:.1f} % of the surface within "
                                    f"{100 * tol:.0f} cm of a point (green)")
    m = ref.in_roi
    col = np.where(done[m, None], [[0.1, 0.65, 0.2]], [[0.85, 0.15, 0.1]])
    ax.scatter(ref.points[m, 0], ref.points[m, 1], c=col, s=0.6, linewidths=0, marker="s")
    return _png(fig, plt)


def _rerun(path: Path, truth: Truth, ref: ev.Reference, done: np.ndarray, pts: np.ndarray,
           dist: np.ndarray, C: np.ndarray, R: np.ndarray, intr: Intrinsics,
           label: str) -> None:
    """The truth mesh coloured by completeness, the cloud by error, the cameras."""
    import matplotlib
    import rerun as rr
    rec = rr.RecordingStream("fly-plan-sim", recording_id=f"sim-{label}")
    rec.save(str(path))
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    from mission.rerun_log import grid_mesh
    step = max(1, int(np.ceil(np.sqrt(truth.height_m.size / 250_000))))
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


# --- the command ------------------------------------------------------------------------
def _case_key(bundle: SiteBundle) -> str | None:
    name = bundle.site.name.lower()
    return "case1" if "case1" in name else "case2" if "case2" in name else None


def simulate_site(bundle: SiteBundle, out_dir: str | Path, plans: list[str] | None = None,
                  flight_dir: str | Path | None = None, options: SimOptions = SimOptions(),
                  stage: Callable[[str, str, int, int], None] = lambda p, s, k, n: None
                  ) -> dict:
    """Simulate each plan of ``out_dir/plan.json`` (planned first when absent) or the
    executed poses of ``flight_dir``; writes ``out_dir/sim/...``; returns the report."""
    from mission.planfile import read_plans
    out = Path(out_dir)
    intr = intrinsics_for(bundle.site.camera, options.scale)
    jobs: list[tuple[str, list[SimPose], Path | None]] = []
    if flight_dir is not None:
        fd = Path(flight_dir)
        poses = flight_poses(bundle, fd)
        photos = fd / "photos"
        jobs.append(("flight", poses, photos if photos.is_dir() and all(
            (photos / p.name).is_file() for p in poses) else None))
    else:
        plan_path = out / "plan.json"
        if not plan_path.is_file():
            from mission.planning import plan_site
            stage("plan", "planning", 0, 0)
            plan_site(bundle, out)
        all_plans = read_plans(plan_path, bundle.frame)
        for name in plans or SIM_PLANS:
            if name not in all_plans:
                raise ConfigError(f"--plans {name}: {plan_path} has {', '.join(all_plans)}")
            jobs.append((name, plan_poses(bundle, all_plans[name], options), None))
    stage("truth", "ground truth", 0, 0)
    t0 = time.perf_counter()
    truth = make_truth(bundle, options, intr)
    ref = ev.reference_surface(truth)
    truth_s = time.perf_counter() - t0
    results = {}
    for name, poses, photo_dir in jobs:
        results[name] = simulate_poses(bundle, truth, ref, poses, intr, out / "sim" / name,
                                       options, name, lambda s, k, n, nm=name: stage(nm, s, k, n),
                                       photo_dir)
    report = {"site": bundle.site.name, "truth_s": round(truth_s, 3),
              "options": {k: v for k, v in options.__dict__.items()}, "plans": results}
    write_text_atomic(out / "sim" / "report.md", table11_markdown(bundle, report))
    write_json_atomic(out / "sim" / "report.json", _clean(report))
    return report


def table11_markdown(bundle: SiteBundle, report: dict) -> str:
    """The paper's Table 11 for this site, beside the paper's numbers where it has them."""
    case = _case_key(bundle)
    paper = PAPER_TABLE11.get(case, {})
    opts = report["options"]
    lines = [f"# Reconstruction simulation: {report['site']}", "",
             f"Rendered at {opts['scale']} of the camera's pixels per side; COLMAP "
             f"{'triangulation from the true poses (fast)' if opts['fast'] else 'incremental mapping'}"
             f", sparse cloud. Completeness: share of the ROI's true surface area within the "
             f"tolerance of a reconstructed point (sparse, so not the paper's dense figure).",
             "", "| View plan | Images (registered) | Points | Gaussian mean error (cm) | "
             "Std (cm) | 95th pct (cm) | Completeness (%) | Steep faces (%) | paper: mean / "
             "std / p95 (cm), completeness (%) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for name, m in report["plans"].items():
        def cm(key):
            v = m.get(key)
            return f"{100 * v:.2f}" if v is not None else "–"
        p = paper.get(name)
        ptxt = f"{p[0]} / {p[1]} / {p[2]}, {p[4]}" if p else "–"
        cs = m.get("completeness_steep")
        lines.append(
            f"| {name} | {m['n_images']} ({m.get('registered_images', 0)}) | "
            f"{m.get('n_points', 0)} | {cm('mean_error_m')} | {cm('std_error_m')} | "
            f"{cm('p95_error_m')} | {100 * (m.get('completeness') or 0):.2f} | "
            f"{'–' if cs is None else f'{100 * cs:.2f}'} | {ptxt} |")
    lines += ["", "Stage timings (s):", "", "| View plan | render | features | matching | "
              "mapping | evaluation | total |", "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name, m in report["plans"].items():
        t = m.get("timings_s", {})
        lines.append(f"| {name} | " + " | ".join(
            f"{t[k]:.1f}" if k in t else "–" for k in ("render_s", "features_s", "matching_s",
                                                       "mapping_s", "evaluation_s", "total_s"))
            + " |")
    return "\n".join(lines) + "\n"
