"""fly-plan planner: terrain, camera, visibility scoring, baselines, optimiser, TSP.

Pure: arrays and frozen dataclasses in, arrays and dataclasses out. The only I/O is the
DEM loader in :mod:`planner.terrain`. One local frame: x east, y north, z up, metres;
z in the DEM's own vertical datum. Angles are degrees at the edges, radians in kernels;
azimuth is compass (clockwise from north), elevation -90 is nadir.
"""

from planner.errors import CameraError, PlanError, PlannerError, TerrainError

__all__ = ["PlannerError", "TerrainError", "CameraError", "PlanError"]
