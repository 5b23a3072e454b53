"""Telemetry rates that fit the link: the record's full rates on UDP/TCP; on a serial link
(a SiK radio at 57600 baud) rates scaled down until the stream fits a share of the line.

A serial line at B baud carries B / 10 bytes a second (8N1). A SiK radio is half duplex
(both directions share the air time, TDM) and the vehicle sends more than what we ask
for (heartbeats of each component, STATUSTEXT, CAMERA_FEEDBACK, the mission and
parameter protocols, its own default streams), so the streams we request get
``RADIO_SHARE`` of the line. Each message costs its largest payload plus MAVLink 2's 12
bytes of header and CRC, and 13 more when signed.
"""

from __future__ import annotations

RADIO_SHARE = 0.4
V2_FRAME_BYTES = 12
SIGNATURE_BYTES = 13
# What the record asks for (message id -> Hz): position and attitude for the track,
# the gimbal's attitude for each photo, mission progress, landed state, battery, GPS.
FULL_HZ = {33: 10.0, 30: 10.0, 42: 2.0, 245: 2.0, 1: 1.0, 158: 10.0, 285: 10.0, 24: 1.0}
# Never below: the flight's state machine waits on these (and a GPS-rate position).
FLOOR_HZ = {33: 2.0, 30: 1.0, 42: 1.0, 245: 1.0, 1: 0.5, 158: 1.0, 285: 1.0, 24: 0.5}


def frame_bytes(msg_id: int, signed: bool) -> int:
    """The most bytes one message takes on the wire (MAVLink 2)."""
    from pymavlink.dialects.v20 import ardupilotmega as M
    payload = M.mavlink_map[msg_id].unpacker.size
    return payload + V2_FRAME_BYTES + (SIGNATURE_BYTES if signed else 0)


def stream_bytes_s(rates: dict[int, float], signed: bool) -> float:
    """Bytes a second that ``rates`` need at most."""
    return sum(hz * frame_bytes(i, signed) for i, hz in rates.items())


def fit_rates(budget_B_s: float | None, signed: bool) -> dict[int, float]:
    """The full rates, or (with a budget) the fastest set that fits it: the stream that
    costs most is halved first, none below its floor."""
    rates = dict(FULL_HZ)
    if budget_B_s is None:
        return rates
    while stream_bytes_s(rates, signed) > budget_B_s:
        over = [i for i in rates if rates[i] > FLOOR_HZ[i]]
        if not over:
            break  # a line too slow even for the floors: the floors, and the vehicle's say
        worst = max(over, key=lambda i: rates[i] * frame_bytes(i, signed))
        rates[worst] = max(rates[worst] / 2, FLOOR_HZ[worst])
    return rates


def serial_baud(conn) -> int | None:
    """The baud rate of a pymavlink serial connection, None for a network one."""
    from pymavlink import mavutil
    return int(conn.baud) if isinstance(conn, mavutil.mavserial) else None


def link_rates(conn) -> dict[int, float]:
    """The rates to request on the pymavlink connection ``conn``."""
    baud = serial_baud(conn)
    signed = conn.mav.signing.sign_outgoing
    return fit_rates(None if baud is None else RADIO_SHARE * baud / 10.0, signed)
