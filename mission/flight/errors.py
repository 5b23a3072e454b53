"""The flight's errors and the MAVLink result names they quote, imported by every module
of :mod:`mission.flight` and importing none of them (one import direction)."""

from __future__ import annotations

from mission.errors import MissionError

MISSION_RESULTS = {1: "ERROR", 2: "UNSUPPORTED_FRAME", 3: "UNSUPPORTED", 4: "NO_SPACE",
                   5: "INVALID", 6: "INVALID_PARAM1", 7: "INVALID_PARAM2",
                   8: "INVALID_PARAM3", 9: "INVALID_PARAM4", 10: "INVALID_PARAM5_X",
                   11: "INVALID_PARAM6_Y", 12: "INVALID_PARAM7", 13: "INVALID_SEQUENCE",
                   14: "DENIED", 15: "OPERATION_CANCELLED"}
MAV_RESULTS = {1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
               5: "IN_PROGRESS", 6: "CANCELLED"}


class FlightError(MissionError, RuntimeError):
    """The flight could not go on (vehicle lost, refused command, wrong home)."""


class Interrupted(Exception):
    """The user asked the flight to stop (Ctrl-C / SIGTERM) while fly-plan waited."""


class FlightAborted(MissionError, RuntimeError):
    """The user interrupted the flight; the vehicle was told ``action`` and acknowledged."""

    exit_code = 130  # 128 + SIGINT, as a shell expects

    def __init__(self, text: str, action: str):
        super().__init__(text)
        self.action = action


class TakenOver(FlightAborted):
    """Someone else took the vehicle (a pilot on the transmitter, another ground station,
    a failsafe, a crash check): fly-plan commanded nothing from then on, followed it down,
    and stops the run so that the pilot decides whether to go on (``--resume``)."""

    exit_code = 4

    def __init__(self, text: str, by: str, reason: str, mode: str, sortie: int,
                 photos: int):
        super().__init__(text, "none")
        self.by, self.reason, self.mode = by, reason, mode
        self.sortie, self.photos = sortie, photos
        self.status = None  # the flight's last status (its logs), set once it has landed
