"""Exit statuses of ``fly-plan``, and which error ends in which.

Every error fly-plan raises on purpose (the roots of planner, mission, reconstruction
and sitl) and every command-line error ends as one line on stderr, without a traceback.
"""

from __future__ import annotations

import click

EXIT_OK = 0
EXIT_FAILURE = 1  # an unexpected error
EXIT_USAGE = 2  # bad input: a command-line value, a site file, a log, a plan file
EXIT_UNSAFE = 3  # planned (files written), but the mission to fly or export is not safe
EXIT_TAKEN_OVER = 4  # a pilot, another ground station or a failsafe took the vehicle
EXIT_INTERRUPTED = 130  # stopped by SIGINT/SIGTERM (128 + SIGINT, as shells do)


def known_errors() -> tuple[tuple[type[BaseException], int], ...]:
    """(error class, exit status) for each error root, first match wins."""
    from mission.build import MissionSafetyError
    from mission.errors import MissionError
    from mission.flight.errors import FlightAborted, TakenOver
    from planner.errors import PlannerError
    from reconstruction.errors import ReconstructionError
    from sitl.errors import SitlError
    from flyplan.interrupts import Interrupted
    return ((click.UsageError, EXIT_USAGE), (MissionSafetyError, EXIT_UNSAFE),
            (TakenOver, EXIT_TAKEN_OVER), (FlightAborted, EXIT_INTERRUPTED), (Interrupted, EXIT_INTERRUPTED),
            (MissionError, EXIT_USAGE),
            (PlannerError, EXIT_USAGE), (ReconstructionError, EXIT_USAGE),
            (SitlError, EXIT_USAGE))


def exit_code_for(exc: BaseException) -> int | None:
    """The exit status of a known error, None for any other."""
    for cls, code in known_errors():
        if isinstance(exc, cls):
            return code
    return None


def error_line(exc: BaseException) -> str:
    """The one line that reports ``exc``."""
    text = exc.format_message() if isinstance(exc, click.ClickException) else str(exc)
    return "fly-plan: error: " + " ".join(text.split())
