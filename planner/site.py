"""A survey site as the planner sees it: terrain, camera, survey settings, home."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from planner.camera import Camera
from planner.errors import PlanError
from planner.scoring import Scorer, Weights
from planner.terrain import Terrain


@dataclass(frozen=True)
class Survey:
    """Survey settings.

    ``gsd_m``: nominal ground sampling distance of the grid (sets its altitude).
    ``max_gsd_m``: coarsest GSD that still counts as seen (sets the camera range).
    ``agl_m``: (lo, hi) height bounds of optimised images: above the ground under each
    photo in ``terrain`` altitude mode, above the ROI's mean ground in ``constant`` mode.
    ``elevation_deg``: (lo, hi) camera elevation bounds, -90 = nadir.
    ``n_images``: image count of the optimised plan, None = the grid's.
    ``grid_azimuth_deg``: survey line direction, None = along the ROI's long axis.
    ``altitude_mode``: ``terrain`` (photos hold a height above the ground under them, as
    QGroundControl's and Mission Planner's terrain follow), ``constant`` (one altitude
    above the ROI's mean ground, the paper's), or None: terrain where the ROI's relief
    exceeds ``RELIEF_FRACTION`` of the grid's height (:attr:`Site.altitude_mode`).
    ``min_clearance_m`` / ``max_agl_m``: the vehicle's limits over the raw DEM, which no
    photo may break in either mode (the mission check refuses what does).
    """

    gsd_m: float
    max_gsd_m: float
    front_overlap: float = 0.75
    side_overlap: float = 0.60
    agl_m: tuple[float, float] = (10.0, 120.0)
    elevation_deg: tuple[float, float] = (-90.0, -30.0)
    n_images: int | None = None
    grid_azimuth_deg: float | None = None
    altitude_mode: str | None = None
    min_clearance_m: float = 0.0
    max_agl_m: float = math.inf

    def __post_init__(self) -> None:
        if self.altitude_mode not in (None,) + ALTITUDE_MODES:
            raise PlanError(f"survey.altitude_mode = {self.altitude_mode!r}: must be one of "
                            f"{', '.join(ALTITUDE_MODES)}")
        if not self.min_clearance_m >= 0 or not self.max_agl_m > self.min_clearance_m:
            raise PlanError(f"min_clearance_m = {self.min_clearance_m!r}, max_agl_m = "
                            f"{self.max_agl_m!r}: need 0 <= min_clearance_m < max_agl_m")


ALTITUDE_MODES = ("terrain", "constant")
# Terrain following by default where the ROI's relief exceeds half the grid's height: a
# constant altitude would then change the nadir GSD across the ROI by more than a quarter.
RELIEF_FRACTION = 0.5


@dataclass(frozen=True, eq=False)
class Site:
    """Everything the planner needs about one survey, in the local frame.

    ``home_enu_m`` (3,): take-off point on the terrain.
    """

    name: str
    terrain: Terrain
    camera: Camera
    survey: Survey
    home_enu_m: np.ndarray
    weights: Weights = Weights()
    occlusion: bool = True
    info: dict = field(default_factory=dict)

    @property
    def ground_ref_m(self) -> float:
        """Mean terrain height over the ROI: the grid's altitude reference."""
        return float(self.terrain.point_enu_m[:, 2].mean())

    @property
    def grid_agl_m(self) -> float:
        """Height above the reference ground at which a nadir image has ``gsd_m``."""
        return self.camera.distance_for_gsd_m(self.survey.gsd_m)

    @property
    def max_range_m(self) -> float:
        """Farthest distance at which a point still counts as seen (``max_gsd_m``)."""
        return self.camera.distance_for_gsd_m(self.survey.max_gsd_m)

    @property
    def relief_m(self) -> float:
        """Highest minus lowest terrain point of the ROI."""
        z = self.terrain.point_enu_m[:, 2]
        return float(z.max() - z.min())

    @property
    def altitude_mode(self) -> str:
        """``terrain`` or ``constant``: the survey's, else terrain where the ROI's relief
        exceeds ``RELIEF_FRACTION`` x the grid's height."""
        if self.survey.altitude_mode is not None:
            return self.survey.altitude_mode
        return "terrain" if self.relief_m > RELIEF_FRACTION * self.grid_agl_m else "constant"

    def ground_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """The ground under a photo: the raw DEM at the camera's position.

        Heights above the terrain are measured from here (as the autopilots' terrain
        follow and the 120 m rule measure them), not from the highest ground in the
        footprint: an oblique photo's footprint reaches far up a slope and would lift a
        camera looking at a cliff out of its band. The floor of the band uses the
        highest raw ground near the camera (:meth:`up_band_m`).
        """
        return self.terrain.raw_height_at(x_m, y_m)

    def up_band_m(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of ``up_m`` allowed for a photo at (x, y).

        Terrain mode: ``agl_m`` above :meth:`ground_m`. Constant mode: ``agl_m`` above the
        ROI's mean ground. In both, never closer than ``min_clearance_m`` to the highest
        raw DEM cell around the camera (``Terrain.ground_max_at``) nor above ``max_agl_m``
        over the ground; where a cliff leaves no room, the floor (clearance) wins.
        """
        sv, t = self.survey, self.terrain
        ground, top = self.ground_m(x_m, y_m), t.ground_max_at(x_m, y_m)
        a_lo, a_hi = sv.agl_m
        if self.altitude_mode == "terrain":
            lo, hi = ground + a_lo, ground + a_hi
        else:
            lo, hi = np.full_like(ground, self.ground_ref_m + a_lo), \
                np.full_like(ground, self.ground_ref_m + a_hi)
        lo = np.maximum(lo, top + sv.min_clearance_m)
        hi = np.minimum(hi, ground + sv.max_agl_m)
        return lo, np.maximum(hi, lo)

    def clip_views(self, views: np.ndarray) -> np.ndarray:
        """Copy of views (n, 5) inside the bounds: east/north into the search box,
        azimuth into [0, 360), elevation into ``elevation_deg``, then up into
        :meth:`up_band_m` at the clipped position (the one place a plan is clipped)."""
        out = np.array(views, dtype=np.float64, copy=True).reshape(-1, 5)
        b = self.bounds()
        out[:, 0] = np.clip(out[:, 0], b[0, 0], b[0, 1])
        out[:, 1] = np.clip(out[:, 1], b[1, 0], b[1, 1])
        out[:, 3] %= 360.0
        out[out[:, 3] >= 360.0, 3] = 0.0  # -1e-15 % 360 rounds to 360
        out[:, 4] = np.clip(out[:, 4], b[4, 0], b[4, 1])
        lo, hi = self.up_band_m(out[:, 0], out[:, 1])
        out[:, 2] = np.clip(out[:, 2], lo, hi)
        return out

    def reference_m(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """What ``agl_m`` is measured from at (x, y): the ground under the photo in
        terrain mode, the ROI's mean ground in constant mode."""
        if self.altitude_mode == "terrain":
            return self.ground_m(x_m, y_m)
        return np.full(np.shape(x_m), self.ground_ref_m)

    def to_relative(self, views: np.ndarray) -> np.ndarray:
        """Copy of views (n, 5) with ``up_m`` replaced by the height above
        :meth:`reference_m`: the coordinates in which ``agl_m`` is a plain box, for an
        optimiser that mutates heights (then :meth:`from_relative` and :meth:`clip_views`)."""
        out = np.array(views, dtype=np.float64, copy=True).reshape(-1, 5)
        out[:, 2] -= self.reference_m(out[:, 0], out[:, 1])
        return out

    def from_relative(self, views: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`to_relative` (at the views' own positions)."""
        out = np.array(views, dtype=np.float64, copy=True).reshape(-1, 5)
        out[:, 2] += self.reference_m(out[:, 0], out[:, 1])
        return out

    def random_views(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n views (n, 5) drawn uniformly in the bounds, ``up_m`` uniformly in the band
        at each position (so that random plans do not pile up on the band's edges)."""
        b = self.bounds()
        out = rng.uniform(b[:, 0], b[:, 1], (n, 5))
        lo, hi = self.up_band_m(out[:, 0], out[:, 1])
        out[:, 2] = lo + rng.random(n) * (hi - lo)
        out[:, 3] %= 360.0
        return out

    def scorer(self, occlusion: bool | None = None) -> Scorer:
        return Scorer(self.terrain, self.camera, self.max_range_m, self.weights,
                      self.occlusion if occlusion is None else occlusion)

    def objective(self):
        """The optimiser's scorer: :meth:`scorer`, or with a stereo weight the
        :class:`planner.stereo.StereoScorer` around it (its fitness adds the weighted
        predicted dense completeness)."""
        if self.weights.stereo <= 0:
            return self.scorer()
        from planner.stereo import StereoScorer
        return StereoScorer(self.scorer())

    def bounds(self) -> np.ndarray:
        """(5, 2) [lo, hi] of east, north, up, azimuth, elevation for optimised images.

        Horizontal: the ROI's bounding box grown by half the grid footprint (so that
        edge images can look in). Up: ``agl_m`` above the reference ground in constant
        mode; in terrain mode the hull of :meth:`up_band_m` over the terrain (each photo's
        own band is narrower: :meth:`clip_views`). Azimuth: [0, 360). Elevation:
        ``elevation_deg``.
        """
        roi = self.terrain.roi_enu_m
        grow = 0.5 * self.camera.footprint_m(self.grid_agl_m)[0]
        lo_xy, hi_xy = roi.min(axis=0) - grow, roi.max(axis=0) + grow
        g = self.ground_ref_m
        a_lo, a_hi = self.survey.agl_m
        e_lo, e_hi = self.survey.elevation_deg
        if not a_lo < a_hi or not e_lo <= e_hi:
            raise PlanError(f"empty bounds: agl_m {self.survey.agl_m}, "
                            f"elevation_deg {self.survey.elevation_deg}")
        up = (g + a_lo, g + a_hi)
        if self.altitude_mode == "terrain":
            t = self.terrain
            ground = t.height_m if t.raw is None else t.raw.height_m
            up = (float(ground.min()) + a_lo, float(ground.max()) + a_hi)
        return np.array([[lo_xy[0], hi_xy[0]], [lo_xy[1], hi_xy[1]], list(up),
                         [0.0, 360.0], [e_lo, e_hi]])
