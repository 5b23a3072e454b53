"""The vehicle's MAVLink links: UDP sockets, one MAVLink encoder each, and link faults.

Like PX4 SITL the vehicle sends to the API port (MAVSDK listens with
``udpin://0.0.0.0:14540``) and to the ground-station port, and answers each peer at the
address it last heard it from. Faults act here: packet loss each way, added latency of
what is sent, and link drops (the links go silent). Loss is drawn from the link's own
random stream, so a lossy link never changes what the vehicle's simulation draws.
"""

from __future__ import annotations

import math
import random
import select
import socket
import time
from collections import deque
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as M

from sitl import signing


@dataclass
class Faults:
    """Faults to inject. Times are simulated seconds since the vehicle started."""

    packet_loss: float = 0.0          # fraction of datagrams lost, each way
    latency_s: float = 0.0            # added one-way delay of sent datagrams (wall clock)
    link_drop_at_s: float | None = None   # the links go silent from then on
    link_drop_for_s: float = math.inf
    gps_glitch_at_s: float | None = None  # reported GPS jumps by gps_glitch_m
    gps_glitch_m: float = 25.0
    gps_glitch_for_s: float = 5.0
    battery_start_percent: float = 100.0  # low battery: start low, return at 15 %
    gps_fix_type: int = 3             # GPS_RAW_INT.fix_type (3: 3D; 1: no fix)
    gps_satellites: int = 14
    reject_mission_upload: bool = False
    # the first COMMAND_ACK of each of these MAV_CMDs is lost (a lossy link's worst case:
    # the command ran, the ground station did not hear it)
    lose_first_ack_of: tuple[int, ...] = ()
    # A pilot on the transmitter: from this photo on, the mode switch goes to each of
    # pilot_modes in turn (ArduCopter names: LOITER, LAND, RTL, AUTO; PX4 gets Position,
    # Land, Return, Mission), pilot_mode_hold_s apart, as an RC switch does: no STATUSTEXT.
    pilot_takeover_at_photo: int | None = None
    pilot_modes: tuple[str, ...] = ("LOITER", "LAND")
    pilot_mode_hold_s: float = 5.0

    def link_down(self, t_s: float) -> bool:
        """Whether the links are silent at simulated time ``t_s``."""
        return (self.link_drop_at_s is not None
                and self.link_drop_at_s <= t_s < self.link_drop_at_s + self.link_drop_for_s)


class _Sink:
    """A file-like for pymavlink's encoder; datagrams are sent by :class:`Links`."""

    def write(self, data):  # pragma: no cover - never used for output
        return len(data)


@dataclass
class Link:
    """One UDP link: its socket, the peer it answers, and its MAVLink encoder."""

    sock: socket.socket
    peer: tuple[str, int]
    mav: M.MAVLink
    heard: bool = False
    upload: object = None       # the mission upload in progress on this link (protocol)
    extra: dict = field(default_factory=dict)


class Links:
    """Every link of the vehicle, with the faults between it and its peers."""

    def __init__(self, host: str, ports: tuple[int, ...], sysid: int, config, seed: int):
        self._cfg = config  # read its faults at each use: callers may replace them
        self.sysid = sysid
        self.rng = random.Random(f"link:{seed}")
        self.stats = {"sent": 0, "received": 0, "rejected_unsigned": 0}
        self._outq: deque = deque()
        self._encoders: dict[tuple[int, int], M.MAVLink] = {}
        self.items: list[Link] = []
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            s.setblocking(False)
            mav = M.MAVLink(_Sink(), srcSystem=sysid, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
            mav.robust_parsing = True
            self._sign(mav, len(self.items))
            self.items.append(Link(s, (host, port), mav))

    def _sign(self, mav: M.MAVLink, link_id: int) -> None:
        """With SimConfig.signing_key: sign what ``mav`` sends, drop what is not signed."""
        key = getattr(self._cfg, "signing_key", None)
        if key is not None:
            signing.sign(mav, key, link_id)

    @property
    def faults(self) -> Faults:
        return self._cfg.faults

    def close(self) -> None:
        for link in self.items:
            link.sock.close()

    def _lost(self, t_s: float) -> bool:
        return self.faults.link_down(t_s) or (
            self.faults.packet_loss > 0 and self.rng.random() < self.faults.packet_loss)

    def receive(self, t_s: float):
        """Yield (link, message) for every datagram that arrived and was not lost."""
        ready, _, _ = select.select([lk.sock for lk in self.items], [], [], 0)
        for link in self.items:
            if link.sock not in ready:
                continue
            while True:
                try:
                    data, addr = link.sock.recvfrom(65536)
                except (BlockingIOError, OSError):
                    break
                if self._lost(t_s):
                    continue
                try:
                    msgs = [m for m in link.mav.parse_buffer(data) or []
                            if m.get_type() != "BAD_DATA"]
                except M.MAVError:
                    continue
                self.stats["rejected_unsigned"] = sum(signing.rejected(lk.mav)
                                                      for lk in self.items)
                if not msgs and link.mav.signing.secret_key is not None:
                    continue  # nothing signed in it: the sender is not our peer
                link.peer, link.heard = addr, True
                for msg in msgs:
                    self.stats["received"] += 1
                    yield link, msg

    def _encoder(self, link: Link, compid: int) -> M.MAVLink:
        """The encoder of one component on one link (each has its own sequence)."""
        if compid == M.MAV_COMP_ID_AUTOPILOT1:
            return link.mav
        key = (id(link), compid)
        if key not in self._encoders:
            self._encoders[key] = M.MAVLink(_Sink(), srcSystem=self.sysid, srcComponent=compid)
            self._sign(self._encoders[key], self.items.index(link))
        return self._encoders[key]

    def send(self, link: Link | None, msg, compid: int = M.MAV_COMP_ID_AUTOPILOT1) -> None:
        """Queue ``msg`` for one link (``None``: every link), from component ``compid``."""
        due = time.monotonic() + self.faults.latency_s
        for lk in (self.items if link is None else [link]):
            enc = self._encoder(lk, compid)
            self._outq.append((due, lk, msg.pack(enc)))
            enc.seq = (enc.seq + 1) % 256  # (pack alone does not count: MAVLink.send does)

    def flush(self, t_s: float) -> None:
        """Send what is due (latency), dropping what the faults lose."""
        now = time.monotonic()
        while self._outq and self._outq[0][0] <= now:
            _, link, buf = self._outq.popleft()
            if self._lost(t_s):
                continue
            try:
                link.sock.sendto(buf, link.peer)
                self.stats["sent"] += 1
            except OSError:
                pass  # nobody listening yet
