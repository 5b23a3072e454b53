"""A telemetry radio on a pseudo-terminal: the ground's serial port, the vehicle's UDP
or TCP MAVLink port, and a serial line's speed between them.

A SiK radio pair gives the ground station a serial port (``/dev/ttyUSB0`` at 57600 baud)
and the autopilot another. :class:`SerialRadio` stands in for the pair in tests: the
ground end is the slave side of a pty (``radio.device``, what fly-plan opens as
``serial://DEV:57600``); the air end is the vehicle's own link (UDP to the built-in
vehicle's port, or TCP to ArduCopter SITL's SERIAL1 on 5762). Bytes pass each way at the
line's rate (8N1: ``baud / 10`` bytes a second) through a buffer of a SiK radio's size
(its serial buffers; SiK drops what overflows them), and are counted, so a test can say
how many bytes per second the stream needed and whether any were lost.

``time_scale``: a SITL that runs N times faster than the wall clock (ArduCopter's
``--speedup N``) sends N times more bytes per wall second, since its stream rates are in
its own time; the radio then carries ``N * baud / 10`` bytes per wall second, i.e. the
line's speed in the vehicle's time, and reports rates in bytes per vehicle second too.

``python -m sitl.radio --udp PORT | --tcp HOST:PORT [--baud B] -- CMD ...`` runs CMD with
``{serial}`` replaced by ``serial://DEV:BAUD`` and prints the measured rates after it.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
import tty
from collections import deque

BUFFER_BYTES = 2048   # a SiK radio's serial buffers hold about this much each way
TICK_S = 0.005


class _Pipe:
    """One direction: bytes in, paced out at ``rate_B_s``, overflow dropped."""

    def __init__(self, rate_B_s: float, buffer_bytes: int):
        self.rate, self.cap = rate_B_s, buffer_bytes
        self.q: deque[bytes] = deque()
        self.queued = self.passed = self.dropped = self.peak = self.unread = 0
        self.lock = threading.Lock()
        self.credit = 0.0
        self.t_last = time.monotonic()

    def put(self, data: bytes) -> None:
        with self.lock:
            if self.queued + len(data) > self.cap:
                self.dropped += len(data)  # the radio's buffer is full: lost
                return
            self.q.append(data)
            self.queued += len(data)
            self.peak = max(self.peak, self.queued)

    def take(self) -> bytes:
        """What the line can carry since the last call."""
        now = time.monotonic()
        with self.lock:
            self.credit = min(self.credit + (now - self.t_last) * self.rate, self.rate * 0.05)
            self.t_last = now
            out = bytearray()
            while self.q and self.credit >= 1:
                head = self.q[0]
                n = min(len(head), int(self.credit))
                out += head[:n]
                self.credit -= n
                if n == len(head):
                    self.q.popleft()
                else:
                    self.q[0] = head[n:]
            self.queued -= len(out)
            self.passed += len(out)
            return bytes(out)


class SerialRadio:
    """A radio link between a pty (the ground's serial port) and the vehicle's port.

    ``udp_port``: the built-in vehicle sends to 127.0.0.1:udp_port (its api or gcs port)
    and the radio answers from there; ``tcp``: (host, port) of a vehicle serving MAVLink
    on TCP (ArduCopter SITL: 5760 + 2 for SERIAL1).
    """

    def __init__(self, udp_port: int | None = None, tcp: tuple[str, int] | None = None,
                 baud: int = 57600, buffer_bytes: int = BUFFER_BYTES,
                 time_scale: float = 1.0):
        if (udp_port is None) == (tcp is None):
            raise ValueError("SerialRadio: give udp_port or tcp")
        self.baud, self.time_scale = baud, time_scale
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line discipline, before anyone opens it
        os.set_blocking(self.master, False)  # a full pty loses bytes, as a radio does
        self.device = os.ttyname(self._slave)
        rate = baud / 10.0 * time_scale
        self.down, self.up = _Pipe(rate, buffer_bytes), _Pipe(rate, buffer_bytes)
        self._udp_peer = None
        if udp_port is not None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", udp_port))
            self._tcp = False
        else:
            self.sock = socket.create_connection(tcp, timeout=10)
            self._tcp = True
        self.sock.setblocking(False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="sitl-radio", daemon=True)
        self.t0 = None

    @property
    def url(self) -> str:
        """The ground end as a fly-plan / MAVSDK URL."""
        return f"serial://{self.device}:{self.baud}"

    def start(self) -> "SerialRadio":
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        for fd in (self.master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
        self.sock.close()

    def stats(self) -> dict:
        """Bytes each way, per second of the radio's life, lost and peak buffer use."""
        wall = max(time.monotonic() - (self.t0 or time.monotonic()), 1e-9)
        vehicle_s = wall * self.time_scale
        return {"baud": self.baud, "line_B_s": self.baud / 10.0, "seconds": round(wall, 2),
                "time_scale": self.time_scale,
                "down_B_s": round(self.down.passed / vehicle_s, 1),
                "up_B_s": round(self.up.passed / vehicle_s, 1),
                "down_bytes": self.down.passed, "up_bytes": self.up.passed,
                "down_dropped": self.down.dropped, "up_dropped": self.up.dropped,
                "down_unread": self.down.unread,
                "down_peak_buffer": self.down.peak, "up_peak_buffer": self.up.peak}

    def _from_vehicle(self) -> None:
        try:
            while True:
                if self._tcp:
                    data = self.sock.recv(65536)
                    if not data:
                        self._stop.set()  # the vehicle closed the link
                        return
                else:
                    data, self._udp_peer = self.sock.recvfrom(65536)
                self.down.put(data)
        except (BlockingIOError, InterruptedError):
            pass

    def _to_vehicle(self, data: bytes) -> None:
        try:
            if self._tcp:
                self.sock.sendall(data)
            elif self._udp_peer is not None:
                self.sock.sendto(data, self._udp_peer)
        except (BlockingIOError, OSError):
            pass

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock, self.master], [], [], TICK_S)
            if self.sock in ready:
                try:
                    self._from_vehicle()
                except OSError:
                    return
            if self.master in ready:
                try:
                    self.up.put(os.read(self.master, 4096))
                except OSError:
                    pass  # nobody has the ground end open (or nothing to read)
            out = self.down.take()
            if out:
                try:
                    os.write(self.master, out)
                except OSError:  # the ground end is not reading (not open yet): lost
                    self.down.unread += len(out)
            out = self.up.take()
            if out:
                self._to_vehicle(out)


def _main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sitl.radio")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--udp", type=int, metavar="PORT")
    g.add_argument("--tcp", metavar="HOST:PORT")
    ap.add_argument("--baud", type=int, default=57600)
    ap.add_argument("--time-scale", type=float, default=1.0,
                    help="the vehicle's speed-up: the line runs this much faster")
    ap.add_argument("--stats", metavar="FILE", help="write the measured rates here (JSON)")
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
    tcp = None
    if a.tcp:
        host, _, port = a.tcp.rpartition(":")
        tcp = (host, int(port))
    radio = SerialRadio(a.udp, tcp, a.baud, time_scale=a.time_scale).start()
    try:
        rc = subprocess.call([c.replace("{serial}", radio.url) for c in cmd])
    finally:
        radio.stop()
    text = json.dumps(radio.stats())
    if a.stats:
        with open(a.stats, "w") as f:
            f.write(text + "\n")
    print(f"sitl.radio: {text}", file=sys.stderr)
    return rc


if __name__ == "__main__":
    sys.exit(_main())
