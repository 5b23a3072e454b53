"""Terrain following along the legs, as a pilot's planner does it.

A straight leg between two waypoints that are both inside the band [``min_clearance_m``,
``max_agl_m``] above the raw DEM can still leave it: over a valley between two photos it
rises above ``max_agl_m``, across a ridge it dips under ``min_clearance_m``.
QGroundControl's terrain follow inserts waypoints along such a leg; so does
:func:`drape_leg`: it splits the leg at its worst sample (the one furthest outside the
band), puts a pass-through waypoint there inside the band (shrunk by a margin, so that
the pieces next to it have room), and drapes both pieces the same way. It samples as the
safety check does (:meth:`planner.terrain.Terrain.clearance_along_m`, half a raw cell),
so a draped leg passes that check. A piece shorter than one raw DEM cell that still
leaves the band cannot be followed by straight pieces between waypoints: that is a
:class:`Stuck` place, the mission is refused there, naming the leg, the place and why.

The pass-through waypoints (``photo`` = -1, no hold) keep the vehicle's yaw and gimbal
as at the photo the leg starts from: the turn happens at the next photo, whose hold
(:func:`mission.build.settle_time_s`) was computed from that photo's yaw.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from planner.terrain import Terrain

if TYPE_CHECKING:
    from mission.build import VehicleConfig, Waypoint
    from mission.frames import LocalFrame

TRANSIT_MARGIN_M = 10.0
ABOVE_TOL_M = 1e-6  # the safety check's own tolerance


def transit_band_m(v: VehicleConfig) -> tuple[float, float]:
    """(lo, hi) height above the ground for inserted waypoints: inside the limits by a
    margin, so that the legs between them keep inside too."""
    margin = min(TRANSIT_MARGIN_M, 0.25 * (v.max_agl_m - v.min_clearance_m))
    return v.min_clearance_m + margin, v.max_agl_m - margin


def leg_ok(terrain: Terrain, a: np.ndarray, b: np.ndarray, v: VehicleConfig) -> bool:
    clear = terrain.clearance_along_m(a, b)
    return bool(clear.min() >= v.min_clearance_m - ABOVE_TOL_M
                and clear.max() <= v.max_agl_m + ABOVE_TOL_M)


@dataclass(frozen=True)
class Stuck:
    """A place on a leg that straight pieces between waypoints cannot keep inside the
    band: ENU position, the limit broken (``kind``: "clearance" or "agl") and why."""

    east_m: float
    north_m: float
    kind: str
    reason: str


def _via_alt_m(terrain: Terrain, p: np.ndarray, v: VehicleConfig) -> float:
    """The inserted waypoint's altitude at p (AMSL): the straight line's, moved into the
    shrunk band, so that the vehicle climbs or sinks no more than it must. The floor is
    taken over the highest of the four raw cells around p (the raw ground whichever way
    it is interpolated) unless that leaves no room under the ceiling."""
    lo_t, hi_t = transit_band_m(v)
    ground = float(terrain.raw_height_at(p[0], p[1]))
    top = float(terrain.ground_max_at(p[0], p[1]))
    lo = min(top + lo_t, ground + hi_t)
    return float(np.clip(p[2], lo, ground + hi_t))


def _stuck(terrain: Terrain, a: np.ndarray, b: np.ndarray, p: np.ndarray, clear_m: float,
           v: VehicleConfig) -> Stuck:
    clear = terrain.clearance_along_m(a, b)
    pts = a + np.linspace(0.0, 1.0, len(clear))[:, None] * (b - a)
    ground = pts[:, 2] - clear
    horiz = float(np.hypot(*(b[:2] - a[:2])))
    kind = "clearance" if clear_m < v.min_clearance_m else "agl"
    state = (f"{clear_m:.1f} m above the ground, above max_agl_m" if kind == "agl" else
             f"{clear_m:.1f} m above the ground, below min_clearance_m" if clear_m >= 0 else
             f"{-clear_m:.1f} m under the ground")
    return Stuck(float(p[0]), float(p[1]), kind, (
        f"{state}: the ground changes {float(ground.max() - ground.min()):.1f} m within "
        f"{horiz:.1f} m (less than one {terrain.raw_resolution_m:g} m DEM cell), more than "
        f"straight pieces can follow inside the band [{v.min_clearance_m:g}, "
        f"{v.max_agl_m:g}] m above it"))


def drape_leg(terrain: Terrain, a: np.ndarray, b: np.ndarray, v: VehicleConfig
              ) -> tuple[list[np.ndarray], list[Stuck]]:
    """(via points strictly between a and b, places that cannot be followed) so that each
    straight piece a -> via -> ... -> b keeps inside [``min_clearance_m``, ``max_agl_m``]
    over the raw DEM. Both ends are taken as they are (a waypoint out of the band is the
    safety check's to refuse). ([], []) when the straight leg is fine."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    clear = terrain.clearance_along_m(a, b)
    outside = np.maximum(v.min_clearance_m - clear, clear - v.max_agl_m)
    outside[0] = outside[-1] = -np.inf
    k = int(np.argmax(outside))
    if outside[k] <= ABOVE_TOL_M:
        return [], []
    p = a + (k / (len(clear) - 1)) * (b - a)
    if np.hypot(*(b[:2] - a[:2])) < terrain.raw_resolution_m:
        return [], [_stuck(terrain, a, b, p, float(clear[k]), v)]
    p[2] = _via_alt_m(terrain, p, v)
    left, stuck_l = drape_leg(terrain, a, p, v)
    right, stuck_r = drape_leg(terrain, p, b, v)
    return left + [p] + right, stuck_l + stuck_r


def transit_waypoint(p: np.ndarray, like: Waypoint, frame: LocalFrame,
                     home_alt_amsl_m: float) -> Waypoint:
    """A pass-through waypoint (no photo, no hold) at p, with the vehicle and gimbal
    turned as for the waypoint ``like``."""
    lon, lat = frame.enu2lonlat(p[0], p[1])
    return replace(like, photo=-1, east_m=float(p[0]), north_m=float(p[1]),
                   alt_amsl_m=float(p[2]), alt_rel_m=float(p[2] - home_alt_amsl_m),
                   lat_deg=float(lat), lon_deg=float(lon), loiter_time_s=0.0)


def follow_legs(terrain: Terrain, frame: LocalFrame, home_alt_amsl_m: float,
                wps: list[Waypoint], v: VehicleConfig
                ) -> tuple[list[list[Waypoint]], list[tuple[int, Stuck]]]:
    """(vias, stuck): ``vias[k]`` the pass-through waypoints flown from ``wps[k-1]`` to
    ``wps[k]`` (``vias[0]`` is []); ``stuck`` (k, place) for every leg k that cannot be
    followed."""
    vias: list[list[Waypoint]] = [[]]
    stuck: list[tuple[int, Stuck]] = []
    for k in range(1, len(wps)):
        pts, bad = drape_leg(terrain, wps[k - 1].enu_m, wps[k].enu_m, v)
        vias.append([transit_waypoint(p, wps[k - 1], frame, home_alt_amsl_m) for p in pts])
        stuck += [(k, s) for s in bad]
    return vias, stuck


@dataclass(frozen=True)
class LegClearance:
    """One photo-to-photo leg as flown: its waypoints added and its lowest and highest
    clearance over the raw DEM, along the flown pieces and along the straight line."""

    start_photo: int
    end_photo: int
    waypoints_added: int
    min_clearance_m: float
    max_agl_m: float
    straight_min_clearance_m: float
    straight_max_agl_m: float

    def as_dict(self) -> dict:
        return {"from_photo": self.start_photo, "to_photo": self.end_photo,
                "waypoints_added": self.waypoints_added,
                "min_clearance_m": round(self.min_clearance_m, 2),
                "max_agl_m": round(self.max_agl_m, 2),
                "straight_min_clearance_m": round(self.straight_min_clearance_m, 2),
                "straight_max_agl_m": round(self.straight_max_agl_m, 2)}


def leg_clearances(terrain: Terrain, wps: tuple[Waypoint, ...] | list[Waypoint]
                   ) -> list[LegClearance]:
    """The photo-to-photo legs of one sortie's waypoints, each with the pass-through
    waypoints between its photos."""
    photos = [i for i, w in enumerate(wps) if w.photo >= 0]
    out = []
    for i, j in zip(photos, photos[1:]):
        path = wps[i:j + 1]
        flown = np.concatenate([terrain.clearance_along_m(a.enu_m, b.enu_m)
                                for a, b in zip(path, path[1:])])
        straight = terrain.clearance_along_m(wps[i].enu_m, wps[j].enu_m)
        out.append(LegClearance(wps[i].photo, wps[j].photo, j - i - 1, float(flown.min()),
                                float(flown.max()), float(straight.min()),
                                float(straight.max())))
    return out
