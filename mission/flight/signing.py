"""MAVLink 2 signing on the ground side: the key file, a signed pymavlink link, and a
signing relay for MAVSDK, which cannot sign.

The key file (``--signing-key-file FILE``) holds one line:

* a passphrase: the key is SHA-256 of its UTF-8 bytes, as QGroundControl
  (``MAVLinkSigning::_setSigningKey``), Mission Planner and MAVProxy (``signing setup
  PASSPHRASE``, ``passphrase_to_key``) derive it, so the same passphrase given to any of
  them gives the same 32-byte key; or
* ``hex:`` and 64 hex digits: the 32-byte key itself (as ArduPilot stores it, e.g. read
  from another tool).

Leading and trailing blanks and the line end are not part of the passphrase. Anything
else (no file, an empty one, several lines, ``hex:`` of another length) is refused in one
line before anything is planned or flown.

Once signing is on, every message we send is signed and every message we receive must be
signed with the key (pymavlink drops the others, counted), except RADIO_STATUS and RADIO,
which a SiK radio injects unsigned — ArduPilot's and QGC's accept list.

MAVSDK (mavsdk-python 4.1 here; MAVSDK issue #1060, MAVSDK-Java #35) has no signing, so
on the PX4 path :class:`SigningRelay` stands between mavsdk_server and the vehicle: MAVSDK
talks unsigned to the relay on 127.0.0.1 only, the relay signs what goes to the vehicle
and checks what comes back (an unsigned or wrongly signed message never reaches MAVSDK).
"""

from __future__ import annotations

import hashlib
import os
import re
import select
import socket
import threading
from pathlib import Path

from mission.errors import MissionError
from mission.flight.errors import FlightError

KEY_BYTES = 32
HEX_PREFIX = "hex:"
RADIO_STATUS, RADIO = 109, 166  # a SiK radio's own reports, unsigned by design
UNSIGNED_OK = frozenset({RADIO_STATUS, RADIO})
EPOCH_2015_S = 1420070400


class SigningKeyError(MissionError, ValueError):
    """A --signing-key-file that holds no usable key."""


def passphrase_to_key(passphrase: str) -> bytes:
    """The 32-byte key of a passphrase: SHA-256, as QGC, Mission Planner and MAVProxy."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def read_signing_key(path: str | os.PathLike) -> bytes:
    """The 32-byte key in ``path`` (a passphrase line, or ``hex:`` + 64 hex digits)."""
    where = f"--signing-key-file {path}"
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise SigningKeyError(f"{where}: cannot read it ({e.strerror or e})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SigningKeyError(f"{where}: not UTF-8 text; write a passphrase line, or "
                              f"{HEX_PREFIX} and 64 hex digits") from None
    lines = [x.strip() for x in text.splitlines() if x.strip()]
    if len(lines) != 1:
        raise SigningKeyError(f"{where}: {len(lines)} non-empty lines, needs exactly one "
                              f"(a passphrase, or {HEX_PREFIX} and 64 hex digits)")
    line = lines[0]
    if line.lower().startswith(HEX_PREFIX):
        digits = line[len(HEX_PREFIX):].strip()
        if not re.fullmatch(r"[0-9a-fA-F]{64}", digits):
            raise SigningKeyError(f"{where}: {HEX_PREFIX} needs 64 hex digits (32 bytes), "
                                  f"got {len(digits)} characters")
        key = bytes.fromhex(digits)
    else:
        key = passphrase_to_key(line)
    if not any(key):
        raise SigningKeyError(f"{where}: an all-zero key means 'signing off' to ArduPilot")
    return key


def timestamp_now() -> int:
    """A signing timestamp from the wall clock (10 us since 2015-01-01), as MAVProxy and
    QGC do: the vehicle refuses a new stream more than a minute older than its own."""
    import time
    return int((max(time.time(), EPOCH_2015_S) - EPOCH_2015_S) * 100_000)


def accept_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: only the radio's own messages."""
    return msg_id in UNSIGNED_OK


def force_mavlink2(conn) -> None:
    """Make a pymavlink connection speak MAVLink 2 now (signing needs it). mavutil would
    otherwise switch on the first MAVLink 2 byte it hears by replacing ``conn.mav``, and
    the signing set on the old one would be lost."""
    from pymavlink import mavutil
    if conn.WIRE_PROTOCOL_VERSION == "2.0" and not conn.first_byte:
        return
    if not mavutil.mavlink20():
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect(mavutil.current_dialect)
    mav = mavutil.mavlink.MAVLink(conn, srcSystem=conn.source_system,
                                  srcComponent=conn.source_component)
    mav.robust_parsing = conn.robust_parsing
    conn.mav, conn.first_byte = mav, False
    conn.WIRE_PROTOCOL_VERSION = "2.0"


