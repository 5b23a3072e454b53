"""From a tour of camera poses to a safe autopilot mission.

A :class:`Mission` is: take off vertically at home, fly to each photo waypoint (vehicle
yaw = azimuth, gimbal pitch = elevation), hold there until yaw and gimbal have settled,
take the photo, and return to home and land. Long missions are split into battery-sized
sorties that each start and end at home.

Altitudes over steep ground: where a straight leg would come closer than
``min_clearance_m`` to the raw DEM or rise above ``max_agl_m``, waypoints drape it over
the terrain (:func:`mission.terrain_follow.drape_leg`). On the take-off leg (home to the
first photo) and the return leg (last photo to home) the vehicle climbs above home,
follows the slope at a height inside the limits, and comes back to ``rtl_alt_m`` above
home before the return-to-launch. A photo-to-photo leg gets pass-through waypoints
(no photo, no hold, yaw and gimbal as at the photo it leaves), counted in the flight
time and the battery split; a leg that no such path can fly is refused, by name, place
and reason. ``lift_legs`` (older) first lifts legs that are too low above both ends.

Before anything leaves the laptop, :func:`build_mission` proves that every waypoint and
every straight leg (take-off and return included), sampled at half the raw DEM's cell,
keeps ``min_clearance_m`` above the raw DEM and at most ``max_agl_m`` above it, stays
inside the geofence, and that every sortie fits the battery. An unsafe mission is
refused with :class:`MissionSafetyError` (the one error for "planned, but unsafe"),
whose message names every violation of the most severe kind found (clearance and
underground, then height above ground, then geofence, then battery): the leg or
waypoint, the value found and the limit. :func:`refusal_reason` gives that message
for a plan without raising, for tables that flag plans that cannot be flown.

Altitudes: waypoints carry ``alt_amsl_m`` (the DEM's datum) and ``alt_rel_m`` (above
home, as MAVLink's GLOBAL_RELATIVE_ALT frame wants). Yaw is from true north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from mission.errors import MissionError
from mission.frames import LocalFrame
from mission.terrain_follow import (LegClearance, drape_leg, follow_legs, leg_clearances,
                                    leg_ok, transit_band_m, transit_waypoint)
from planner.geometry import points_in_polygon
from planner.terrain import Terrain


SEVERITY = ("clearance", "agl", "geofence", "battery")  # most severe first
MAX_LISTED = 12


@dataclass(frozen=True)
class Violation:
    """One broken safety limit: ``kind`` in :data:`SEVERITY`, ``message`` where and by
    how much."""

    kind: str
    message: str


class MissionSafetyError(MissionError, ValueError):
    """A mission that would break a safety limit: the plan exists but must not be flown.

    ``violations``: every violation of the most severe kind found (the message lists the
    first :data:`MAX_LISTED`).
    """

    def __init__(self, message: str, violations: tuple[Violation, ...] = ()):
        super().__init__(message)
        self.violations = violations or (Violation("clearance", message),)

    @classmethod
    def from_violations(cls, found: list[Violation]) -> "MissionSafetyError":
        """The error for the most severe kind among ``found`` (not empty)."""
        worst = min(SEVERITY.index(f.kind) for f in found)
        top = tuple(f for f in found if SEVERITY.index(f.kind) == worst)
        text = "; ".join(f.message for f in top[:MAX_LISTED])
        if len(top) > MAX_LISTED:
            text += f"; and {len(top) - MAX_LISTED} more"
        if len(top) > 1:
            text = f"{len(top)} {SEVERITY[worst]} violations: {text}"
        return cls(text, top)


@dataclass(frozen=True)
class VehicleConfig:
    """Vehicle and safety settings (site file ``vehicle:``)."""

    autopilot: str = "px4"
    cruise_speed_m_s: float = 5.0
    climb_rate_m_s: float = 2.5
    descent_rate_m_s: float = 1.5
    yaw_rate_deg_s: float = 45.0
    gimbal_rate_deg_s: float = 60.0
    settle_time_s: float = 1.0
    photo_time_s: float = 1.0
    battery_minutes: float = 20.0
    reserve_fraction: float = 0.25
    min_clearance_m: float = 5.0
    max_agl_m: float = 120.0
    rtl_alt_m: float = 30.0
    acceptance_radius_m: float = 1.0
    gimbal: str = "pitch"
    geofence_buffer_m: float | None = None
    geofence_polygon_lonlat_deg: tuple[tuple[float, float], ...] | None = None
    lift_legs: bool = False

    @property
    def usable_time_s(self) -> float:
        return 60.0 * self.battery_minutes * (1.0 - self.reserve_fraction)


@dataclass(frozen=True)
class Waypoint:
    """One mission waypoint; ``photo`` is the plan's image index, or -1 for transit."""

    photo: int
    east_m: float
    north_m: float
    alt_amsl_m: float
    alt_rel_m: float
    lat_deg: float
    lon_deg: float
    yaw_deg: float
    gimbal_pitch_deg: float
    gimbal_yaw_deg: float
    loiter_time_s: float

    @property
    def enu_m(self) -> np.ndarray:
        return np.array([self.east_m, self.north_m, self.alt_amsl_m])


