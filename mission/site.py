"""From a site file to the planner's :class:`planner.site.Site` and its local frame."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mission.config import SiteConfig, check_lonlat_polygon, show
from mission.errors import ConfigError, InputFileError
from mission.frames import LocalFrame, utm_crs_wkt
from planner.camera import Camera, preset
from planner.errors import PlannerError
from planner.ga import GAParams
from planner.geometry import polygon_area_m2, polygon_centroid_m
from planner.site import Site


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
        return _kml_ring(path, text)
    return _geojson_ring(path, text)


def _kml_ring(path: Path, text: str) -> tuple[tuple[float, float], ...]:
    """The outer ring of the first KML Polygon that has coordinates."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ConfigError(f"{path}: malformed KML ({exc})") from None
    for el in root.iter():
        if el.tag.split("}")[-1] != "Polygon":
            continue
        for sub in el.iter():
            if sub.tag.split("}")[-1] == "coordinates" and sub.text and sub.text.strip():
                pts = []
                for tok in sub.text.split():
                    try:
                        pts.append([float(c) for c in tok.split(",")[:2]])
                    except ValueError:
                        raise ConfigError(
                            f"{path}: Polygon coordinates: {show(tok)} is not lon,lat[,alt] "
                            f"(numbers in degrees, separated by commas)") from None
                return check_lonlat_polygon(pts, f"{path}: Polygon coordinates")
    raise ConfigError(f"{path}: no Polygon with coordinates in the KML file")


def _geojson_ring(path: Path, text: str) -> tuple[tuple[float, float], ...]:
    """The outer ring of the first GeoJSON Polygon or MultiPolygon."""
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise ConfigError(f"{path}: malformed GeoJSON ({str(exc)[:80]})") from None
    stack = [doc]
    while stack:
        g = stack.pop(0)
        if not isinstance(g, dict):
            continue
        kind = g.get("type")
        if kind == "FeatureCollection" and isinstance(g.get("features"), list):
            stack.extend(g["features"])
        elif kind == "Feature":
            stack.append(g.get("geometry"))
        elif kind in ("Polygon", "MultiPolygon"):
            coords = g.get("coordinates")
            depth = 1 if kind == "Polygon" else 2  # rings of a Polygon, of its first part
            ring = coords
            for _ in range(depth):
                ring = ring[0] if isinstance(ring, list) and ring else None
            if ring is None:
                raise ConfigError(
                    f"{path}: {kind} coordinates = {show(coords)}: must hold "
                    f"{'a list of rings' if depth == 1 else 'a list of polygons'} of "
                    f"[lon, lat] pairs")
            return check_lonlat_polygon(ring, f"{path}: {kind} coordinates")
    raise ConfigError(f"{path}: no Polygon or MultiPolygon in the GeoJSON file")


def make_camera(config: SiteConfig) -> Camera:
    c = config.camera
    if c.preset:
        return preset(c.preset)
    return Camera(c.sensor_width_mm, c.focal_length_mm, c.image_width_px, c.image_height_px,
                  c.sensor_height_mm)


@dataclass(frozen=True, eq=False)
class Placement:
    """A site file's geometry, checked, before any terrain is made: the ROI in the local
    frame, the frame, the camera, the terrain margin and the DEM (None if synthetic)."""

    roi_local: np.ndarray
    frame: LocalFrame
    camera: Camera
    margin_m: float
    dem: object


def place_site(config: SiteConfig) -> Placement:
    """The validation stage of :func:`build_site`: read the ROI and the DEM file, project
    the ROI, check its area and the memory the plan would need. Nothing big is allocated,
    so every bad value ends here in one line, fast."""
    from planner.terrain import load_dem

    roi_ll = np.array(config.roi.polygon_lonlat_deg or read_roi_file(config.roi.file),
                      dtype=float)
    t = config.terrain
    try:
        camera = make_camera(config)
        dem = load_dem(t.dem, t.crs) if t.dem is not None else None
        crs_wkt = dem.crs_wkt if dem is not None else _synthetic_crs(t.crs, roi_ll.mean(axis=0))
        e, n = LocalFrame(crs_wkt, 0.0, 0.0).lonlat2enu(roi_ll[:, 0], roi_ll[:, 1])
        if not (np.all(np.isfinite(e)) and np.all(np.isfinite(n))):
            raise ConfigError(f"{config.path}: the ROI cannot be projected into the site's CRS")
        centroid = polygon_centroid_m(np.stack([e, n], axis=1))
        origin = (round(float(centroid[0]), 2), round(float(centroid[1]), 2))
        roi_local = np.stack([e - origin[0], n - origin[1]], axis=1)
        check_roi_area(config, roi_local)
        grid_agl = camera.distance_for_gsd_m(config.survey.gsd_m)
    except PlannerError as exc:
        raise ConfigError(f"{config.path}: {exc}") from None
    margin = t.margin_m if t.margin_m is not None else \
        max(10.0, 0.5 * camera.footprint_m(grid_agl)[0])
    check_resources(config, camera, roi_local, margin)
    return Placement(roi_local, LocalFrame(crs_wkt, *origin), camera, margin, dem)


