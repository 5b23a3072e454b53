"""fly-plan SITL: the built-in MAVLink vehicle, PX4/ArduPilot launchers, and the CLI."""

from sitl.errors import SitlError

__all__ = ["SitlError"]