@dataclass(frozen=True)
class Sortie:
    """Waypoints flown on one battery, from home and back."""

    waypoints: tuple[Waypoint, ...]
    flight_time_s: float
    distance_m: float

    @property
    def n_photos(self) -> int:
        return sum(1 for w in self.waypoints if w.photo >= 0)


@dataclass(frozen=True)
class Mission:
    """A mission ready to encode: home, sorties, fence, and what the safety check found."""

    home_lat_deg: float
    home_lon_deg: float
    home_alt_amsl_m: float
    home_enu_m: tuple[float, float, float]
    sorties: tuple[Sortie, ...]
    geofence_lonlat_deg: tuple[tuple[float, float], ...]
    vehicle: VehicleConfig
    min_clearance_found_m: float = math.nan
    max_agl_found_m: float = math.nan
    notes: tuple[str, ...] = field(default_factory=tuple)
    legs: tuple[LegClearance, ...] = field(default_factory=tuple)

    @property
    def flight_time_s(self) -> float:
        return sum(s.flight_time_s for s in self.sorties)

    @property
    def waypoints_added(self) -> int:
        """Pass-through waypoints inserted along the photo-to-photo legs."""
        return sum(leg.waypoints_added for leg in self.legs)

    @property
    def n_photos(self) -> int:
        return sum(s.n_photos for s in self.sorties)


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def settle_time_s(prev_yaw: float, prev_pitch: float, yaw: float, pitch: float,
                  v: VehicleConfig, gimbal_yaw_delta: float = 0.0) -> float:
    """Hold time at a photo waypoint: the slower of the yaw turn and the gimbal move,
    plus ``settle_time_s``, so that the photo is taken steady."""
    turn = _angle_diff_deg(prev_yaw, yaw) / v.yaw_rate_deg_s
    tilt = max(abs(prev_pitch - pitch), gimbal_yaw_delta) / v.gimbal_rate_deg_s
    return round(max(turn, tilt) + v.settle_time_s, 2)


def leg_time_s(a_enu_m: np.ndarray, b_enu_m: np.ndarray, v: VehicleConfig) -> float:
    """Time of a straight leg: horizontal at cruise speed, climb or descent at their rates,
    the slower deciding (a multicopter does both at once)."""
    horiz = float(np.hypot(*(b_enu_m[:2] - a_enu_m[:2])))
    dz = float(b_enu_m[2] - a_enu_m[2])
    vert = dz / v.climb_rate_m_s if dz > 0 else -dz / v.descent_rate_m_s
    return max(horiz / v.cruise_speed_m_s, vert)


