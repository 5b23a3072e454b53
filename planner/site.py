"""A survey site as the planner sees it: terrain, camera, survey settings, home."""

from __future__ import annotations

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
    ``agl_m``: (lo, hi) altitude bounds of optimised images above the ROI's mean ground.
    ``elevation_deg``: (lo, hi) camera elevation bounds, -90 = nadir.
    ``n_images``: image count of the optimised plan, None = the grid's.
    ``grid_azimuth_deg``: survey line direction, None = along the ROI's long axis.
    """

    gsd_m: float
    max_gsd_m: float
    front_overlap: float = 0.75
    side_overlap: float = 0.60
    agl_m: tuple[float, float] = (10.0, 120.0)
    elevation_deg: tuple[float, float] = (-90.0, -30.0)
    n_images: int | None = None
    grid_azimuth_deg: float | None = None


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

    def scorer(self, occlusion: bool | None = None) -> Scorer:
        return Scorer(self.terrain, self.camera, self.max_range_m, self.weights,
                      self.occlusion if occlusion is None else occlusion)

    def bounds(self) -> np.ndarray:
        """(5, 2) [lo, hi] of east, north, up, azimuth, elevation for optimised images.

        Horizontal: the ROI's bounding box grown by half the grid footprint (so that
        edge images can look in). Up: ``agl_m`` above the reference ground. Azimuth:
        [0, 360). Elevation: ``elevation_deg``.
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
        return np.array([[lo_xy[0], hi_xy[0]], [lo_xy[1], hi_xy[1]], [g + a_lo, g + a_hi],
                         [0.0, 360.0], [e_lo, e_hi]])

    def clip_views(self, views: np.ndarray) -> np.ndarray:
        """``views`` (n, 5) moved into the optimiser's search space, (n, 5).

        The one place where the optimiser clips a plan (random plans, mutation,
        crossover, refinement moves): every column to :meth:`bounds`. A terrain-relative
        altitude band replaces the ``up_m`` rule here and nowhere else.
        """
        b = self.bounds()
        return np.clip(np.asarray(views, dtype=np.float64), b[:, 0], b[:, 1])
