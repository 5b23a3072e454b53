"""Where a JPEG's image ends: its markers walked from SOI to the EOI that closes the image.

Many cameras store more after the image's end-of-image marker (DJI R-JPEG thermal data,
a motion photo's video or second JPEG, Samsung's trailer, zero padding); that trailer is
legal and ignored. A file is truncated only when it ends before that EOI: inside a marker
segment or inside the entropy-coded data of a scan. The last two bytes of a file say
nothing about either, and an FF D9 inside an EXIF thumbnail is not the image's end, so
the markers are walked (segments by their length, scans up to the next real marker).
"""

from __future__ import annotations

import re
from pathlib import Path

from mission.errors import InputFileError

JPEG_START = b"\xff\xd8\xff"  # SOI and the first byte of the next marker
EOI, SOS = 0xD9, 0xDA
STANDALONE = {0x00, 0x01, *range(0xD0, 0xD9)}  # markers without a length: TEM, RSTn, SOI
SHOWN_BYTES = 8  # how much of a file that is not a JPEG its reason shows
SEGMENT_NAMES = {0xC0: "SOF0", 0xC1: "SOF1", 0xC2: "SOF2", 0xC4: "DHT", 0xDA: "SOS",
                 0xDB: "DQT", 0xDD: "DRI", 0xFE: "COM",
                 **{0xE0 + k: f"APP{k}" for k in range(16)}}
# In entropy-coded data FF 00 is a stuffed FF and FF D0-D7 a restart marker; any other
# FF xx is the marker that ends the scan (FF FF: fill bytes before it). A pattern that
# starts with a literal byte is searched at memchr speed: ~7 ms for a 14 MB photo.
_SCAN_END = re.compile(rb"\xff[^\x00\xd0-\xd7]")


class NotJpegError(InputFileError):
    """A file named .jpg/.jpeg whose bytes do not start as a JPEG's."""

    kind = "not a JPEG"


class TruncatedJpegError(InputFileError):
    """A JPEG that ends before the end-of-image marker of its image."""

    kind = "truncated"


def is_jpeg(head: bytes) -> bool:
    return head.startswith(JPEG_START)


def not_jpeg_reason(head: bytes) -> str:
    """``not a JPEG (starts with 68 65 6C 6C 6F 0A "hello.", not FF D8 FF)``."""
    shown = head[:SHOWN_BYTES]
    if not shown:
        return "not a JPEG (empty)"
    hexes = " ".join(f"{b:02X}" for b in shown)
    text = "".join(chr(b) if 0x20 <= b < 0x7F else "." for b in shown)
    return f'not a JPEG (starts with {hexes} "{text}", not FF D8 FF)'


def _segment(marker: int) -> str:
    name = SEGMENT_NAMES.get(marker)
    return f"FF {marker:02X}" + (f" ({name})" if name else "")


def image_end(data: bytes) -> int:
    """The offset just past the EOI that ends the image in ``data`` (a whole JPEG file,
    starting with SOI); a ``ValueError`` saying where the file ends when it is cut short."""
    n, i = len(data), 2
    while True:
        if data[i:i + 1] != b"\xff":  # a stray byte between segments, skipped as decoders do
            i = data.find(b"\xff", i)
            if i < 0:
                raise ValueError(f"the file ends at byte {n} between two segments")
        while i < n and data[i] == 0xFF:  # fill bytes before a marker
            i += 1
        if i >= n:
            raise ValueError(f"the file ends at byte {n} between two segments")
        marker = data[i]
        i += 1
        if marker == EOI:
            return i
        if marker in STANDALONE:
            continue
        length = int.from_bytes(data[i:i + 2], "big")
        if i + 2 > n or i + length > n:
            raise ValueError(f"the file ends at byte {n} inside its {_segment(marker)} "
                             f"segment")
        i += length
        if marker == SOS:
            found = _SCAN_END.search(data, i)
            if found is None:
                raise ValueError(f"the file ends at byte {n} inside the image data")
            i = found.start()


def trailer_bytes(path: Path) -> int:
    """How many bytes follow the image of the JPEG at ``path`` (0 when none).

    Refuses, in one line, a file that is not a JPEG (naming its first bytes) and one
    that ends before its end-of-image marker.
    """
    data = Path(path).read_bytes()
    if not is_jpeg(data):
        raise NotJpegError(f"{path}: {not_jpeg_reason(data)}")
    try:
        return len(data) - image_end(data)
    except ValueError as exc:
        raise TruncatedJpegError(f"{path}: truncated JPEG ({exc}, before the "
                                 f"end-of-image marker)") from None
