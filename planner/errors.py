"""Errors raised by :mod:`planner`: one root, subclasses that also inherit the builtin."""


class PlannerError(Exception):
    """Root of every error the planner raises on purpose."""


class TerrainError(PlannerError, ValueError):
    """A DEM or terrain request that cannot be turned into a planning terrain."""


class CameraError(PlannerError, ValueError):
    """A camera model with impossible parameters."""


class PlanError(PlannerError, ValueError):
    """A view plan (image set) with the wrong shape or impossible values."""


class TsplibError(PlannerError, ValueError):
    """A TSPLIB instance that is malformed or of a kind the solver does not take."""
