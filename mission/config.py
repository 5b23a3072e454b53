"""Site files: YAML -> dict -> frozen dataclasses, unknown keys rejected, values checked.

Every error is one line naming the file, the key, the value and what is allowed.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission.errors import ConfigError, InputFileError

_REQUIRED = object()


@dataclass(frozen=True)
class SyntheticConfig:
    kind: str
    size_m: tuple[float, float]
    resolution_m: float
    seed: int
    base_alt_amsl_m: float


@dataclass(frozen=True)
class TerrainConfig:
    dem: Path | None
    synthetic: SyntheticConfig | None
    crs: str | None
    planning_resolution_m: float
    margin_m: float | None
    ortho: Path | None = None  # albedo of the simulation's ground truth (GeoTIFF)


@dataclass(frozen=True)
class RoiConfig:
    polygon_lonlat_deg: tuple[tuple[float, float], ...] | None
    file: Path | None


@dataclass(frozen=True)
class HomeConfig:
    lat_deg: float
    lon_deg: float


@dataclass(frozen=True)
class CameraConfig:
    preset: str | None
    sensor_width_mm: float | None = None
    focal_length_mm: float | None = None
    image_width_px: int | None = None
    image_height_px: int | None = None
    sensor_height_mm: float | None = None


@dataclass(frozen=True)
class SurveyConfig:
    gsd_m: float
    max_gsd_m: float
    n_images: int | None
    front_overlap: float
    side_overlap: float
    agl_m: tuple[float, float]
    elevation_deg: tuple[float, float]
    grid_azimuth_deg: float | None


@dataclass(frozen=True)
class WeightsConfig:
    coverage: float
    functional: float


@dataclass(frozen=True)
class OptimizerConfig:
    population: int
    crossover: float
    mutation: float
    dynamic_alpha: float
    max_generations: int
    seed: int
    weights: WeightsConfig
    tsp_time_limit_s: float
    ga: dict = field(default_factory=dict)  # planner.ga.GAParams stop/method fields


@dataclass(frozen=True)
class ScoringConfig:
    occlusion: bool


@dataclass(frozen=True)
class SiteConfig:
    """A parsed site file. Paths are absolute (resolved against the file's folder)."""

    path: Path
    name: str
    terrain: TerrainConfig
    roi: RoiConfig
    home: HomeConfig | None
    camera: CameraConfig
    survey: SurveyConfig
    optimizer: OptimizerConfig
    scoring: ScoringConfig
    vehicle: "object" = None  # mission.build.VehicleConfig
    mqtt: "object" = None  # mission.flight.mqtt.MqttConfig or None


class _Reader:
    """Takes values out of one mapping of a site file, checking them as it goes."""

    def __init__(self, file: Path, data: Any, path: str, allowed: tuple[str, ...]):
        self.file, self.path = file, path
        if not isinstance(data, dict):
            self.fail(path or "(top level)", data, "must be a mapping of keys to values")
        self.data = data
        for key in data:
            if key not in allowed:
                near = difflib.get_close_matches(str(key), allowed, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise ConfigError(
                    f"{file}: unknown key {self.key(key)!r}{hint}; allowed here: "
                    f"{', '.join(allowed)}")

    def key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def fail(self, key: str, value: Any, allowed: str):
        raise ConfigError(f"{self.file}: {key} = {value!r}: {allowed}")

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = _REQUIRED) -> Any:
        if key not in self.data or self.data[key] is None:
            if default is _REQUIRED:
                raise ConfigError(f"{self.file}: missing key {self.key(key)!r}")
            return default
        return self.data[key]

    def sub(self, key: str, allowed: tuple[str, ...], default: Any = _REQUIRED) -> "_Reader":
        return _Reader(self.file, self.raw(key, default), self.key(key), allowed)

    def number(self, key: str, default: Any = _REQUIRED, *, lo: float | None = None,
               hi: float | None = None, lo_open: bool = False, hi_open: bool = False,
               integer: bool = False, value: Any = _REQUIRED, label: str | None = None) -> Any:
        v = self.raw(key, default) if value is _REQUIRED else value
        name = label or self.key(key)
        if v is None:
            return None
        kind = "an integer" if integer else "a number"
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type or (not integer and not math.isfinite(v)):
            self.fail(name, v, f"must be {kind}{_range_text(lo, hi, lo_open, hi_open)}")
        if ((lo is not None and (v < lo or (lo_open and v == lo)))
                or (hi is not None and (v > hi or (hi_open and v == hi)))):
            self.fail(name, v, f"must be {kind}{_range_text(lo, hi, lo_open, hi_open)}")
        return int(v) if integer else float(v)

    def pair(self, key: str, default: Any, *, lo: float, hi: float) -> tuple[float, float]:
        v = self.raw(key, default)
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            self.fail(self.key(key), v, f"must be a pair [low, high] within [{lo}, {hi}]")
        a = self.number(key, value=v[0], lo=lo, hi=hi, label=f"{self.key(key)}[0]")
        b = self.number(key, value=v[1], lo=lo, hi=hi, label=f"{self.key(key)}[1]")
        if a > b:
            self.fail(self.key(key), v, "must be [low, high] with low <= high")
        return a, b

    def string(self, key: str, default: Any = _REQUIRED, choices: tuple[str, ...] | None = None
               ) -> Any:
        v = self.raw(key, default)
        if v is None:
            return None
        if not isinstance(v, str) or not v.strip():
            self.fail(self.key(key), v, "must be a non-empty string")
        if choices is not None and v not in choices:
            self.fail(self.key(key), v, f"must be one of {', '.join(choices)}")
        return v

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            self.fail(self.key(key), v, "must be true or false")
        return v

    def path_value(self, key: str) -> Path:
        v = self.string(key)
        p = Path(v)
        return p if p.is_absolute() else (self.file.parent / p).resolve()


def _range_text(lo, hi, lo_open, hi_open) -> str:
    if lo is None and hi is None:
        return ""
    if hi is None:
        return f" {'>' if lo_open else '>='} {lo:g}"
    if lo is None:
        return f" {'<' if hi_open else '<='} {hi:g}"
    return f" in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


def load_site_config(path: str | Path) -> SiteConfig:
    """Read and check a site file."""
    import yaml

    path = Path(path).resolve()
    if not path.is_file():
        raise InputFileError(f"{path}: site file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the site file ({exc})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{path}: malformed YAML{where}: {problem}") from None
    return parse_site_config(data, path)


_TOP = ("name", "terrain", "roi", "home", "camera", "survey", "optimizer", "scoring",
        "vehicle", "mqtt")


def parse_site_config(data: Any, path: Path) -> SiteConfig:
    """Check a site file's parsed YAML ``data`` (``path`` names it in errors)."""
    top = _Reader(path, data, "", _TOP)
    name = top.string("name")
    return SiteConfig(
        path=path, name=name, terrain=_terrain(top), roi=_roi(top), home=_home(top),
        camera=_camera(top), survey=_survey(top), optimizer=_optimizer(top),
        scoring=_scoring(top), vehicle=_vehicle(top), mqtt=_mqtt(top))


def _existing_file(t: _Reader, key: str) -> Path:
    """The path of ``terrain.<key>``, which must be an existing file."""
    path = t.path_value(key)
    if not path.is_file():
        raise InputFileError(f"{t.file}: terrain.{key} = {t.raw(key)!r}: file not found "
                             f"({path})")
    return path


def _terrain(top: _Reader) -> TerrainConfig:
    t = top.sub("terrain", ("dem", "synthetic", "crs", "planning_resolution_m", "margin_m",
                            "ortho"))
    if t.has("dem") == t.has("synthetic"):
        raise ConfigError(f"{t.file}: terrain needs exactly one of 'dem' (a file) or "
                          f"'synthetic' (a generated terrain)")
    synthetic = None
    dem = None
    if t.has("dem"):
        dem = _existing_file(t, "dem")
    else:
        from planner.synthetic import KINDS
        s = t.sub("synthetic", ("kind", "size_m", "resolution_m", "seed", "base_alt_amsl_m"))
        size = s.raw("size_m")
        if isinstance(size, (int, float)) and not isinstance(size, bool):
            size = [size, size]
        if not (isinstance(size, (list, tuple)) and len(size) == 2):
            s.fail(s.key("size_m"), size, "must be a number or [x, y], metres > 0")
        sx = s.number("size_m", value=size[0], lo=0, lo_open=True, label=s.key("size_m"))
        sy = s.number("size_m", value=size[1], lo=0, lo_open=True, label=s.key("size_m"))
        synthetic = SyntheticConfig(
            kind=s.string("kind", choices=KINDS), size_m=(sx, sy),
            resolution_m=s.number("resolution_m", 0.25, lo=0, lo_open=True),
            seed=s.number("seed", 0, integer=True, lo=0),
            base_alt_amsl_m=s.number("base_alt_amsl_m", 0.0, lo=-500, hi=9000))
    ortho = _existing_file(t, "ortho") if t.has("ortho") else None
    crs = t.string("crs", None)
    if crs is not None:
        from pyproj import CRS
        from pyproj.exceptions import CRSError
        try:
            CRS.from_user_input(crs)
        except CRSError:
            t.fail(t.key("crs"), crs, "must be a CRS pyproj knows, e.g. 'EPSG:32612'")
    return TerrainConfig(
        dem=dem, synthetic=synthetic, crs=crs,
        planning_resolution_m=t.number("planning_resolution_m", 0.5, lo=0, lo_open=True),
        margin_m=t.number("margin_m", None, lo=0), ortho=ortho)


def _roi(top: _Reader) -> RoiConfig:
    r = top.sub("roi", ("polygon_lonlat_deg", "file"))
    if r.has("polygon_lonlat_deg") == r.has("file"):
        raise ConfigError(f"{r.file}: roi needs exactly one of 'polygon_lonlat_deg' or 'file'")
    if r.has("file"):
        p = r.path_value("file")
        if not p.is_file():
            raise InputFileError(f"{r.file}: roi.file = {r.raw('file')!r}: file not found ({p})")
        if p.suffix.lower() not in (".kml", ".geojson", ".json"):
            r.fail(r.key("file"), r.raw("file"), "must be a .kml or .geojson file")
        return RoiConfig(None, p)
    poly = r.raw("polygon_lonlat_deg")
    return RoiConfig(check_lonlat_polygon(poly, f"{r.file}: roi.polygon_lonlat_deg"), None)


def check_lonlat_polygon(poly: Any, where: str) -> tuple[tuple[float, float], ...]:
    """A list of >= 3 [lon, lat] pairs in range, as a tuple; ConfigError otherwise."""
    if not isinstance(poly, (list, tuple)) or len(poly) < 3:
        raise ConfigError(f"{where} = {poly!r}: must be a list of at least 3 [lon, lat] pairs")
    out = []
    for k, v in enumerate(poly):
        ok = (isinstance(v, (list, tuple)) and len(v) in (2, 3)
              and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                      and math.isfinite(c) for c in v))
        if not ok or not (-180 <= v[0] <= 180 and -90 <= v[1] <= 90):
            raise ConfigError(f"{where}[{k}] = {v!r}: must be [lon, lat] with lon in "
                              f"[-180, 180] and lat in [-90, 90] degrees")
        out.append((float(v[0]), float(v[1])))
    if out[0] == out[-1]:
        out.pop()
    if len(out) < 3:
        raise ConfigError(f"{where}: needs at least 3 distinct vertices")
    return tuple(out)