def build_waypoints(views: np.ndarray, frame: LocalFrame, home_enu_m: np.ndarray,
                    home_alt_amsl_m: float, v: VehicleConfig) -> list[Waypoint]:
    """Photo waypoints for views (n, 5) in flight order."""
    views = np.asarray(views, float)
    lon, lat = frame.enu2lonlat(views[:, 0], views[:, 1])
    yaw_true = frame.grid2true_azimuth_deg(views[:, 3], views[:, 0], views[:, 1])
    out = []
    prev_yaw, prev_pitch, prev_gyaw = float(yaw_true[0]), -90.0, 0.0
    for k, row in enumerate(views):
        yaw = float(yaw_true[k])
        pitch = float(row[4])
        # With a 3-axis gimbal the vehicle keeps its heading and the gimbal yaws
        # absolutely; with a pitch-only gimbal the vehicle turns and gimbal yaw is 0.
        gyaw = yaw if v.gimbal == "three_axis" else 0.0
        body_yaw = prev_yaw if v.gimbal == "three_axis" else yaw
        loiter = settle_time_s(prev_yaw, prev_pitch, body_yaw, pitch, v,
                               _angle_diff_deg(prev_gyaw, gyaw))
        out.append(Waypoint(k, float(row[0]), float(row[1]), float(row[2]),
                            float(row[2] - home_alt_amsl_m), float(lat[k]), float(lon[k]),
                            round(body_yaw % 360.0, 3), round(pitch, 3), round(gyaw, 3),
                            loiter))
        prev_yaw, prev_pitch, prev_gyaw = body_yaw, pitch, gyaw
    return out


def _path_points(home: np.ndarray, wps: list[Waypoint], v: VehicleConfig) -> list[np.ndarray]:
    """Positions the vehicle flies through: home, above home, the waypoints, the return
    at max(last altitude, RTL altitude), above home, home."""
    first = wps[0].enu_m
    climb = np.array([home[0], home[1], first[2]])
    last = wps[-1].enu_m
    rtl_z = max(last[2], home[2] + v.rtl_alt_m)
    pts = [home, climb] + [w.enu_m for w in wps]
    if rtl_z > last[2] + 1e-9:
        pts.append(np.array([last[0], last[1], rtl_z]))
    pts += [np.array([home[0], home[1], rtl_z]), home]
    return pts


def sortie_time_s(home: np.ndarray, wps: list[Waypoint], v: VehicleConfig) -> tuple[float, float]:
    """(flight time s, distance m) of one sortie through ``wps``."""
    pts = _path_points(home, wps, v)
    t = _points_time_s(pts, v)
    t += sum(_stop_time_s(w, v) for w in wps)
    dist = sum(float(np.linalg.norm(b - a)) for a, b in zip(pts, pts[1:]))
    return t, dist


def _points_time_s(pts: list[np.ndarray], v: VehicleConfig) -> float:
    return sum(leg_time_s(a, b, v) for a, b in zip(pts, pts[1:]))


def _stop_time_s(w: Waypoint, v: VehicleConfig) -> float:
    return w.loiter_time_s + (v.photo_time_s if w.photo >= 0 else 0.0)


Transit = Callable[[int, bool], list[Waypoint]]


