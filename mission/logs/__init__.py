"""Executed camera poses from what a drone brings home: logs and photos.

Every reader returns a :class:`PoseLog`: the capture poses it found (one
:class:`ExecutedPose` per photo, in time order) and, where the source has one, the
vehicle's :class:`Track` (position, attitude, gimbal over time), which photos without
a position of their own are matched to. One module a format:

- :mod:`.ulog`: PX4 ULog (``.ulg``, pyulog);
- :mod:`.tlog`: MAVLink telemetry logs (``.tlog``, pymavlink);
- :mod:`.dataflash`: ArduPilot DataFlash (``.bin``, DFReader), every layout since 3.2;
- :mod:`.photos` (+ :mod:`.xmp`): photos (JPEG, TIFF, PNG): GPS EXIF and vendor XMP;
- photos + a log: each photo's time (+ a clock offset) is looked up in the log's track.

:func:`read_source` is the one entry point; it shows each source's console notes
(warnings of the readers underneath, skipped files, a folder's summary) on stderr, never
on stdout, so that ``--json`` output stays JSON.
"""

from __future__ import annotations

import sys
from pathlib import Path

from mission.errors import InputFileError
from mission.frames import gps_to_unix_s
from mission.logs.common import (ExecutedPose, NoPoseError, PoseLog, Track,
                                 camera_attitude_deg, fill_altitudes)
from mission.logs.dataflash import read_dataflash
from mission.logs.photos import (PHOTO_SUFFIXES, read_one_photo, read_photo_tags,
                                 read_photos)
from mission.logs.tlog import read_tlog
from mission.logs.ulog import read_ulog

__all__ = ["ExecutedPose", "NoPoseError", "PoseLog", "Track", "camera_attitude_deg",
           "fill_altitudes", "gps_to_unix_s", "read_log", "read_source", "read_photo_tags",
           "read_photos", "read_ulog", "read_tlog", "read_dataflash", "PHOTO_SUFFIXES"]


def read_log(path: Path) -> PoseLog:
    """A log file by its type (content, then suffix)."""
    path = Path(path)
    if not path.is_file():
        raise InputFileError(f"{path}: log file not found")
    with open(path, "rb") as f:
        head = f.read(16)
    suffix = path.suffix.lower()
    if head.startswith(b"ULog") or suffix == ".ulg":
        return read_ulog(path)
    if head[:2] == b"\xa3\x95" or suffix in (".bin", ".log"):
        return read_dataflash(path)
    if suffix == ".tlog":
        return read_tlog(path)
    raise InputFileError(f"{path}: unknown log type {suffix!r}: use .ulg (PX4), .tlog "
                         f"(MAVLink) or .bin (ArduPilot DataFlash), or a folder of photos")


def _show(log: PoseLog) -> PoseLog:
    for line in log.console:
        print(f"fly-plan: {line}", file=sys.stderr)
    return log


def read_source(source: str | Path, photos: str | Path | None = None,
                clock_offset_s: float = 0.0) -> PoseLog:
    """Executed poses from a log, a folder of photos, or a log paired with photos."""
    source = Path(source)
    if source.is_dir():
        if photos is not None:
            raise InputFileError(f"{source}: a folder of photos needs no --photos; give a "
                                 f"log file as SOURCE to pair it with {photos}")
        return _show(read_photos(source, clock_offset_s))
    if source.is_file() and source.suffix.lower() in PHOTO_SUFFIXES:
        return _show(read_one_photo(source, clock_offset_s))
    log = _show(read_log(source))
    if photos is not None:
        if not Path(photos).is_dir():
            raise InputFileError(f"--photos {photos}: not a folder")
        return _show(read_photos(Path(photos), clock_offset_s, log))
    return log
