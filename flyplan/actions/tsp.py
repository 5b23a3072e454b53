"""``fly-plan tsp``: read a TSPLIB file and solve it with the planner's exact TSP."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mission.errors import InputFileError
from planner.tsplib import TsplibInstance, parse_best_known, parse_tour, parse_tsplib, solve_instance


def _read(path: Path, what: str) -> str:
    if not path.is_file():
        raise InputFileError(f"{path}: {what} not found")
    try:
        return path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(f"{path}: cannot read ({exc})") from None


def read_tsplib(path: str | Path) -> TsplibInstance:
    """The instance of a TSPLIB .tsp file (named after the file when it has no NAME)."""
    path = Path(path)
    return parse_tsplib(_read(path, "TSPLIB file"), str(path), path.stem)


def read_tour(path: str | Path) -> np.ndarray:
    """0-based node order of a TSPLIB .tour file."""
    return parse_tour(_read(Path(path), "TSPLIB tour file"))


def best_known(path: str | Path) -> dict[str, int]:
    """Optima listed in a bestSolutions.txt file."""
    return parse_best_known(_read(Path(path), "list of optima"))


def solve_tsplib(path: str | Path, time_limit_s: float = 300.0) -> dict:
    """Solve a TSPLIB file; see :func:`planner.tsplib.solve_instance` for the keys."""
    return solve_instance(read_tsplib(path), time_limit_s)
