"""The photos of a simulated survey: the poses to render (a plan's, with GPS error in the
tags, or a flight's, at the vehicle's true pose), their EXIF/XMP tags as a DJI drone
writes them, and the rendering into JPEG files."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

import numpy as np

from mission.errors import ConfigError, InputFileError
from mission.site import SiteBundle
from planner.camera import Camera
from reconstruction.options import SimOptions
from reconstruction.render import Intrinsics, intrinsics_for, render, rotation_cam_from_world
from reconstruction.truth import Truth, make_truth

PLAN_PHOTO_INTERVAL_S = 4.0  # capture times of a plan's photos, one every this often
SEED_STRIDE = 100_003  # a prime: each batch of photos gets its own noise seed
EARTH_TONE_RGB = (1.0, 0.93, 0.82)  # the rendered grey, slightly warm
JPEG_QUALITY = 92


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
                    float(views[k, 4]), 0.0, t0 + PLAN_PHOTO_INTERVAL_S * k) for k in range(len(views))]


def flight_poses(bundle: SiteBundle, flight_dir: Path) -> list[SimPose]:
    """Photos of a flight: from its captures.jsonl, rendered at the vehicle's true pose
    where the simulator recorded it (``true_*`` keys), tagged with the recorded one."""
    from mission.flight.record import read_captures
    from mission.logs.record import read_records, record_time_s
    from mission.rescore import captures_to_views
    path = Path(flight_dir) / "captures.jsonl"
    if not path.is_file():
        raise InputFileError(f"{path}: no flight record (give DIR/flight of a flown site)")
    # checked as rescore checks it; both altitudes filled (the tags carry both)
    recs = read_records(path, bundle.home_alt_amsl_m)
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
    R = rotation_cam_from_world(true[:, 3], true[:, 4], [r["roll_deg"] for r in recs])
    out = []
    for k, r in enumerate(recs):
        t = record_time_s(r) or 0.0
        out.append(SimPose(f"IMG_{r['image_index'] + 1:04d}.jpg", true[k, :3], R[k],
                           tagged[k, :3], r["lat_deg"], r["lon_deg"], r["alt_amsl_m"],
                           r["alt_rel_m"], r["azimuth_deg"], r["elevation_deg"],
                           r["roll_deg"], t))
    return out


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


def render_photos(camera: Camera, truth: Truth, poses: list[SimPose], intr: Intrinsics,
                  photo_dir: Path, options: SimOptions,
                  progress: Callable[[int, int], None] = lambda k, n: None) -> list[str]:
    """Render and write every pose's photo (JPEG, EXIF + XMP); returns the file names."""
    from PIL import Image
    photo_dir.mkdir(parents=True, exist_ok=True)
    batch = max(options.threads, 1) * 2
    for k0 in range(0, len(poses), batch):
        chunk = poses[k0:k0 + batch]
        imgs = render(truth, intr, np.array([p.centre_enu_m for p in chunk]),
                      np.array([p.R for p in chunk]), options.noise_dn,
                      seed=options.seed * SEED_STRIDE + k0)
        for p, img in zip(chunk, imgs):
            rgb = np.stack([(img * k).astype(np.uint8) for k in EARTH_TONE_RGB], axis=-1)
            exif, xmp = photo_tags(p, camera.name, camera.focal_length_mm)
            tmp = photo_dir / (p.name + ".part")
            Image.fromarray(rgb).save(tmp, format="JPEG", quality=JPEG_QUALITY, exif=exif, xmp=xmp)
            tmp.replace(photo_dir / p.name)
        progress(min(k0 + batch, len(poses)), len(poses))
    return [p.name for p in poses]


def render_flight_photos(bundle: SiteBundle, flight_dir: Path,
                         options: SimOptions = SimOptions(),
                         progress: Callable[[int, int], None] = lambda k, n: None) -> Path:
    """The photos of a flight (``flight_dir/photos/``), rendered at the true poses and
    tagged with the recorded ones, as the drone's camera would have taken them."""
    intr = intrinsics_for(bundle.site.camera, options.scale)
    poses = flight_poses(bundle, flight_dir)
    truth = make_truth(bundle, options, intr)
    photo_dir = Path(flight_dir) / "photos"
    render_photos(bundle.site.camera, truth, poses, intr, photo_dir, options, progress)
    return photo_dir