def build_site(config: SiteConfig) -> SiteBundle:
    """Load the terrain, place the ROI and home in the local frame, assemble the Site."""
    from planner.synthetic import synthetic_heights
    from planner.terrain import dem_from_array, make_terrain

    p = place_site(config)
    t, frame, roi_local, dem = config.terrain, p.frame, p.roi_local, p.dem
    try:
        if t.synthetic is not None:
            s = t.synthetic
            heights = synthetic_heights(s.kind, s.size_m, s.resolution_m, s.seed)
            heights = heights + s.base_alt_amsl_m
            ny, nx = heights.shape
            dem = dem_from_array(heights, frame.origin_e_m - nx * s.resolution_m / 2,
                                 frame.origin_n_m - ny * s.resolution_m / 2, s.resolution_m,
                                 frame.crs_wkt, f"synthetic:{s.kind}(seed={s.seed})")
        terrain = make_terrain(dem, roi_local, (frame.origin_e_m, frame.origin_n_m),
                               t.planning_resolution_m, p.margin_m)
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
    # No photo may break the vehicle's limits over the raw DEM (Site.clip_views).
    survey = dataclasses.replace(config.survey, min_clearance_m=config.vehicle.min_clearance_m,
                                 max_agl_m=config.vehicle.max_agl_m)
    site = Site(config.name, terrain, p.camera, survey, np.array([hxy[0], hxy[1], hz]),
                config.weights, config.scoring.occlusion, info={"margin_m": p.margin_m})
    if not math.isfinite(site.max_range_m):
        raise ConfigError(f"{config.path}: camera range is not finite")
    return SiteBundle(config, site, frame, hz, dem)


# A site needs an ROI of at least this many planning cells (a smaller one has no point).
MIN_ROI_CELLS = 4
# Bytes per cell of the planning grid (heights, normals, indices), per cell of a
# synthetic DEM, per view of each individual (5 float64 in parents, children and
# scratch) and per terrain point of each individual scored (mask and counts).
BYTES_PER_GRID_CELL = 96
BYTES_PER_DEM_CELL = 32
BYTES_PER_VIEW = 160
BYTES_PER_POINT_PLAN = 3


def check_roi_area(config: SiteConfig, roi_local: np.ndarray) -> None:
    """Refuse an ROI smaller than MIN_ROI_CELLS planning cells."""
    res = config.terrain.planning_resolution_m
    area = polygon_area_m2(roi_local)
    if area < MIN_ROI_CELLS * res * res:
        key = "roi.file" if config.roi.file is not None else "roi.polygon_lonlat_deg"
        raise ConfigError(
            f"{config.path}: {key}: the ROI covers {area:.3g} m2, less than {MIN_ROI_CELLS} "
            f"planning cells of {res:g} m ({MIN_ROI_CELLS * res * res:.3g} m2); enlarge it "
            f"or lower terrain.planning_resolution_m")


def memory_bytes() -> int:
    """Physical memory of this machine (8 GiB where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def estimate_images(config: SiteConfig, camera: Camera, roi_local: np.ndarray) -> int:
    """The optimised plan's image count: the site file's, or the grid's (estimated from
    the footprint and overlaps over the ROI's bounding box)."""
    if config.survey.n_images is not None:
        return config.survey.n_images
    sv = config.survey
    fw, fh = camera.footprint_m(camera.distance_for_gsd_m(sv.gsd_m))
    w, h = np.ptp(roi_local, axis=0)
    side = max(fw * (1 - sv.side_overlap), 1e-3)
    front = max(fh * (1 - sv.front_overlap), 1e-3)
    return int((math.ceil(max(w, h) / side) + 1) * (math.ceil(max(w, h) / front) + 1))


def check_resources(config: SiteConfig, camera: Camera, roi_local: np.ndarray,
                    margin_m: float) -> None:
    """Refuse, before anything is allocated, a site whose terrain and optimiser would need
    more than half this machine's memory; the message names the biggest consumer."""
    t = config.terrain
    res = t.planning_resolution_m
    w, h = np.ptp(roi_local, axis=0)
    cells = ((w + 2 * margin_m) / res + 1) * ((h + 2 * margin_m) / res + 1)
    points = polygon_area_m2(roi_local) / (res * res)
    n = estimate_images(config, camera, roi_local)
    pop = config.optimizer.population
    parts = {"terrain.planning_resolution_m": (cells * BYTES_PER_GRID_CELL, res),
             "optimizer.population": (pop * (n * BYTES_PER_VIEW + points * BYTES_PER_POINT_PLAN),
                                      pop)}
    if t.synthetic is not None:
        s = t.synthetic
        dem_cells = (s.size_m[0] / s.resolution_m + 1) * (s.size_m[1] / s.resolution_m + 1)
        parts["terrain.synthetic.resolution_m"] = (dem_cells * BYTES_PER_DEM_CELL,
                                                   s.resolution_m)
    need = sum(b for b, _ in parts.values())
    have = memory_bytes()
    if need <= have / 2:
        return
    key, (_, value) = max(parts.items(), key=lambda kv: kv[1][0])
    if key == "optimizer.population" and config.survey.n_images is not None:
        # The optimiser's share grows with both: blame the one further from the usual.
        usual_n = max(1, estimate_images(dataclasses.replace(
            config, survey=dataclasses.replace(config.survey, n_images=None)), camera,
            roi_local))
        if n / usual_n > pop / GAParams.population:
            key, value = "survey.n_images", n
    raise ConfigError(
        f"{config.path}: {key} = {value:g}: the plan would need about {need / 2**30:.3g} GiB "
        f"of memory ({points:.3g} terrain points x {n} images x population {pop}, "
        f"{cells:.3g} grid cells), more than half of this machine's {have / 2**30:.3g} GiB")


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
