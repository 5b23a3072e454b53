"""Photos whose message the link lost, recovered from the vehicle's own log.

On a lossy link a CAMERA_IMAGE_CAPTURED (PX4) or CAMERA_FEEDBACK (ArduPilot) can be lost
for good: PX4's autopilot stream sends each capture once and a re-request gets nothing new
(``streams/CAMERA_IMAGE_CAPTURED.hpp`` sends only on a fresh ``camera_capture``), unlike a
MAVLink camera, which MAVSDK asks again by index. The vehicle's log holds every capture
(ULog ``camera_capture``, DataFlash ``CAM``), numbered as the messages are: after landing,
each photo the log has and the record lacks is added to the record from the log (its
source says so) and the record is put back in image order.
"""

from __future__ import annotations

from pathlib import Path

from mission.errors import MissionError
from mission.flight.record import FlightRecord


def _log_poses(path: Path) -> dict[int, object]:
    """The log's camera poses by image index ({} when the log has none or is unreadable)."""
    from mission.logs import read_log
    try:
        log = read_log(Path(path))
    except (MissionError, OSError, ValueError):
        return {}
    out = {}
    for p in log.poses:
        head, _, num = p.name.partition(" ")
        if head == "image" and num.isdigit():
            out[int(num)] = p
    return out


def recover_lost_photos(record: FlightRecord, logs: list[Path], expected: int) -> list[int]:
    """Add to ``record`` every photo of ``logs`` (the vehicle's own logs) it lacks, when it
    holds fewer than the ``expected`` photos; returns their image indices (an event names
    them)."""
    off = getattr(record, "index_offset", 0)  # a resumed run's earlier photos come first
    have = {int(r["image_index"]) - off for r in record.captures if r["image_index"] >= off}
    added: list[int] = []
    if len(have) >= expected:
        return added
    for path in logs:
        if not Path(path).is_file():
            continue
        for idx, p in sorted(_log_poses(path).items()):
            if idx in have or p.alt_amsl_m is None:
                continue
            record.capture(idx, p.lat_deg, p.lon_deg, p.alt_amsl_m, p.azimuth_deg,
                           p.elevation_deg, p.roll_deg, f"vehicle log {Path(path).name}: "
                           f"{p.source}", p.t_unix_s or 0.0)
            have.add(idx)
            added.append(idx)
    if added:
        record.sort_captures()
        record.event("photos", f"{len(added)} photo message(s) lost on the link recovered "
                     f"from the vehicle's log: image(s) {', '.join(map(str, added))}")
    return added