def split_sorties(home: np.ndarray, wps: list[Waypoint], v: VehicleConfig,
                  transit: Transit | None = None,
                  vias: list[list[Waypoint]] | None = None
                  ) -> tuple[list[Sortie], list[Violation]]:
    """Greedy split into sorties whose flight time fits the usable battery.

    ``transit(k, outbound)``: the transit waypoints flown before waypoint k when a sortie
    starts there (outbound) or after it when one ends there; ``vias[k]``: the
    pass-through waypoints flown from waypoint k-1 to k inside a sortie (terrain
    following); their time counts. A single waypoint that does not fit alone is a
    battery violation (its sortie is kept).
    """
    tr = transit or (lambda k, outbound: [])
    via = vias or [[] for _ in wps]
    head = lambda k: _points_time_s(  # noqa: E731 - from home to waypoint k
        [home, np.array([home[0], home[1], (tr(k, True) or [wps[k]])[0].alt_amsl_m])]
        + [w.enu_m for w in tr(k, True)] + [wps[k].enu_m], v)
    tail = lambda k: _points_time_s(_path_points(  # noqa: E731 - from waypoint k home
        home, [wps[k]] + tr(k, False), v)[2:], v)
    sorties, bad = [], []
    start, body = 0, _stop_time_s(wps[0], v)

    def close(first: int, last: int) -> None:
        seq = tr(first, True) + [wps[first]]
        for k in range(first + 1, last + 1):
            seq += via[k] + [wps[k]]
        seq += tr(last, False)
        t, d = sortie_time_s(home, seq, v)
        sorties.append(Sortie(tuple(seq), t, d))
        if t > v.usable_time_s and first == last:
            bad.append(Violation("battery", (
                f"photo {wps[first].photo}: a sortie to it and back takes {t / 60:.1f} min, "
                f"more than the battery allows ({v.battery_minutes:g} min less "
                f"{100 * v.reserve_fraction:.0f} % reserve = {v.usable_time_s / 60:.1f} min)")))

    for k in range(1, len(wps)):
        leg = [wps[k - 1].enu_m] + [w.enu_m for w in via[k]] + [wps[k].enu_m]
        step = _points_time_s(leg, v) + _stop_time_s(wps[k], v)
        if head(start) + body + step + tail(k) > v.usable_time_s:
            close(start, k - 1)
            start, body = k, _stop_time_s(wps[k], v)
        else:
            body += step
    close(start, len(wps) - 1)
    return sorties, bad


def transit_planner(terrain: Terrain, frame: LocalFrame, home: np.ndarray,
                    home_alt_amsl_m: float, wps: list[Waypoint], v: VehicleConfig) -> Transit:
    """``transit(k, outbound)`` for :func:`split_sorties`: the draped take-off or return
    waypoints of a sortie that starts or ends at waypoint k; [] where the plain path
    (vertical climb, straight leg; straight return at ``rtl_alt_m``) keeps the limits."""
    cache: dict[tuple[int, bool], list[Waypoint]] = {}
    lo_t, hi_t = transit_band_m(v)

    def outbound(w: Waypoint) -> list[np.ndarray]:
        climb = np.array([home[0], home[1], w.alt_amsl_m])
        if w.alt_amsl_m - home[2] <= v.max_agl_m and leg_ok(terrain, climb, w.enu_m, v):
            return []
        top = np.array([home[0], home[1], home[2] + min(max(w.alt_amsl_m - home[2], lo_t),
                                                         hi_t)])
        # A place that cannot be followed is left for check_sortie to refuse, by name.
        return [top] + drape_leg(terrain, top, w.enu_m, v)[0]

    def inbound(w: Waypoint) -> list[np.ndarray]:
        pts = _path_points(home, [w], v)[2:-1]  # from w to above home, at the RTL height
        if all(leg_ok(terrain, a, b, v) for a, b in zip(pts, pts[1:])):
            return []
        top = np.array([home[0], home[1], home[2] + min(max(v.rtl_alt_m, lo_t), hi_t)])
        return drape_leg(terrain, w.enu_m, top, v)[0] + [top]

    def transit(k: int, is_out: bool) -> list[Waypoint]:
        if (k, is_out) not in cache:
            pts = outbound(wps[k]) if is_out else inbound(wps[k])
            cache[(k, is_out)] = [transit_waypoint(p, wps[k], frame, home_alt_amsl_m)
                                  for p in pts]
        return cache[(k, is_out)]

    return transit


FENCE_MARGIN_M = 10.0


