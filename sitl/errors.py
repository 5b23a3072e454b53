"""Errors raised by :mod:`sitl`: one root, subclasses that also inherit the builtin."""


class SitlError(Exception):
    """Root of every error the simulator, launchers and CLI raise on purpose."""


class UsageError(SitlError, ValueError):
    """A command-line value that cannot be used."""
