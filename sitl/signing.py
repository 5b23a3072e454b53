"""MAVLink 2 signing of the built-in vehicle, as ArduPilot does it (GCS_Signing.cpp).

With a key, every message the vehicle sends is signed, and an incoming message that is
unsigned or wrongly signed (or a replay: a timestamp not newer than its stream's last) is
dropped before the vehicle sees it, except RADIO_STATUS and RADIO, which a telemetry radio
injects unsigned (ArduPilot's ``accept_list``). ArduPilot also accepts anything on its
channel 0 (USB, assumed secure); the built-in vehicle's links are both UDP telemetry
links, so it has no such channel. A dropped datagram does not move the link's peer: a
ground station without the key cannot steal the vehicle's replies.

pymavlink implements the signature (HMAC-like SHA-256 over key, header, payload, CRC,
link id and timestamp, first 6 bytes) and the per-stream replay check; this module only
sets it up and counts what it rejected.
"""

from __future__ import annotations

import time

from pymavlink.dialects.v20 import ardupilotmega as M

KEY_BYTES = 32
# What ArduPilot accepts unsigned on a signed link (a SiK radio's own reports).
UNSIGNED_OK = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})
EPOCH_2015_S = 1420070400  # MAVLink signing timestamps: 10 us units since 2015-01-01


def timestamp_now() -> int:
    """The signing timestamp of the wall clock (ArduPilot takes it from GPS time)."""
    return int((max(time.time(), EPOCH_2015_S) - EPOCH_2015_S) * 100_000)


def accept_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: only a radio's own messages."""
    return msg_id in UNSIGNED_OK


def check_key(key) -> bytes:
    """``key`` as 32 bytes, else a ValueError naming what it is."""
    key = bytes(key)
    if len(key) != KEY_BYTES:
        raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes, not {len(key)}")
    return key


def sign(mav: M.MAVLink, key: bytes, link_id: int) -> M.MAVLink:
    """Sign what ``mav`` sends and check what it parses (returns ``mav``)."""
    s = mav.signing
    s.secret_key = check_key(key)
    s.sign_outgoing = True
    s.allow_unsigned_callback = accept_unsigned
    s.link_id = link_id
    s.timestamp = max(s.timestamp, timestamp_now())
    return mav


def rejected(mav: M.MAVLink) -> int:
    """How many messages ``mav``'s parser dropped for their signature (or its absence)."""
    return mav.signing.reject_count if mav.signing.secret_key is not None else 0