def _home(top: _Reader) -> HomeConfig | None:
    if not top.has("home"):
        return None
    h = top.sub("home", ("lat_deg", "lon_deg"))
    return HomeConfig(h.number("lat_deg", lo=-90, hi=90), h.number("lon_deg", lo=-180, hi=180))


_CAMERA_KEYS = ("sensor_width_mm", "focal_length_mm", "image_width_px", "image_height_px",
                "sensor_height_mm")


def _camera(top: _Reader) -> CameraConfig:
    from planner.camera import PRESETS
    c = top.sub("camera", ("preset",) + _CAMERA_KEYS)
    if c.has("preset"):
        extra = [k for k in _CAMERA_KEYS if c.has(k)]
        if extra:
            raise ConfigError(f"{c.file}: camera: give either 'preset' or the sensor keys, "
                              f"not both (found {', '.join(extra)})")
        return CameraConfig(preset=c.string("preset", choices=tuple(sorted(PRESETS))))
    return CameraConfig(
        preset=None,
        sensor_width_mm=c.number("sensor_width_mm", lo=0, lo_open=True),
        focal_length_mm=c.number("focal_length_mm", lo=0, lo_open=True),
        image_width_px=c.number("image_width_px", integer=True, lo=1),
        image_height_px=c.number("image_height_px", integer=True, lo=1),
        sensor_height_mm=c.number("sensor_height_mm", None, lo=0, lo_open=True))


