"""Plan files (``plan.json``): every plan's images in the local frame and in WGS84.

Images are written with ``east_m``, ``north_m``, ``up_m`` (local frame, up = AMSL),
``lat_deg``, ``lon_deg``, ``alt_amsl_m``, ``azimuth_deg`` (grid north in the local frame;
``azimuth_true_deg`` beside it from true north) and ``elevation_deg``. A plan file read
back needs either the local coordinates or lat/lon/alt_amsl.
"""

from __future__ import annotations

import json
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


def images_from_json(images: list, frame: LocalFrame | None, where: str) -> np.ndarray:
    """List of image dicts -> views (n, 5)."""
    if not isinstance(images, list) or not images:
        raise ConfigError(f"{where}: 'images' must be a non-empty list")
    rows = []
    for k, im in enumerate(images):
        if not isinstance(im, dict):
            raise ConfigError(f"{where}: images[{k}] must be a mapping")
        try:
            if "east_m" in im:
                e, n, u = float(im["east_m"]), float(im["north_m"]), float(im["up_m"])
                az = float(im["azimuth_deg"])
            elif frame is not None:
                ee, nn = frame.lonlat2enu(float(im["lon_deg"]), float(im["lat_deg"]))
                e, n, u = float(ee), float(nn), float(im["alt_amsl_m"])
                az = float(frame.true2grid_azimuth_deg(float(im["azimuth_true_deg"]), e, n)) \
                    if "azimuth_true_deg" in im else float(im["azimuth_deg"])
            else:
                raise KeyError("east_m")
            rows.append([e, n, u, az, float(im["elevation_deg"])])
        except KeyError as exc:
            raise ConfigError(f"{where}: images[{k}] lacks key {exc.args[0]!r} (need east_m, "
                              f"north_m, up_m or lat_deg, lon_deg, alt_amsl_m; azimuth_deg, "
                              f"elevation_deg)") from None
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: images[{k}] has a non-numeric value") from None
    views = np.array(rows)
    if not np.all(np.isfinite(views)):
        raise ConfigError(f"{where}: non-finite image values")
    return views


def read_plans(path: str | Path, frame: LocalFrame | None = None) -> dict[str, np.ndarray]:
    """Plans of a plan file: ``{"plans": {name: {"images": [...]}}}`` or ``{"images": [...]}``."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: plan file not found")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: not a readable JSON plan file ({exc})") from None
    if isinstance(doc, dict) and isinstance(doc.get("plans"), dict):
        return {name: images_from_json(p.get("images") if isinstance(p, dict) else None,
                                       frame, f"{path}: plans.{name}")
                for name, p in doc["plans"].items()}
    if isinstance(doc, dict) and "images" in doc:
        return {path.stem: images_from_json(doc["images"], frame, str(path))}
    raise ConfigError(f"{path}: a plan file needs 'plans' (a mapping) or 'images' (a list)")