def geofence_polygon_enu(frame: LocalFrame, roi_enu_m: np.ndarray, v: VehicleConfig,
                         search_box_enu_m: np.ndarray | None = None) -> np.ndarray:
    """The fence (k, 2) in ENU: the explicit polygon; else the ROI grown by
    ``geofence_buffer_m``; else (default) the planner's search box (``search_box_enu_m``,
    [[xmin, xmax], [ymin, ymax]]) grown by 10 m, so that every optimised image fits."""
    if v.geofence_polygon_lonlat_deg:
        ll = np.array(v.geofence_polygon_lonlat_deg)
        e, n = frame.lonlat2enu(ll[:, 0], ll[:, 1])
        return np.stack([e, n], axis=1)
    if v.geofence_buffer_m is None:
        if search_box_enu_m is None:
            lo, hi = roi_enu_m.min(axis=0), roi_enu_m.max(axis=0)
        else:
            lo, hi = search_box_enu_m[:, 0], search_box_enu_m[:, 1]
        lo, hi = lo - FENCE_MARGIN_M, hi + FENCE_MARGIN_M
        return np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    from scipy.spatial import ConvexHull
    # Buffer = hull of the ROI's vertices moved out along 16 directions.
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang)], axis=1) * (v.geofence_buffer_m / math.cos(
        math.pi / 16))
    pts = (roi_enu_m[:, None, :] + ring[None]).reshape(-1, 2)
    return pts[ConvexHull(pts).vertices]


def _labels(wps: list[Waypoint]) -> list[str]:
    """Each waypoint's name in a refusal: a photo, or a transit waypoint named by the
    leg it is on (take-off, between two photos, return)."""
    photos = [w.photo for w in wps if w.photo >= 0]
    out, last = [], None
    for k, w in enumerate(wps):
        if w.photo >= 0:
            out.append(f"photo {w.photo}")
            last = w.photo
            continue
        nxt = next((x.photo for x in wps[k + 1:] if x.photo >= 0), None)
        if last is None or nxt is None:
            where = (f"take-off leg to photo {photos[0]}" if last is None and photos
                     else f"return leg from photo {last}" if last is not None else "sortie")
        else:
            where = f"leg photo {last} -> photo {nxt}"
        out.append(f"transit waypoint (on the {where})")
    return out


def _leg_names(wps: list[Waypoint], n_path: int, rtl_extra: bool) -> list[str]:
    label = _labels(wps)
    names = ["take-off climb", f"leg to {label[0]}"]
    names += [f"leg {a} -> {b}" for a, b in zip(label, label[1:])]
    if rtl_extra:
        names.append(f"return climb after {label[-1]}")
    names += ["return leg to home", "landing descent"]
    return names[:n_path - 1]


def _clearance_message(where: str, clearance_m: float, v: VehicleConfig) -> str:
    state = "under the ground" if clearance_m < 0 else "below"
    return (f"{where}: clearance {clearance_m:.1f} m above the terrain, {state} "
            f"min_clearance_m = {v.min_clearance_m:g} m")


def check_photos(terrain: Terrain, fence_enu: np.ndarray, wps: list[Waypoint],
                 v: VehicleConfig) -> list[Violation]:
    """Every photo waypoint's violations: height above the raw DEM outside
    [``min_clearance_m``, ``max_agl_m``], or outside the fence."""
    found = []
    labels = _labels(wps)
    for w, label in zip(wps, labels):
        agl = w.alt_amsl_m - float(terrain.raw_height_at(w.east_m, w.north_m))
        where = f"photo waypoint {w.photo}" if w.photo >= 0 else label
        if agl < v.min_clearance_m:
            state = "under the ground" if agl < 0 else "below"
            found.append(Violation("clearance", f"{where}: {agl:.1f} m above the terrain, "
                                   f"{state} min_clearance_m = {v.min_clearance_m:g} m"))
        elif agl > v.max_agl_m:
            found.append(Violation("agl", f"{where}: {agl:.1f} m above the terrain, above "
                                   f"max_agl_m = {v.max_agl_m:g} m"))
        if not points_in_polygon(np.array([[w.east_m, w.north_m]]), fence_enu)[0]:
            found.append(Violation("geofence", f"{where} lies outside the geofence"))
    return found


