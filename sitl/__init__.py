"""fly-plan SITL: the built-in MAVLink vehicle and the PX4/ArduPilot launchers."""

from sitl.errors import SitlError
from sitl.vehicle import Faults, SimConfig, SimVehicle, run_sitl

__all__ = ["SitlError", "SimVehicle", "SimConfig", "Faults", "run_sitl"]
