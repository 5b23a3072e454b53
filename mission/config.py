"""Site files: YAML -> dict -> frozen dataclasses, unknown keys rejected, values checked.

Every error is one line naming the file, the key, the value and what is allowed. The
survey, the fitness weights and the optimiser's parameters are the planner's own
dataclasses (:class:`planner.site.Survey`, :class:`planner.scoring.Weights`,
:class:`planner.ga.GAParams`), built from one rule per site-file key (``_SURVEY_RULES``,
``_WEIGHT_RULES``, ``_GA_RULES``); a new planner field needs one line there, and its
default comes from the planner's dataclass.

YAML is read with a loader that refuses duplicate keys, bounds alias expansion (a
"billion laughs" file is refused before anything walks it), reads ``1e-4`` as a number
(YAML 1.2) and refuses integers too long to convert.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from mission.errors import ConfigError, InputFileError
from mission.safe_yaml import MAX_INT, load_yaml, show
from planner.ga import METHODS, STOP_RULES, GAParams
from planner.scoring import Weights
from planner.site import Survey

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
    survey: Survey
    optimizer: GAParams
    weights: Weights
    tsp_time_limit_s: float
    optimizer_starts: int  # independent optimiser runs behind the optimised plan
    scoring: ScoringConfig
    vehicle: "object" = None  # mission.build.VehicleConfig
    mqtt: "object" = None  # mission.flight.mqtt.MqttConfig or None
    # the optimised plan's estimated flight time at most this multiple of the grid's
    flight_time_budget: float | None = None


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
                    f"{file}: unknown key {show(self.key(key))}{hint}; allowed here: "
                    f"{', '.join(allowed)}")

    def key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def fail(self, key: str, value: Any, allowed: str):
        raise ConfigError(f"{self.file}: {key} = {show(value)}: {allowed}")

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
        kind = "an integer" if integer else "a number"
        allowed = f"must be {kind}{_range_text(lo, hi, lo_open, hi_open)}"
        if v is None:
            if value is not _REQUIRED:  # an element of a pair or list: never optional
                self.fail(name, v, allowed)
            return None
        ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
        if isinstance(v, bool) or not ok_type:
            self.fail(name, v, allowed)
        if isinstance(v, int) and abs(v) > MAX_INT:  # also keeps float() from overflowing
            self.fail(name, v, f"{allowed}, at most 2**53 in size")
        if not integer and not math.isfinite(v):
            self.fail(name, v, allowed)
        if ((lo is not None and (v < lo or (lo_open and v == lo)))
                or (hi is not None and (v > hi or (hi_open and v == hi)))):
            self.fail(name, v, allowed)
        return int(v) if integer else float(v)

    def pair(self, key: str, default: Any, *, lo: float, hi: float) -> tuple[float, float]:
        v = self.raw(key, default)
        if not (isinstance(v, (list, tuple)) and len(v) == 2):
            self.fail(self.key(key), v, f"must be a pair [low, high] within [{lo:g}, {hi:g}]")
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
        if "\x00" in v or len(v) > 4096:
            self.fail(self.key(key), v, "must be a file path")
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
    try:
        path = Path(path).resolve()
        found = path.is_file()
    except (ValueError, OSError):  # a NUL in the name, a loop of links
        found = False
    if not found:
        raise InputFileError(f"{path}: site file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read the site file ({exc})") from None
    return parse_site_config(load_yaml(text, path), path)


_TOP = ("name", "terrain", "roi", "home", "camera", "survey", "optimizer", "scoring",
        "vehicle", "mqtt")


def parse_site_config(data: Any, path: Path) -> SiteConfig:
    """Check a site file's parsed YAML ``data`` (``path`` names it in errors)."""
    top = _Reader(path, data, "", _TOP)
    name = top.string("name")
    if len(name) > 200 or not name.isprintable():
        top.fail("name", name, "must be one printable line of at most 200 characters")
    ga, weights, tsp_s, starts = _optimizer(top)
    return SiteConfig(
        path=path, name=name, terrain=_terrain(top), roi=_roi(top), home=_home(top),
        camera=_camera(top), survey=_survey(top), optimizer=ga, weights=weights,
        tsp_time_limit_s=tsp_s, optimizer_starts=starts, scoring=_scoring(top), vehicle=_vehicle(top),
        mqtt=_mqtt(top), flight_time_budget=_flight_time_budget(top))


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
    """An open ring of >= 3 distinct [lon, lat] vertices, in range, simple (no edge
    crosses another) and of non-zero area, as a tuple; ConfigError otherwise. A ring
    given closed (last vertex = first) is opened."""
    allowed = "must be a list of at least 3 [lon, lat] pairs"
    if not isinstance(poly, (list, tuple)) or len(poly) < 3:
        raise ConfigError(f"{where} = {show(poly)}: {allowed}")
    out = []
    for k, v in enumerate(poly):
        ok = (isinstance(v, (list, tuple)) and len(v) in (2, 3)
              and all(isinstance(c, (int, float)) and not isinstance(c, bool)
                      and abs(c) <= MAX_INT and math.isfinite(c) for c in v))
        if not ok or not (-180 <= v[0] <= 180 and -90 <= v[1] <= 90):
            raise ConfigError(f"{where}[{k}] = {show(v)}: must be [lon, lat] with lon in "
                              f"[-180, 180] and lat in [-90, 90] degrees")
        out.append((float(v[0]), float(v[1])))
    if out[0] == out[-1]:
        out.pop()
    if len(set(out)) < 3:
        raise ConfigError(f"{where}: needs at least 3 distinct vertices, has {len(set(out))}")
    if len(set(out)) < len(out):
        raise ConfigError(f"{where}: a vertex appears twice; a polygon's ring must be simple")
    crossing = first_self_intersection(out)
    if crossing is not None:
        i, j = crossing
        raise ConfigError(f"{where}: edges {i}-{i + 1} and {j}-{(j + 1) % len(out)} cross; "
                          f"the polygon must be simple (no edge crossing another)")
    if _ring_area(out) == 0.0:
        raise ConfigError(f"{where}: the vertices are collinear (zero area)")
    return tuple(out)


