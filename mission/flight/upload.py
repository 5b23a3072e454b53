"""The mission upload over a lossy link, as a ground station must do it, for both autopilots.

One transfer is the handshake of QGC's PlanManager and MAVSDK's MissionTransferClient:
MISSION_COUNT, resent while no request comes (the count or the first request was lost);
every MISSION_REQUEST(_INT) answered with its item, duplicates too (a request crossing an
item on a slow link; MAVSDK gives up after five of them for one item, which a 200 ms link
with PX4's 250 ms re-request already exceeds); the final MISSION_ACK decides. Unlike
either, a transfer that dies (the vehicle stops asking, gives up on its own — ArduPilot's
OPERATION_CANCELLED, PX4's silent "Operation timeout" — or answers MAV_MISSION_ERROR) is
cancelled (MISSION_ACK OPERATION_CANCELLED, which puts PX4 back to idle) and started again,
a bounded number of times; a refusal (DENIED, UNSUPPORTED, NO_SPACE, INVALID...) is final.

After the last item, a lost final acknowledgement is asked for again by resending the last
item: PX4 answers a repeat of the last item after the transfer with MAV_MISSION_ACCEPTED
(``MavlinkMissionManager::handle_mission_item_both``, idle state), ArduPilot with
MAV_MISSION_ERROR (``GCS_MAVLINK::handle_mission_item``: not receiving), which starts the
transfer again.
"""

from __future__ import annotations

import time

from mission import encode
from mission.flight.errors import MISSION_RESULTS, FlightError

KINDS = ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")
ACCEPTED, ERROR, INVALID_SEQUENCE, OPERATION_CANCELLED = 0, 1, 13, 15
RETRYABLE = {ERROR: "ERROR", OPERATION_CANCELLED: "OPERATION_CANCELLED"}
ATTEMPTS = 5          # whole transfers before the upload fails
COUNT_TRIES = 5       # MISSION_COUNTs per transfer (QGC: _maxRetryCount 5)
ACK_TIMEOUT_S = 1.5   # QGC's _ackTimeoutMilliseconds: the answer to a count or last item
STALL_S = 5.0         # nothing from the vehicle's mission protocol: the transfer is dead
LAST_ITEM_TRIES = 3   # repeats of the last item while its acknowledgement does not come


class _Retry(Exception):
    """This transfer died; a new one may succeed."""


def upload_mission(link, items: list[encode.RawItem], what: str = "the mission upload",
                   attempts: int = ATTEMPTS) -> int:
    """Upload ``items`` (seq 0..n-1) over ``link`` (a :class:`mission.flight.link._Link`);
    returns the number of transfers it took. One-line FlightError on a refusal, or when
    ``attempts`` transfers all died."""
    why = ""
    for attempt in range(1, attempts + 1):
        try:
            _transfer(link, items, what)
        except _Retry as e:
            why = str(e)
            link.rec.record.event("upload", f"{what}: transfer {attempt} of {attempts} "
                                  f"failed ({why})")
            _cancel(link)
            continue
        if attempt > 1:
            link.rec.record.event("upload", f"{what}: accepted at transfer {attempt}")
        return attempt
    raise FlightError(f"{what}: not accepted after {attempts} transfers (the last: {why})")


def _for_us(link):
    """Mission messages addressed to this ground station (a forwarded link also carries
    the vehicle's answers to others) about missions (not fences or rally points)."""
    own = link.mav.srcSystem

    def mine(msg) -> bool:
        return (getattr(msg, "target_system", 0) in (0, own)
                and getattr(msg, "mission_type", 0) in (0, None))
    return mine


def _cancel(link) -> None:
    """End the vehicle's side of a dead transfer, as MAVSDK's cancel does."""
    link.mav.mission_ack_send(*link.target, OPERATION_CANCELLED, 0)
    time.sleep(0.2)  # let the vehicle's last answers to the dead transfer arrive
    link.rec.flush(KINDS)


def send_item(mav, target: tuple[int, int], it: encode.RawItem,
              current: int | None = None) -> None:
    """MISSION_ITEM_INT of ``it`` on pymavlink's ``mav`` to ``target`` (system, component),
    x/y scaled as its frame wants; ``current``: sent instead of the item's own."""
    k = encode.xy_scale(it.frame)
    mav.mission_item_int_send(*target, it.seq, it.frame, it.command,
                              it.current if current is None else current,
                              it.autocontinue, it.param1, it.param2, it.param3,
                              it.param4, int(round(it.x * k)), int(round(it.y * k)), it.z, 0)


def _send_item(link, it: encode.RawItem) -> None:
    send_item(link.mav, link.target, it)


def _transfer(link, items, what: str) -> None:
    """One transfer; returns on MAV_MISSION_ACCEPTED, raises _Retry or FlightError."""
    rec, n, mine = link.rec, len(items), _for_us(link)
    rec.flush(KINDS)
    link.mav.mission_count_send(*link.target, n, 0)
    counts, last_tries, answered = 1, 0, set()
    sent = heard = time.monotonic()
    while True:
        msg = rec.take(KINDS, 0.1, mine)
        rec.check(link.lt, what)
        now = time.monotonic()
        if msg is None:
            if not answered and now - sent > ACK_TIMEOUT_S:
                if counts >= COUNT_TRIES:
                    raise _Retry(f"no request after {counts} MISSION_COUNTs")
                link.mav.mission_count_send(*link.target, n, 0)  # the count was lost
                counts, sent = counts + 1, now
            elif n - 1 in answered:
                if now - sent <= ACK_TIMEOUT_S:
                    continue
                if last_tries >= LAST_ITEM_TRIES:
                    raise _Retry(f"no final MISSION_ACK after the last item, sent "
                                 f"{last_tries + 1} times")
                _send_item(link, items[n - 1])  # the last item or its acknowledgement lost
                last_tries, sent = last_tries + 1, now
            elif answered and now - heard > STALL_S:
                raise _Retry(f"the vehicle went quiet after asking for {len(answered)} of "
                             f"{n} items")
            continue
        heard = now
        if msg.get_type() == "MISSION_ACK":
            if msg.type == ACCEPTED:
                return
            if msg.type == INVALID_SEQUENCE:  # ArduPilot's answer to a duplicate item
                continue
            if msg.type in RETRYABLE:
                raise _Retry(f"the vehicle answered MAV_MISSION_{RETRYABLE[msg.type]} after "
                             f"asking for {len(answered)} of {n} items")
            raise FlightError(f"the vehicle refused {what}: MAV_MISSION_"
                              f"{MISSION_RESULTS.get(msg.type, msg.type)} (after "
                              f"{len(answered)} of {n} items)")
        if 0 <= msg.seq < n:
            _send_item(link, items[msg.seq])
            answered.add(msg.seq)
            sent = now


def set_current_item(link, seq: int, ready, timeout_s: float = 15.0,
                     what: str = "the mission's current item reset") -> None:
    """MISSION_SET_CURRENT, resent (it has no acknowledgement of its own) until
    ``ready(state)`` holds, as MAVSDK's SetCurrentWorkItem waits for MISSION_CURRENT."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        link.mav.mission_set_current_send(*link.target, seq)
        try:
            link.rec.wait(ready, ACK_TIMEOUT_S, what, link.lt)
            return
        except FlightError as e:
            if not str(e).startswith("timed out"):
                raise  # the vehicle was lost: no point in asking again
    raise FlightError(f"timed out after {timeout_s:.0f} s waiting for {what} (MISSION_CURRENT "
                      f"item {seq})")
