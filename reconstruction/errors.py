"""Errors raised by :mod:`reconstruction`: one root, subclasses that also inherit the builtin."""


class ReconstructionError(Exception):
    """Root of every error the reconstruction simulation raises on purpose."""


class RenderError(ReconstructionError, ValueError):
    """A render request with impossible values (scale, mismatched cameras)."""


class AlignmentError(ReconstructionError, ValueError):
    """Too few point pairs to align a reconstruction to the truth."""


class MappingError(ReconstructionError, RuntimeError):
    """COLMAP could not build a model from the photos (no overlap, nothing registered)."""


class DenseOptionsError(ReconstructionError, ValueError):
    """Dense-step settings outside what they allow (mode, downscale, margins)."""


class EngineError(ReconstructionError, RuntimeError):
    """An external engine (OpenMVS) is missing or failed; the message says which and why."""
