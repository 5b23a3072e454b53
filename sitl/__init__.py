"""fly-plan SITL: the built-in MAVLink vehicle (PX4 or ArduCopter personality) and the
launchers of the real autopilots. Imports nothing of fly-plan's other packages."""

from sitl.errors import SitlError
from sitl.link import Faults
from sitl.vehicle import SimConfig, SimVehicle, run_sitl

__all__ = ["SitlError", "SimVehicle", "SimConfig", "Faults", "run_sitl"]
