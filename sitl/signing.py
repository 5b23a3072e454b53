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


# --- a key for a real ArduPilot (tests, bench set-up) ------------------------------------
def setup_vehicle(url: str, key: bytes, timeout_s: float = 20.0) -> None:
    """Give an ArduPilot ``key`` with SETUP_SIGNING over ``url`` (pymavlink syntax; its
    USB / SERIAL0 link, which ArduPilot always accepts unsigned), and wait until the
    vehicle signs its heartbeats. Refused while armed (ArduPilot: "Won't setup signing
    when armed")."""
    import os
    from pymavlink import mavutil
    os.environ["MAVLINK20"] = "1"
    conn = mavutil.mavlink_connection(url, source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout_s)
        if hb is None:
            raise TimeoutError(f"no heartbeat on {url} within {timeout_s:g} s")
        conn.mav.setup_signing_send(hb.get_srcSystem(), 0, list(check_key(key)),
                                    timestamp_now())
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
            if m is not None and m.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED:
                return
        raise TimeoutError(f"the vehicle on {url} does not sign after SETUP_SIGNING")
    finally:
        conn.close()


def probe_unsigned(url: str, seconds: float = 3.0) -> dict:
    """An unsigned ground station on ``url`` listens for the vehicle's heartbeat, then
    tries to arm and to start a mission upload: {"heartbeat_signed": bool or None (none
    heard), "answers": [COMMAND_ACK, MISSION_REQUEST...]} - no answer when signing holds."""
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(url, source_system=254, source_component=190,
                                      dialect="ardupilotmega")
    answers, signed = [], None
    try:
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=10)
        if hb is not None:
            signed = bool(hb.get_header().incompat_flags & M.MAVLINK_IFLAG_SIGNED)
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            conn.mav.heartbeat_send(6, 8, 0, 0, 0)
            conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                       0, 0, 0, 0, 0, 0)
            conn.mav.mission_count_send(1, 1, 3, 0)
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                m = conn.recv_match(type=["COMMAND_ACK", "MISSION_REQUEST",
                                          "MISSION_REQUEST_INT", "MISSION_ACK"],
                                    blocking=True, timeout=0.1)
                if m is not None:
                    answers.append(m.get_type())
    finally:
        conn.close()
    return {"heartbeat_signed": signed, "answers": answers}


def _main(argv=None) -> int:
    """``python -m sitl.signing setup URL HEXKEY`` | ``probe URL``: see above."""
    import argparse
    import json
    ap = argparse.ArgumentParser(prog="python -m sitl.signing")
    sub = ap.add_subparsers(dest="what", required=True)
    s = sub.add_parser("setup")
    s.add_argument("url")
    s.add_argument("key_hex")
    p = sub.add_parser("probe")
    p.add_argument("url")
    p.add_argument("--out", help="write the answers here (JSON)")
    a = ap.parse_args(argv)
    if a.what == "setup":
        setup_vehicle(a.url, bytes.fromhex(a.key_hex))
        return 0
    got = probe_unsigned(a.url)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(got, f)
    print(f"unsigned ground station on {a.url}: {got}")
    return 0 if not got["answers"] else 1


if __name__ == "__main__":
    import sys
    sys.exit(_main())