def _survey(top: _Reader) -> SurveyConfig:
    s = top.sub("survey", ("gsd_m", "max_gsd_m", "n_images", "front_overlap", "side_overlap",
                           "agl_m", "elevation_deg", "grid_azimuth_deg"))
    gsd = s.number("gsd_m", lo=0, lo_open=True)
    max_gsd = s.number("max_gsd_m", 1.5 * gsd, lo=gsd)
    n_raw = s.raw("n_images", "auto")
    n_images = None if n_raw == "auto" else s.number("n_images", integer=True, lo=2,
                                                     value=n_raw)
    return SurveyConfig(
        gsd_m=gsd, max_gsd_m=max_gsd, n_images=n_images,
        front_overlap=s.number("front_overlap", 0.75, lo=0, hi=1, hi_open=True),
        side_overlap=s.number("side_overlap", 0.60, lo=0, hi=1, hi_open=True),
        agl_m=s.pair("agl_m", [10, 120], lo=0.5, hi=1000),
        elevation_deg=s.pair("elevation_deg", [-90, -30], lo=-90, hi=0),
        grid_azimuth_deg=s.number("grid_azimuth_deg", None, lo=0, hi=360, hi_open=True))


def _optimizer(top: _Reader) -> OptimizerConfig:
    from planner.ga import METHODS, STOP_RULES
    o = top.sub("optimizer", ("population", "crossover", "mutation", "dynamic_alpha",
                              "max_generations", "seed", "weights", "tsp_time_limit_s", "stop",
                              "method", "stall_generations", "stall_tolerance",
                              "min_generations", "refine_rounds"), {})
    ga = {"stop": o.string("stop", "stall", choices=STOP_RULES),
          "method": o.string("method", "memetic", choices=METHODS),
          "stall_generations": o.number("stall_generations", 10, integer=True, lo=1),
          "stall_tolerance": o.number("stall_tolerance", 5e-4, lo=0),
          "min_generations": o.number("min_generations", 10, integer=True, lo=0),
          "refine_rounds": o.number("refine_rounds", 10, integer=True, lo=0)}
    w = o.sub("weights", ("coverage", "functional"), {})
    return OptimizerConfig(
        population=o.number("population", 30, integer=True, lo=4),
        crossover=o.number("crossover", 0.7, lo=0, hi=1),
        mutation=o.number("mutation", 0.05, lo=0, hi=1),
        dynamic_alpha=o.number("dynamic_alpha", 1.0, lo=0),
        max_generations=o.number("max_generations", 200, integer=True, lo=1),
        seed=o.number("seed", 1, integer=True, lo=0),
        weights=WeightsConfig(w.number("coverage", 1.0, lo=0), w.number("functional", 1.0, lo=0)),
        tsp_time_limit_s=o.number("tsp_time_limit_s", 30.0, lo=0, lo_open=True), ga=ga)


