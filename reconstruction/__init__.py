"""fly-plan reconstruction simulation: a ground truth, a renderer of photos from it,
COLMAP, and the evaluation of the rebuilt cloud against the truth (the paper's §2.2).

Imports the planner (camera, terrain) and the mission layer (frames, records), never
:mod:`flyplan`.
"""

from reconstruction.errors import ReconstructionError

__all__ = ["ReconstructionError"]
