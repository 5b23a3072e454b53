"""From a site file to the planner's :class:`planner.site.Site` and its local frame."""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission.config import SiteConfig, check_lonlat_polygon
from mission.errors import ConfigError, InputFileError
from mission.frames import LocalFrame, utm_crs_wkt
from planner.camera import Camera, preset
from planner.errors import PlannerError
from planner.geometry import polygon_centroid_m
from planner.scoring import Weights
from planner.site import Site, Survey


@dataclass(frozen=True, eq=False)
class SiteBundle:
    """A built site with the frame that ties it to WGS84 and the config it came from."""

    config: SiteConfig
    site: Site
    frame: LocalFrame
    home_alt_amsl_m: float
    dem: object = None  # the full-resolution DemGrid the terrain came from


def read_roi_file(path: Path) -> tuple[tuple[float, float], ...]:
    """The first polygon's outer ring, [lon, lat] pairs, of a KML or GeoJSON file."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the ROI file ({exc})") from None
    if path.suffix.lower() == ".kml":
        try:
            root = ET.fromstring(text)
        except ET.ParseError as exc:
            raise ConfigError(f"{path}: malformed KML ({exc})") from None
        for el in root.iter():
            if el.tag.split("}")[-1] == "Polygon":
                for sub in el.iter():
                    if sub.tag.split("}")[-1] == "coordinates" and sub.text:
                        pts = [[float(c) for c in tok.split(",")[:2]]
                               for tok in sub.text.split()]
                        return check_lonlat_polygon(pts, f"{path}: Polygon coordinates")
        raise ConfigError(f"{path}: no Polygon with coordinates in the KML file")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: malformed GeoJSON ({exc})") from None
    geoms = []
    stack = [doc]
    while stack:
        g = stack.pop(0)
        if not isinstance(g, dict):
            continue
        kind = g.get("type")
        if kind == "FeatureCollection":
            stack.extend(g.get("features", []))
        elif kind == "Feature":
            stack.append(g.get("geometry"))
        elif kind in ("Polygon", "MultiPolygon"):
            geoms.append(g)
    if not geoms:
        raise ConfigError(f"{path}: no Polygon or MultiPolygon in the GeoJSON file")
    g = geoms[0]
    ring = g["coordinates"][0] if g["type"] == "Polygon" else g["coordinates"][0][0]
    return check_lonlat_polygon(ring, f"{path}: polygon coordinates")


def make_camera(config: SiteConfig) -> Camera:
    c = config.camera
    if c.preset:
        return preset(c.preset)
    return Camera(c.sensor_width_mm, c.focal_length_mm, c.image_width_px, c.image_height_px,
                  c.sensor_height_mm)


def build_site(config: SiteConfig) -> SiteBundle:
    """Load the terrain, place the ROI and home in the local frame, assemble the Site."""
    from planner.synthetic import synthetic_heights
    from planner.terrain import dem_from_array, load_dem, make_terrain

    roi_ll = config.roi.polygon_lonlat_deg or read_roi_file(config.roi.file)
    roi_ll = np.array(roi_ll, dtype=float)
    t = config.terrain
    camera = make_camera(config)
    try:
        if t.dem is not None:
            dem = load_dem(t.dem, t.crs)
            crs_wkt = dem.crs_wkt
        else:
            centre = roi_ll.mean(axis=0)
            crs_wkt = _synthetic_crs(t.crs, centre)
        frame0 = LocalFrame(crs_wkt, 0.0, 0.0)
        e, n = frame0.lonlat2enu(roi_ll[:, 0], roi_ll[:, 1])
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(n))):
            raise ConfigError(f"{config.path}: the ROI cannot be projected into the site's CRS")
        centroid = polygon_centroid_m(np.stack([e, n], axis=1))
        origin = (round(float(centroid[0]), 2), round(float(centroid[1]), 2))
        frame = LocalFrame(crs_wkt, *origin)
        roi_local = np.stack([e - origin[0], n - origin[1]], axis=1)
        if t.synthetic is not None:
            s = t.synthetic
            heights = synthetic_heights(s.kind, s.size_m, s.resolution_m, s.seed)
            heights = heights + s.base_alt_amsl_m
            ny, nx = heights.shape
            dem = dem_from_array(heights, origin[0] - nx * s.resolution_m / 2,
                                 origin[1] - ny * s.resolution_m / 2, s.resolution_m, crs_wkt,
                                 f"synthetic:{s.kind}(seed={s.seed})")
        grid_agl = camera.distance_for_gsd_m(config.survey.gsd_m)
        margin = t.margin_m if t.margin_m is not None else \
            max(10.0, 0.5 * camera.footprint_m(grid_agl)[0])
        terrain = make_terrain(dem, roi_local, origin, t.planning_resolution_m, margin)
    except PlannerError as exc:
        raise ConfigError(f"{config.path}: {exc}") from None
    if config.home is not None:
        he, hn = frame.lonlat2enu(config.home.lon_deg, config.home.lat_deg)
        hxy = np.array([float(he), float(hn)])
    else:
        hxy = roi_local[0]
    xmin, ymin, xmax, ymax = terrain.extent_m
    if not (xmin <= hxy[0] <= xmax and ymin <= hxy[1] <= ymax):
        raise ConfigError(f"{config.path}: home ({hxy[0]:.1f} m E, {hxy[1]:.1f} m N of the "
                          f"ROI centroid) lies outside the planning terrain")
    hz = float(terrain.raw_height_at(hxy[0], hxy[1]))  # the real ground, not the smoothed
    sv, veh = config.survey, config.vehicle
    survey = Survey(sv.gsd_m, sv.max_gsd_m, sv.front_overlap, sv.side_overlap, sv.agl_m,
                    sv.elevation_deg, sv.n_images, sv.grid_azimuth_deg, sv.altitude_mode,
                    veh.min_clearance_m, veh.max_agl_m)
    w = config.optimizer.weights
    site = Site(config.name, terrain, camera, survey, np.array([hxy[0], hxy[1], hz]),
                Weights(w.coverage, w.functional), config.scoring.occlusion,
                info={"margin_m": margin})
    if not math.isfinite(site.max_range_m):
        raise ConfigError(f"{config.path}: camera range is not finite")
    return SiteBundle(config, site, frame, hz, dem)


def _synthetic_crs(crs: str | None, centre_lonlat: np.ndarray) -> str:
    if crs is None:
        return utm_crs_wkt(float(centre_lonlat[0]), float(centre_lonlat[1]))
    from pyproj import CRS
    c = CRS.from_user_input(crs)
    if not c.is_projected:
        raise ConfigError(f"terrain.crs = {crs!r}: a synthetic terrain needs a projected CRS "
                          f"in metres (e.g. a UTM zone)")
    return c.to_wkt()


def load_site(path: str | Path) -> SiteBundle:
    """Read a site file and build its site."""
    from mission.config import load_site_config
    return build_site(load_site_config(path))
