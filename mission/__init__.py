"""fly-plan mission layer: site files, frames and datums, missions, flights, re-scoring."""

from mission.errors import ConfigError, InputFileError, MissionError

__all__ = ["MissionError", "ConfigError", "InputFileError"]
