"""Errors raised by :mod:`sitl`: one root, subclasses that also inherit the builtin."""


class SitlError(Exception):
    """Root of every error the simulator and launchers raise on purpose."""
