"""Sparse reconstruction of a set of photos with COLMAP (pycolmap, CPU).

Known intrinsics (PINHOLE, fixed in bundle adjustment); image pairs from the known
footprints (:func:`footprint_pairs`) or spatial matching on the GPS tags; then either
incremental mapping (the realistic run: COLMAP estimates every pose) or triangulation
from known poses (``fast``). COLMAP's dense stereo needs CUDA: the dense cloud is
:mod:`reconstruction.dense`'s (OpenCV).

pycolmap is imported only here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from reconstruction.errors import MappingError
from reconstruction.render import Intrinsics, project


# Global bundle adjustment after every 30 % growth of the model instead of 10 %, and
# without the points that add no coverage: half of the mapping time on case 1, camera
# centres still within ~1 cm (local bundle adjustment runs after every image regardless).
MAPPING: dict = {"ba_global_frames_ratio": 1.3, "ba_global_points_ratio": 1.3,
                 "mapper.ba_global_ignore_redundant_points3D": True}


@dataclass(frozen=True, eq=False)
class SparseModel:
    """The reconstruction: ``points`` (k, 3) in COLMAP's frame, per-point reprojection
    error (px) and track length; estimated camera centres and ``rotations``
    (R_cam_from_world, (3, 3)) by image name; timings (s)."""

    points: np.ndarray
    error_px: np.ndarray
    track_length: np.ndarray
    centres: dict[str, np.ndarray]
    n_images: int
    timings_s: dict = field(default_factory=dict)
    mode: str = "incremental"
    rotations: dict[str, np.ndarray] = field(default_factory=dict)


def footprint_pairs(names: list[str], intr: Intrinsics, centre_enu_m: np.ndarray,
                    R_cam_from_world: np.ndarray, surface_points_enu_m: np.ndarray,
                    min_overlap: float = 0.1, max_partners: int | None = None
                    ) -> list[tuple[str, str]]:
    """Pairs of images whose footprints on the surface overlap by at least
    ``min_overlap`` of the smaller one (surface points inside both frames).

    ``max_partners``: keep for each image only its ``max_partners`` most-overlapping
    partners (a pair stays when either image keeps it) -- what GPS priors do for a
    photogrammetrist: matching cost grows with the pairs, and a photo's far, thin overlaps
    add little to a well-connected block."""
    uv, z = project(surface_points_enu_m, intr, centre_enu_m, R_cam_from_world)
    inside = (z > 0) & (uv[..., 0] >= 0) & (uv[..., 0] < intr.width_px) & \
        (uv[..., 1] >= 0) & (uv[..., 1] < intr.height_px)
    v = inside.astype(np.float32)
    common = v @ v.T
    size = v.sum(axis=1)
    smaller = np.minimum(size[:, None], size[None, :])
    share = common / np.maximum(smaller, 1)
    ok = share >= min_overlap
    np.fill_diagonal(ok, False)
    if max_partners is not None and max_partners < len(names) - 1:
        rank = np.argsort(-np.where(ok, share, -1.0), axis=1, kind="stable")
        keep = np.zeros_like(ok)
        np.put_along_axis(keep, rank[:, :max_partners], True, axis=1)
        ok &= keep | keep.T
    ii, jj = np.nonzero(np.triu(ok, 1))
    return [(names[i], names[j]) for i, j in zip(ii, jj)]


def reconstruct(image_dir: Path, names: list[str], intr: Intrinsics, work_dir: Path,
                pairs: list[tuple[str, str]] | None = None, known_poses: dict | None = None,
                threads: int = 2, max_features: int = 4096,
                stage: Callable[[str], None] = lambda s: None,
                mapping: dict | None = None) -> SparseModel:
    """Features, matching and mapping of ``names`` in ``image_dir``.

    ``pairs``: image pairs to match (None: spatial matching on the photos' GPS tags).
    ``known_poses``: {name: (R_cam_from_world (3, 3), centre (3,))} for the fast mode
    (triangulation from known poses); None: incremental mapping.
    ``mapping``: COLMAP incremental-pipeline settings over :data:`MAPPING` (``"a.b"``
    names a nested one).
    """
    import pycolmap
    work_dir = Path(work_dir)
    work_dir.mkdir(parents=True, exist_ok=True)
    db_path = work_dir / "database.db"
    if db_path.exists():
        db_path.unlink()
    timings = {}
    t0 = time.perf_counter()
    stage("features")
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "PINHOLE"
    reader.camera_params = f"{intr.focal_px},{intr.focal_px},{intr.cx_px},{intr.cy_px}"
    ext = pycolmap.FeatureExtractionOptions()
    ext.num_threads = threads
    ext.use_gpu = False
    ext.sift.max_num_features = max_features
    # No up-sampled first octave: 4x less work; the rendered photos are sharp at 1 px.
    ext.sift.first_octave = 0
    pycolmap.extract_features(db_path, image_dir, image_names=names,
                              camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=ext, device=pycolmap.Device.cpu)
    timings["features_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    stage("matching")
    mopt = pycolmap.FeatureMatchingOptions()
    mopt.num_threads = threads
    mopt.use_gpu = False
    if pairs is not None:
        if not pairs:
            raise MappingError("no two photos overlap: nothing to match")
        pair_file = work_dir / "pairs.txt"
        pair_file.write_text("".join(f"{a} {b}\n" for a, b in pairs))
        popt = pycolmap.ImportedPairingOptions()
        popt.match_list_path = str(pair_file)
        pycolmap.match_image_pairs(db_path, matching_options=mopt, pairing_options=popt,
                                   device=pycolmap.Device.cpu)
    else:
        pycolmap.match_spatial(db_path, matching_options=mopt, device=pycolmap.Device.cpu)
    timings["matching_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    stage("mapping" if known_poses is None else "triangulation")
    sparse = work_dir / "sparse"
    sparse.mkdir(exist_ok=True)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = threads
    opts.ba_refine_focal_length = False
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.random_seed = 1
    for key, value in {**MAPPING, **(mapping or {})}.items():
        *path, last = key.split(".")
        target = opts
        for part in path:
            target = getattr(target, part)
        setattr(target, last, value)
    if known_poses is None:
        recs = pycolmap.incremental_mapping(db_path, image_dir, sparse, options=opts)
        if not recs:
            raise MappingError(f"COLMAP registered no image pair of {len(names)} "
                                      f"photos (too few matches)")
        rec = max(recs.values(), key=lambda r: r.num_reg_images())
        mode = "incremental"
    else:
        rec = _known_pose_model(pycolmap, db_path, known_poses)
        rec = pycolmap.triangulate_points(rec, db_path, image_dir, sparse, options=opts)
        mode = "fast"
    timings["mapping_s"] = time.perf_counter() - t0
    rec.write(sparse)
    rec.export_PLY(str(work_dir / "sparse.ply"))
    pts = rec.points3D
    xyz = np.array([p.xyz for p in pts.values()]).reshape(-1, 3)
    err = np.array([p.error for p in pts.values()])
    tl = np.array([p.track.length() for p in pts.values()])
    posed = [im for im in rec.images.values() if im.has_pose]
    centres = {im.name: np.asarray(im.projection_center()) for im in posed}
    rotations = {im.name: np.asarray(im.cam_from_world().rotation.matrix()) for im in posed}
    return SparseModel(xyz, err, tl, centres, len(names), timings, mode, rotations)


def _known_pose_model(pycolmap, db_path: Path, known_poses: dict):
    """A reconstruction with the database's cameras and images at the known poses."""
    db = pycolmap.Database.open(db_path)
    try:
        rec = pycolmap.Reconstruction()
        for cam in db.read_all_cameras():
            rec.add_camera_with_trivial_rig(cam)
        for im in db.read_all_images():
            R, c = known_poses[im.name]
            R = np.asarray(R, float)
            pose = pycolmap.Rigid3d(pycolmap.Rotation3d(R), -R @ np.asarray(c, float))
            image = pycolmap.Image(name=im.name, camera_id=im.camera_id, image_id=im.image_id)
            rec.add_image_with_trivial_frame(image, pose)
    finally:
        db.close()
    return rec