def _scoring(top: _Reader) -> ScoringConfig:
    s = top.sub("scoring", ("occlusion",), {})
    return ScoringConfig(occlusion=s.boolean("occlusion", True))


def _vehicle(top: _Reader):
    from mission.build import VehicleConfig
    d = VehicleConfig()
    v = top.sub("vehicle", ("autopilot", "cruise_speed_m_s", "climb_rate_m_s",
                            "descent_rate_m_s", "yaw_rate_deg_s", "gimbal_rate_deg_s",
                            "settle_time_s", "photo_time_s", "battery_minutes",
                            "reserve_fraction", "min_clearance_m", "max_agl_m", "rtl_alt_m",
                            "acceptance_radius_m", "gimbal", "geofence", "lift_legs"), {})
    pos = dict(lo=0, lo_open=True)
    g = v.sub("geofence", ("buffer_m", "polygon_lonlat_deg"), {})
    poly = g.raw("polygon_lonlat_deg", None)
    if poly is not None:
        poly = check_lonlat_polygon(poly, f"{g.file}: vehicle.geofence.polygon_lonlat_deg")
    return VehicleConfig(
        autopilot=v.string("autopilot", d.autopilot, choices=("px4", "ardupilot")),
        cruise_speed_m_s=v.number("cruise_speed_m_s", d.cruise_speed_m_s, hi=30, **pos),
        climb_rate_m_s=v.number("climb_rate_m_s", d.climb_rate_m_s, hi=15, **pos),
        descent_rate_m_s=v.number("descent_rate_m_s", d.descent_rate_m_s, hi=15, **pos),
        yaw_rate_deg_s=v.number("yaw_rate_deg_s", d.yaw_rate_deg_s, hi=360, **pos),
        gimbal_rate_deg_s=v.number("gimbal_rate_deg_s", d.gimbal_rate_deg_s, hi=720, **pos),
        settle_time_s=v.number("settle_time_s", d.settle_time_s, lo=0, hi=60),
        photo_time_s=v.number("photo_time_s", d.photo_time_s, lo=0, hi=60),
        battery_minutes=v.number("battery_minutes", d.battery_minutes, hi=600, **pos),
        reserve_fraction=v.number("reserve_fraction", d.reserve_fraction, lo=0, hi=1,
                                  hi_open=True),
        min_clearance_m=v.number("min_clearance_m", d.min_clearance_m, lo=0, hi=500),
        max_agl_m=v.number("max_agl_m", d.max_agl_m, hi=2000, **pos),
        rtl_alt_m=v.number("rtl_alt_m", d.rtl_alt_m, lo=0, hi=2000),
        acceptance_radius_m=v.number("acceptance_radius_m", d.acceptance_radius_m, hi=100,
                                     **pos),
        gimbal=v.string("gimbal", d.gimbal, choices=("pitch", "three_axis")),
        geofence_buffer_m=g.number("buffer_m", None, lo=0, hi=10000),
        geofence_polygon_lonlat_deg=poly,
        lift_legs=v.boolean("lift_legs", d.lift_legs))


def _mqtt(top: _Reader):
    if not top.has("mqtt"):
        return None
    from mission.flight.mqtt import MqttConfig
    m = top.sub("mqtt", ("host", "port", "topic_prefix", "username", "password", "tls"))
    return MqttConfig(host=m.string("host"), port=m.number("port", 1883, integer=True, lo=1,
                                                           hi=65535),
                      topic_prefix=m.string("topic_prefix", "fly-plan"),
                      username=m.string("username", None), password=m.string("password", None),
                      tls=m.boolean("tls", False))