def _ring_area(ring) -> float:
    x = [p[0] for p in ring]
    y = [p[1] for p in ring]
    n = len(ring)
    return 0.5 * abs(sum(x[i] * y[(i + 1) % n] - x[(i + 1) % n] * y[i] for i in range(n)))


def first_self_intersection(ring) -> tuple[int, int] | None:
    """The first pair (i, j) of non-adjacent edges i..i+1, j..j+1 of the closed ``ring``
    that touch or cross, or None for a simple ring. Vectorised over j."""
    import numpy as np

    p = np.asarray(ring, dtype=float)
    q = np.roll(p, -1, axis=0)
    n = len(p)

    def orient(a, b, c):
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                       - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))

    def within(a, b, c):  # c on the segment a-b, given collinear
        return ((np.minimum(a[..., 0], b[..., 0]) <= c[..., 0])
                & (c[..., 0] <= np.maximum(a[..., 0], b[..., 0]))
                & (np.minimum(a[..., 1], b[..., 1]) <= c[..., 1])
                & (c[..., 1] <= np.maximum(a[..., 1], b[..., 1])))

    for i in range(n - 2):
        j = np.arange(i + 2, n if i > 0 else n - 1)  # edge n-1 is adjacent to edge 0
        if len(j) == 0:
            continue
        a, b, c, d = p[i], q[i], p[j], q[j]
        o1, o2 = orient(a, b, c), orient(a, b, d)
        o3, o4 = orient(c, d, a), orient(c, d, b)
        hit = (o1 * o2 < 0) & (o3 * o4 < 0)
        hit |= (o1 == 0) & within(a, b, c)
        hit |= (o2 == 0) & within(a, b, d)
        hit |= (o3 == 0) & within(c, d, np.broadcast_to(a, c.shape))
        hit |= (o4 == 0) & within(c, d, np.broadcast_to(b, c.shape))
        if hit.any():
            return i, int(j[np.argmax(hit)])
    return None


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


# One rule per site-file key of a planner dataclass: (reader, planner default, values
# read so far) -> value. The dataclass's own default is passed in, so defaults live in
# the planner only. Keys not listed keep the planner's default.
Rule = Callable[[_Reader, Any, dict], Any]
MAX_GSD_M = 10.0  # coarser than any drone survey; keeps the grid altitude finite

_SURVEY_RULES: dict[str, Rule] = {
    "gsd_m": lambda r, d, got: r.number("gsd_m", d, lo=0, lo_open=True, hi=MAX_GSD_M),
    "max_gsd_m": lambda r, d, got: r.number(
        "max_gsd_m", min(1.5 * got["gsd_m"], MAX_GSD_M), lo=got["gsd_m"], hi=MAX_GSD_M),
    "n_images": lambda r, d, got: _n_images(r),
    "front_overlap": lambda r, d, got: r.number("front_overlap", d, lo=0, hi=1, hi_open=True),
    "side_overlap": lambda r, d, got: r.number("side_overlap", d, lo=0, hi=1, hi_open=True),
    "agl_m": lambda r, d, got: r.pair("agl_m", list(d), lo=0.5, hi=1000),
    "elevation_deg": lambda r, d, got: r.pair("elevation_deg", list(d), lo=-90, hi=0),
    "grid_azimuth_deg": lambda r, d, got: r.number("grid_azimuth_deg", d, lo=0, hi=360,
                                                   hi_open=True),
    "altitude_mode": lambda r, d, got: r.string("altitude_mode", d,
                                                choices=("terrain", "constant")),
}

_WEIGHT_RULES: dict[str, Rule] = {
    "coverage": lambda r, d, got: r.number("coverage", d, lo=0, hi=1e6),
    "functional": lambda r, d, got: r.number("functional", d, lo=0, hi=1e6),
    "stereo": lambda r, d, got: r.number("stereo", d, lo=0, hi=1e6),
}