def check_sortie(terrain: Terrain, fence_enu: np.ndarray, home: np.ndarray,
                 wps: list[Waypoint], v: VehicleConfig
                 ) -> tuple[float, float, list[Violation]]:
    """(min clearance, max AGL, violations) of one sortie: its waypoints and every leg.

    The take-off and landing segments start at the ground, so the clearance test begins
    ``min_clearance_m`` above home and the AGL test covers the whole path.
    """
    found = check_photos(terrain, fence_enu, wps, v)
    pts = _path_points(home, wps, v)
    rtl_extra = len(pts) == len(wps) + 5
    names = _leg_names(wps, len(pts), rtl_extra)
    min_clear, max_agl = math.inf, -math.inf
    ground_legs = {0, len(pts) - 2}  # take-off climb and landing descent
    for k, (a, b) in enumerate(zip(pts, pts[1:])):
        clear = terrain.clearance_along_m(a, b)
        if k in ground_legs:
            # Vertical over home: only the part above min_clearance counts.
            top = max(a[2], b[2]) - float(terrain.raw_height_at(a[0], a[1]))
            clear = clear[clear >= min(v.min_clearance_m, top)]
            if clear.size == 0:
                continue
        if clear.min() < v.min_clearance_m - 1e-6:
            found.append(Violation("clearance", _clearance_message(names[k], clear.min(), v)))
        if clear.max() > v.max_agl_m + 1e-6:
            found.append(Violation("agl", f"{names[k]}: {clear.max():.1f} m above the terrain, "
                                   f"above max_agl_m = {v.max_agl_m:g} m"))
        xy = np.linspace(a[:2], b[:2], 16)
        if not points_in_polygon(xy, fence_enu).all():
            found.append(Violation("geofence", f"{names[k]} leaves the geofence"))
        min_clear, max_agl = min(min_clear, clear.min()), max(max_agl, clear.max())
    return float(min_clear), float(max_agl), found


def lift_legs(terrain: Terrain, home: np.ndarray, wps: list[Waypoint], frame: LocalFrame,
              home_alt_amsl_m: float, v: VehicleConfig) -> tuple[list[Waypoint], list[str]]:
    """Insert transit waypoints above both ends of each photo leg that is too low."""
    out, notes = [wps[0]], []
    for a, b in zip(wps, wps[1:]):
        clear = terrain.clearance_along_m(a.enu_m, b.enu_m)
        if clear.min() < v.min_clearance_m:
            need = float(max(a.alt_amsl_m, b.alt_amsl_m) + v.min_clearance_m - clear.min())
            for src in (a, b):
                lon, lat = frame.enu2lonlat(src.east_m, src.north_m)
                out.append(replace(src, photo=-1, alt_amsl_m=need,
                                   alt_rel_m=need - home_alt_amsl_m, loiter_time_s=0.0,
                                   lat_deg=float(lat), lon_deg=float(lon)))
            notes.append(f"leg photo {a.photo} -> photo {b.photo} lifted to {need:.1f} m AMSL "
                         f"(clearance was {clear.min():.1f} m)")
        out.append(b)
    return out, notes


def _stuck_violations(stuck, wps: list[Waypoint], frame: LocalFrame) -> list[Violation]:
    """The refusal of each leg that terrain following cannot fly: the leg, its first such
    place, why, and how many more places the leg has."""
    out = []
    for k in sorted({k for k, _ in stuck}):
        places = [p for j, p in stuck if j == k]
        place = places[0]
        lon, lat = frame.enu2lonlat(place.east_m, place.north_m)
        more = f" (and {len(places) - 1} more places on this leg)" if len(places) > 1 else ""
        out.append(Violation(place.kind, (
            f"leg photo {wps[k - 1].photo} -> photo {wps[k].photo}: no terrain-following "
            f"path at {float(lat):.6f}, {float(lon):.6f} (E {place.east_m:.1f} m, "
            f"N {place.north_m:.1f} m): {place.reason}{more}")))
    return out