def sign_link(conn, key: bytes | None) -> None:
    """Sign what the pymavlink connection ``conn`` sends; drop what it receives unsigned
    or wrongly signed (the radio's RADIO_STATUS excepted). Nothing with ``key`` None."""
    if key is None:
        return
    force_mavlink2(conn)
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=accept_unsigned,
                       initial_timestamp=timestamp_now())


def signing_counts(mav) -> dict:
    """What a signed link's parser saw: good, bad, unsigned accepted, rejected."""
    s = mav.signing
    return {"signed": s.sig_count, "good": s.goodsig_count, "bad": s.badsig_count,
            "unsigned_accepted": s.unsigned_count, "rejected": s.reject_count}


def mismatch_hint(conns) -> str | None:
    """Why a signed flight heard no vehicle, when that is why: what the signed pymavlink
    connections ``conns`` (None ignored) dropped, with not one good signature."""
    sigs = [c.mav.signing for c in conns if c is not None and c.mav.signing.secret_key]
    dropped = sum(s.reject_count for s in sigs)
    if not sigs or not dropped or any(s.goodsig_count for s in sigs):
        return None
    return (f"{dropped} messages from the vehicle were unsigned or signed with another key "
            f"and were dropped: is the vehicle's key the one in --signing-key-file?")


class SigningRelay:
    """Relay between local unsigned MAVLink peers (MAVSDK, the recorder) and a vehicle
    link that is signed both ways.

    ``vehicle``: a pymavlink device string (``udpin:0.0.0.0:14540``, ``tcp:HOST:PORT``,
    ``/dev/ttyUSB0``) and ``baud``; ``peers``: local UDP ports where the vehicle's checked
    messages are sent (each listens as ``udpin``). What a peer sends back is signed and
    passed to the vehicle. Messages keep their system, component and sequence numbers:
    only the signature is added (towards the vehicle) or removed (towards the peers).
    """

    def __init__(self, vehicle: str, baud: int, key: bytes, peers: list[int]):
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import ardupilotmega as M
        self.M = M
        try:
            self.conn = mavutil.mavlink_connection(vehicle, baud=baud, source_system=255,
                                                   source_component=190,
                                                   dialect="ardupilotmega")
        except OSError as e:  # refused TCP, missing serial device, port in use
            raise FlightError(f"cannot open {vehicle}: {e.strerror or e}") from None
        sign_link(self.conn, key)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.peers = [("127.0.0.1", p) for p in peers]
        self._plain = M.MAVLink(None)       # re-packs the vehicle's messages unsigned
        self._parser = M.MAVLink(None)      # parses the peers' messages
        self._parser.robust_parsing = True
        self._stop = threading.Event()
        self.counts = {"to_vehicle": 0, "from_vehicle": 0, "bytes_to_vehicle": 0}
        self._threads = [threading.Thread(target=f, daemon=True, name=f"fly-plan-{n}")
                         for f, n in ((self._down, "relay-down"), (self._up, "relay-up"))]

    def start(self) -> "SigningRelay":
        for t in self._threads:
            t.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        for t in self._threads:
            if t.is_alive():
                t.join(timeout=2)
        self.sock.close()
        self.conn.close()

    @staticmethod
    def _repack(msg, enc) -> bytes:
        """``msg`` packed by ``enc`` with the sender's ids and sequence number."""
        enc.srcSystem, enc.srcComponent, enc.seq = (msg.get_srcSystem(),
                                                    msg.get_srcComponent(), msg.get_seq())
        return msg.pack(enc)

    def _down(self) -> None:
        """Vehicle -> peers: only what passed the signature check, without signature."""
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            try:
                buf = self._repack(msg, self._plain)
            except Exception:  # a message this dialect cannot re-encode: not passed on
                continue
            for peer in self.peers:
                try:
                    self.sock.sendto(buf, peer)
                except OSError:
                    pass  # that peer is not listening (yet)
            self.counts["from_vehicle"] += 1

    def _up(self) -> None:
        """Peers -> vehicle: every message signed with the key."""
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self.sock], [], [], 0.2)
                if not ready:
                    continue
                data, _ = self.sock.recvfrom(65536)
            except OSError:
                return
            for msg in self._parser.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                try:
                    buf = self._repack(msg, self.conn.mav)
                    self.conn.write(buf)
                    self.counts["to_vehicle"] += 1
                    self.counts["bytes_to_vehicle"] += len(buf)
                except OSError:
                    pass