_GA_RULES: dict[str, Rule] = {
    "population": lambda r, d, got: r.number("population", d, integer=True, lo=4),
    "crossover": lambda r, d, got: r.number("crossover", d, lo=0, hi=1),
    "mutation": lambda r, d, got: r.number("mutation", d, lo=0, hi=1),
    "dynamic_alpha": lambda r, d, got: r.number("dynamic_alpha", d, lo=0, hi=1e6),
    "max_generations": lambda r, d, got: r.number("max_generations", d, integer=True, lo=1),
    "seed": lambda r, d, got: r.number("seed", d, integer=True, lo=0),
    "stop": lambda r, d, got: r.string("stop", d, choices=STOP_RULES),
    "method": lambda r, d, got: r.string("method", d, choices=METHODS),
    "stall_generations": lambda r, d, got: r.number("stall_generations", d, integer=True, lo=1),
    "stall_tolerance": lambda r, d, got: r.number("stall_tolerance", d, lo=0, hi=2),
    "min_generations": lambda r, d, got: r.number("min_generations", d, integer=True, lo=0),
    "refine_rounds": lambda r, d, got: r.number("refine_rounds", d, integer=True, lo=0),
}


def _n_images(s: _Reader) -> int | None:
    n_raw = s.raw("n_images", "auto")
    return None if n_raw == "auto" else s.number("n_images", integer=True, lo=2, value=n_raw)


def build_dataclass(cls: type, reader: _Reader, rules: dict[str, Rule]):
    """``cls`` built from the keys of ``reader`` by ``rules``, the rest at its defaults.

    A planner dataclass that refuses the combination in ``__post_init__`` (a
    PlannerError, which is also a ValueError) becomes a ConfigError naming the section.
    """
    from planner.errors import PlannerError

    defaults = {f.name: f.default for f in dataclasses.fields(cls)
                if f.default is not dataclasses.MISSING}
    got: dict[str, Any] = {}
    for key, rule in rules.items():
        got[key] = rule(reader, defaults.get(key, _REQUIRED), got)
    try:
        return cls(**got)
    except PlannerError as exc:
        raise ConfigError(f"{reader.file}: {reader.path or '(top level)'}: {exc}") from None


def _survey(top: _Reader) -> Survey:
    return build_dataclass(Survey, top.sub("survey", tuple(_SURVEY_RULES)), _SURVEY_RULES)


_OPTIMIZER_KEYS = tuple(_GA_RULES) + ("weights", "tsp_time_limit_s", "starts",
                                       "flight_time_budget")


def _optimizer(top: _Reader) -> tuple[GAParams, Weights, float, int]:
    """The GA's parameters, the fitness weights, the TSP solver's time limit and the
    number of optimiser runs the optimised plan is the best of."""
    from planner.multistart import DEFAULT_STARTS
    o = top.sub("optimizer", _OPTIMIZER_KEYS, {})
    weights = build_dataclass(Weights, o.sub("weights", tuple(_WEIGHT_RULES), {}),
                              _WEIGHT_RULES)
    tsp_s = o.number("tsp_time_limit_s", 30.0, lo=0, lo_open=True, hi=86400)
    starts = o.number("starts", DEFAULT_STARTS, integer=True, lo=1, hi=64)
    return build_dataclass(GAParams, o, _GA_RULES), weights, tsp_s, starts


def _flight_time_budget(top: _Reader) -> float | None:
    """``optimizer.flight_time_budget``: a multiple of the grid's estimated flight time
    (e.g. 1.1), or absent / null for none."""
    o = top.sub("optimizer", _OPTIMIZER_KEYS, {})
    return o.number("flight_time_budget", None, lo=1.0, hi=100.0)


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
    cfg = VehicleConfig(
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
    if not cfg.max_agl_m > cfg.min_clearance_m:  # no height would be both safe and allowed
        raise ConfigError(f"{v.file}: vehicle.max_agl_m = {cfg.max_agl_m:g}: must be above "
                          f"vehicle.min_clearance_m = {cfg.min_clearance_m:g}")
    return cfg


def _mqtt(top: _Reader):
    if not top.has("mqtt"):
        return None
    from mission.flight.mqtt import MqttConfig
    m = top.sub("mqtt", ("host", "port", "topic_prefix", "username", "password", "tls",
                         "ca_file", "cert_file", "key_file", "vehicle_id"))
    files = {k: _site_relative(top.file, m.string(k, None))
             for k in ("ca_file", "cert_file", "key_file")}
    tls = m.boolean("tls", False) or any(files.values())
    return MqttConfig(host=m.string("host"), port=m.number("port", 8883 if tls else 1883,
                                                           integer=True, lo=1, hi=65535),
                      topic_prefix=m.string("topic_prefix", "fly-plan"),
                      username=m.string("username", None), password=m.string("password", None),
                      tls=tls, vehicle_id=m.string("vehicle_id", None), **files)


def _site_relative(site_file: Path, path: str | None) -> str | None:
    """A file named in the site file, relative to it (as the DEM is)."""
    return None if path is None else str(Path(site_file).parent / path)