def _notes(sorties: list[Sortie], legs: list[LegClearance]) -> list[str]:
    added = sum(leg.waypoints_added for leg in legs)
    n_transit = sum(1 for s in sorties for w in s.waypoints if w.photo < 0) - added
    notes = []
    if added:
        followed = sum(1 for leg in legs if leg.waypoints_added)
        notes.append(f"{added} pass-through waypoints follow the terrain along {followed} "
                     f"of {len(legs)} photo legs")
    if n_transit:
        notes.append(f"{n_transit} transit waypoints drape the legs to and from home over "
                     f"the terrain")
    return notes


def build_mission(views: np.ndarray, frame: LocalFrame, terrain: Terrain,
                  home_enu_m: np.ndarray, home_alt_amsl_m: float, v: VehicleConfig,
                  search_box_enu_m: np.ndarray | None = None) -> Mission:
    """Waypoints, sorties and the safety check for views (n, 5) already in tour order.

    Photo-to-photo legs that leave the band above the terrain get pass-through waypoints
    (:func:`mission.terrain_follow.follow_legs`). ``search_box_enu_m`` (2, 2): the
    planner's horizontal bounds, for the default fence. Raises
    :class:`MissionSafetyError` with every violation of the most severe kind.
    """
    if len(views) == 0:
        raise MissionError("the plan has no images to fly")
    home = np.asarray(home_enu_m, float)
    wps = build_waypoints(views, frame, home, home_alt_amsl_m, v)
    notes: list[str] = []
    if v.lift_legs:
        wps, notes = lift_legs(terrain, home, wps, frame, home_alt_amsl_m, v)
    fence = geofence_polygon_enu(frame, terrain.roi_enu_m, v, search_box_enu_m)
    found: list[Violation] = []
    if not points_in_polygon(home[None, :2], fence)[0]:
        found.append(Violation("geofence", "home lies outside the geofence"))
    vias, stuck = follow_legs(terrain, frame, home_alt_amsl_m, wps, v)
    if stuck:  # refused here: the pieces' own violations would only repeat it, less clearly
        raise MissionSafetyError.from_violations(
            found + check_photos(terrain, fence, wps, v) + _stuck_violations(stuck, wps, frame))
    transit = transit_planner(terrain, frame, home, home_alt_amsl_m, wps, v)
    sorties, bad = split_sorties(home, wps, v, transit, vias)
    found += bad
    clear, agl = math.inf, -math.inf
    for s in sorties:
        c, a, more = check_sortie(terrain, fence, home, list(s.waypoints), v)
        clear, agl = min(clear, c), max(agl, a)
        found += more
    if found:
        raise MissionSafetyError.from_violations(found)
    legs = [leg for s in sorties for leg in leg_clearances(terrain, s.waypoints)]
    hlon, hlat = frame.enu2lonlat(home[0], home[1])
    flon, flat = frame.enu2lonlat(fence[:, 0], fence[:, 1])
    return Mission(float(hlat), float(hlon), float(home_alt_amsl_m), tuple(map(float, home)),
                   tuple(sorties), tuple(zip(map(float, flon), map(float, flat))), v,
                   clear, agl, tuple(notes + _notes(sorties, legs)), tuple(legs))


def refusal_reason(views: np.ndarray, frame: LocalFrame, terrain: Terrain,
                   home_enu_m: np.ndarray, home_alt_amsl_m: float, v: VehicleConfig,
                   search_box_enu_m: np.ndarray | None = None) -> str | None:
    """Why the plan views (n, 5), in tour order, cannot be flown (the refusal's message),
    or None when its mission passes every check. For score and plan tables."""
    try:
        build_mission(views, frame, terrain, home_enu_m, home_alt_amsl_m, v, search_box_enu_m)
    except MissionSafetyError as exc:
        return str(exc)
    return None
