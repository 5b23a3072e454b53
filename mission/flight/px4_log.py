"""PX4's own log (ULog) over MAVLink after landing, through MAVSDK's LogFiles.

A ULog grows with the flight (PX4's default logging: about 35 kB per second of flight in
SIH, 63 MB for the demo) and PX4 streams it at what its MAVLink link gives (25 kB/s from
the SITL in a namespace, less over a radio): a long flight's log can take longer than a
user waits. The download measures its own rate and gives up early, saying how long it
would take and where else the log is (the vehicle's SD card, ``fly-plan rescore FILE``).
"""

from __future__ import annotations

import asyncio
import math
import time
from pathlib import Path

from mission.flight.record import LinkRecorder

BUDGET_S = 300.0   # the longest a log download may take
MEASURE_S = 15.0   # how long to measure the rate before predicting the end


def predicted_total_s(progress: float, elapsed_s: float) -> float | None:
    """How long the whole download takes at its rate so far; None: too early to say."""
    if elapsed_s < MEASURE_S:
        return None
    return math.inf if not progress > 0.0 else elapsed_s / progress


async def download_px4_log(logs, folder: Path, rec: LinkRecorder) -> Path | None:
    """The newest ULog into ``folder``; None (and why, in the event log) if none."""
    try:
        entries = await asyncio.wait_for(logs.get_entries(), 20)
    except Exception as e:
        rec.record.event("log", f"no log list from the vehicle: {type(e).__name__} {e}")
        return None
    if not entries:
        rec.record.event("log", "the vehicle lists no log")
        return None
    # The newest by its date (MAVSDK: ISO 8601 UTC): PX4 numbers its logs in the order it
    # reads its log folders (readdir, unsorted: on a tmpfs the newest comes first), so the
    # highest id can be an older flight's (mavlink_log_handler.cpp, LogListHelper).
    entry = max(entries, key=lambda e: (e.date or "", e.id))
    # A new name (MAVSDK will not overwrite: INVALID_ARGUMENT): an earlier run's log in
    # the folder (--resume) can have had the same id, and it is kept.
    path, k = Path(folder) / f"autopilot_{entry.id}.ulg", 0
    while path.exists():
        k += 1
        path = Path(folder) / f"autopilot_{entry.id}_{k}.ulg"
    t0 = time.monotonic()
    slow: list[float] = []

    async def go():
        async for _, data in logs.download_log_file(entry, str(path)):  # (result, progress)
            total = predicted_total_s(float(data.progress), time.monotonic() - t0)
            if total is not None and total > BUDGET_S:
                slow.append(total)
                return
    try:
        await asyncio.wait_for(go(), BUDGET_S)
    except Exception as e:
        rec.record.event("log", f"log {entry.id} download failed: {type(e).__name__} {e}")
        return None
    if slow:
        rate = "" if math.isinf(slow[0]) else f" (about {slow[0] / 60:.0f} min)"
        rec.record.event("log", f"log {entry.id} ({entry.size_bytes / 1e6:.1f} MB) is too "
                         f"large for this link{rate}: not downloaded; take it from the "
                         f"vehicle's SD card and run fly-plan rescore FILE")
        path.unlink(missing_ok=True)
        return None
    rec.record.event("log", f"downloaded log {entry.id} ({entry.size_bytes} bytes) to "
                     f"{path.name}")
    return path
