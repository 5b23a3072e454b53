"""Capture records (a ``captures.jsonl``, fly-plan's own or another tool's), checked once.

Every reader of a flight record outside the flight loop (``rescore``, ``simulate
--flight``) reads it here, so that they all take the same records: a ground station that
knows only AMSL writes ``alt_rel_m: null``, one that knows only the height above home
writes no ``alt_amsl_m``; either altitude gives the other through the site's home. What
no other field gives (position, camera direction, both altitudes) is refused in one line
naming the file, the line and the key.
"""

from __future__ import annotations

import math
from datetime import datetime, timezone
from pathlib import Path

from mission.flight.record import read_captures
from mission.logs.common import NoPoseError

REQUIRED = ("lat_deg", "lon_deg", "azimuth_deg", "elevation_deg")
ALTITUDES = ("alt_amsl_m", "alt_rel_m")
ALLOWED = ("a capture record needs lat_deg, lon_deg, azimuth_deg, elevation_deg and "
           "alt_amsl_m or alt_rel_m (numbers); image_index, time_utc, roll_deg and source "
           "may be left out")
NO_SOURCE = "no source given"


class RecordError(NoPoseError):
    """A capture record without a field that no other field gives, or with a bad value."""


def _number(rec: dict, key: str, where: str) -> float | None:
    """``rec[key]`` as a float, None when absent or null; a bad value is refused."""
    v = rec.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise RecordError(f"{where}: {key} is {v!r}, not a number ({ALLOWED})")
    return float(v)


def record_time_s(rec: dict) -> float | None:
    """UTC seconds of a record's ``time_utc`` (a time without an offset is UTC, as a
    flight record's times are), None without one."""
    t = rec.get("time_utc")
    if not t:
        return None
    dt = datetime.fromisoformat(t)
    return (dt if dt.tzinfo else dt.replace(tzinfo=timezone.utc)).timestamp()


def _time_ok(rec: dict, where: str) -> None:
    t = rec.get("time_utc")
    try:
        if t is not None and not isinstance(t, str):
            raise TypeError
        record_time_s(rec)
    except (TypeError, ValueError):
        raise RecordError(f"{where}: time_utc is {t!r}, not an ISO 8601 time "
                          f"({ALLOWED})") from None


def check_record(rec, k: int, where: str, home_alt_amsl_m: float | None = None) -> dict:
    """Record ``k`` (0-based, its line order) with its defaults filled in: image_index
    ``k``, roll 0, no time, and with ``home_alt_amsl_m`` both altitudes."""
    if not isinstance(rec, dict):
        raise RecordError(f"{where}: not a JSON object ({ALLOWED})")
    out = dict(rec)
    for key in REQUIRED:
        if _number(rec, key, where) is None:
            raise RecordError(f"{where}: no {key} ({ALLOWED})")
        out[key] = float(rec[key])
    amsl, rel = (_number(rec, key, where) for key in ALTITUDES)
    if amsl is None and rel is None:
        raise RecordError(f"{where}: neither alt_amsl_m nor alt_rel_m ({ALLOWED})")
    if home_alt_amsl_m is not None:
        amsl = rel + home_alt_amsl_m if amsl is None else amsl
        rel = amsl - home_alt_amsl_m if rel is None else rel
    index = rec.get("image_index", k)
    if isinstance(index, bool) or not isinstance(index, int):
        raise RecordError(f"{where}: image_index is {index!r}, not a whole number "
                          f"({ALLOWED})")
    _time_ok(rec, where)
    roll = _number(rec, "roll_deg", where)
    out.update(alt_amsl_m=amsl, alt_rel_m=rel, image_index=index,
               roll_deg=0.0 if roll is None else roll,
               time_utc=rec.get("time_utc"), source=str(rec.get("source") or NO_SOURCE))
    return out


def read_records(path: str | Path, home_alt_amsl_m: float | None = None) -> list[dict]:
    """The checked capture records of the ``captures.jsonl`` at ``path`` (a last line
    cut short by a crash is ignored, as the recorder writes line by line)."""
    return [check_record(r, k, f"{path}: line {k + 1}", home_alt_amsl_m)
            for k, r in enumerate(read_captures(path))]
