"""Errors raised by :mod:`mission`: one root, subclasses that also inherit the builtin."""


class MissionError(Exception):
    """Root of every error the mission layer raises on purpose."""


class ConfigError(MissionError, ValueError):
    """A site file that cannot be used: malformed, unknown key, wrong type or range."""


class InputFileError(MissionError, FileNotFoundError):
    """A file named by the user (site file, ROI, plan) that is missing or unreadable."""


class ExportError(MissionError, ValueError):
    """A mission that cannot be written in the asked form (e.g. PX4 items for ArduPilot)."""
