"""Plan files (``plan.json``): every plan's images in the local frame and in WGS84.

Images are written with ``east_m``, ``north_m``, ``up_m`` (local frame, up = AMSL),
``lat_deg``, ``lon_deg``, ``alt_amsl_m``, ``azimuth_deg`` (grid north in the local frame;
``azimuth_true_deg`` beside it from true north) and ``elevation_deg``. A plan file read
back needs either the local coordinates or lat/lon/alt_amsl.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from mission.errors import ConfigError, InputFileError
from mission.frames import LocalFrame


def images_to_json(views: np.ndarray, frame: LocalFrame) -> list[dict]:
    """Views (n, 5) -> list of image dicts with local and WGS84 coordinates."""
    views = np.asarray(views, float)
    lon, lat = frame.enu2lonlat(views[:, 0], views[:, 1])
    az_true = frame.grid2true_azimuth_deg(views[:, 3], views[:, 0], views[:, 1])
    out = []
    for k, v in enumerate(views):
        out.append({
            "index": k, "east_m": round(float(v[0]), 4), "north_m": round(float(v[1]), 4),
            "up_m": round(float(v[2]), 4), "lat_deg": round(float(lat[k]), 9),
            "lon_deg": round(float(lon[k]), 9), "alt_amsl_m": round(float(v[2]), 4),
            "azimuth_deg": round(float(v[3]) % 360.0, 4),
            "azimuth_true_deg": round(float(az_true[k]), 4),
            "elevation_deg": round(float(v[4]), 4)})
    return out


# What a plan image may hold: (low, high) per key. Elevation -90 is nadir, 0 the
# horizon (the planner never looks up); azimuths beyond one turn either way are typos.
IMAGE_RANGES = {
    "east_m": (-1e6, 1e6), "north_m": (-1e6, 1e6), "up_m": (-1000.0, 1e5),
    "lat_deg": (-90.0, 90.0), "lon_deg": (-180.0, 180.0), "alt_amsl_m": (-1000.0, 1e5),
    "azimuth_deg": (-360.0, 360.0), "azimuth_true_deg": (-360.0, 360.0),
    "elevation_deg": (-90.0, 0.0),
}


def _image_value(im: dict, key: str, where: str) -> float:
    """``im[key]`` as a float within IMAGE_RANGES; ConfigError naming the value otherwise."""
    from mission.config import show

    v = im[key]
    lo, hi = IMAGE_RANGES[key]
    allowed = f"must be a number in [{lo:g}, {hi:g}]"
    if isinstance(v, bool) or not isinstance(v, (int, float)) or \
            (isinstance(v, int) and abs(v) > 2 ** 53):
        raise ConfigError(f"{where}.{key} = {show(v)}: {allowed}")
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ConfigError(f"{where}.{key} = {show(v)}: {allowed}")
    return float(v)


def images_from_json(images: list, frame: LocalFrame | None, where: str) -> np.ndarray:
    """List of image dicts -> views (n, 5)."""
    if not isinstance(images, list) or not images:
        raise ConfigError(f"{where}: 'images' must be a non-empty list")
    rows = []
    for k, im in enumerate(images):
        at = f"{where}: images[{k}]"
        if not isinstance(im, dict):
            raise ConfigError(f"{at} must be a mapping")
        try:
            if "east_m" in im:
                e, n, u = (_image_value(im, key, at) for key in ("east_m", "north_m", "up_m"))
                az = _image_value(im, "azimuth_deg", at)
            elif frame is not None:
                lat, lon = _image_value(im, "lat_deg", at), _image_value(im, "lon_deg", at)
                ee, nn = frame.lonlat2enu(lon, lat)
                e, n, u = float(ee), float(nn), _image_value(im, "alt_amsl_m", at)
                az = float(frame.true2grid_azimuth_deg(
                    _image_value(im, "azimuth_true_deg", at), e, n)) \
                    if "azimuth_true_deg" in im else _image_value(im, "azimuth_deg", at)
            else:
                raise KeyError("east_m")
            rows.append([e, n, u, az, _image_value(im, "elevation_deg", at)])
        except KeyError as exc:
            raise ConfigError(f"{at} lacks key {exc.args[0]!r} (need east_m, "
                              f"north_m, up_m or lat_deg, lon_deg, alt_amsl_m; azimuth_deg, "
                              f"elevation_deg)") from None
    views = np.array(rows)
    if not np.all(np.isfinite(views)):
        raise ConfigError(f"{where}: image positions outside the site's projection")
    return views


def read_plans(path: str | Path, frame: LocalFrame | None = None) -> dict[str, np.ndarray]:
    """Plans of a plan file: ``{"plans": {name: {"images": [...]}}}`` or ``{"images": [...]}``."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: plan file not found")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the plan file ({exc})") from None
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, 4300-digit integers
        raise ConfigError(f"{path}: not a readable JSON plan file "
                          f"({str(exc)[:80] or 'nested too deeply'})") from None
    if isinstance(doc, dict) and isinstance(doc.get("plans"), dict):
        if not doc["plans"]:
            raise ConfigError(f"{path}: plans = {{}}: must name at least one plan")
        return {name: images_from_json(p.get("images") if isinstance(p, dict) else None,
                                       frame, f"{path}: plans.{name}")
                for name, p in doc["plans"].items()}
    if isinstance(doc, dict) and "images" in doc:
        return {path.stem: images_from_json(doc["images"], frame, str(path))}
    raise ConfigError(f"{path}: a plan file needs 'plans' (a mapping) or 'images' (a list)")
