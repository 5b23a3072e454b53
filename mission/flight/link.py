"""The flight's MAVLink plumbing: --connect URLs, and commands, parameters, the mission
upload handshake and the log download over the recorder's pymavlink link."""

from __future__ import annotations

import struct
import time
from pathlib import Path

from mission.flight.errors import MAV_RESULTS, FlightError
from mission.flight.record import LinkRecorder
from mission.flight.upload import upload_mission

# --- connection URLs ------------------------------------------------------------------
def parse_connect_url(url: str) -> tuple[str, str, int]:
    """(scheme, host or device, port or baud) of a MAVSDK URL; one-line error otherwise.

    ``udpin://HOST:PORT``, ``udpout://HOST:PORT``, ``tcpout://HOST:PORT``,
    ``tcpin://HOST:PORT`` and ``serial://DEV:BAUD`` (MAVSDK's syntax).
    """
    scheme, sep, rest = url.partition("://")
    allowed = "udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT or serial://DEV:BAUD"
    if not sep or scheme not in ("udpin", "udpout", "tcpout", "tcpin", "serial"):
        raise FlightError(f"--connect {url!r}: use {allowed}")
    where, _, num = rest.rpartition(":")
    if not where or not num.isdigit():
        what = "DEV:BAUD" if scheme == "serial" else "HOST:PORT"
        raise FlightError(f"--connect {url!r}: {scheme}:// needs {what} (e.g. "
                          f"{'serial:///dev/ttyACM0:57600' if scheme == 'serial' else scheme + '://127.0.0.1:14540'})")
    n = int(num)
    if scheme != "serial" and not 0 < n < 65536:
        raise FlightError(f"--connect {url!r}: port {n} is not in 1..65535")
    return scheme, where, n


def pymavlink_url(url: str) -> tuple[str, int]:
    """(pymavlink device string, baud) for a MAVSDK URL."""
    scheme, where, n = parse_connect_url(url)
    if scheme == "serial":
        return where, n
    return {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp",
            "tcpin": "tcpin"}[scheme] + f":{where}:{n}", 57600


class _Link:
    """Commands, parameters, mission upload and log download over the recorder's pymavlink
    link (for PX4 through MAVSDK's forwarding, which passes them on to the vehicle)."""

    def __init__(self, rec: LinkRecorder, lt: float):
        from pymavlink import mavutil
        self.M = mavutil.mavlink
        self.rec, self.lt = rec, lt
        self.mav = rec.conn.mav

    @property
    def target(self) -> tuple[int, int]:
        return self.rec.state.sysid or 1, 1

    def command(self, cmd: int, params, what: str, timeout_s: float = 5.0,
                tries: int = 3, took_effect=None) -> None:
        """COMMAND_LONG until its COMMAND_ACK; a refusal is one line with the vehicle's words.

        ``took_effect(state) -> bool``, for a command the vehicle will not run twice (a
        take-off: ArduCopter refuses one in the air): when an answer was lost and the
        vehicle is seen doing it, it ran; a retry is not sent, or its refusal is not one."""
        p = list(params) + [0.0] * (7 - len(params))
        unanswered = False
        for _ in range(tries):
            if unanswered and took_effect is not None and took_effect(self.rec.state):
                return
            self.rec.flush("COMMAND_ACK")
            self.mav.command_long_send(*self.target, cmd, 0, *p)
            ack = self.rec.take("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)
            while ack is not None and ack.result == 5:  # IN_PROGRESS: the final one follows
                ack = self.rec.take("COMMAND_ACK", timeout_s, lambda a: a.command == cmd)
            self.rec.check(self.lt, what)
            if ack is None:
                unanswered = True
                continue
            if ack.result != 0 and unanswered and took_effect is not None \
                    and took_effect(self.rec.state):
                return
            if ack.result != 0:
                said = self.rec.state.statustexts[-1:] or [""]
                raise FlightError(f"the vehicle refused {what} "
                                  f"({MAV_RESULTS.get(ack.result, ack.result)})"
                                  + (f": {said[0]}" if said[0] else ""))
            return
        raise FlightError(f"no answer to {what} after {tries} tries")

    def set_mode(self, mode: int, name: str, timeout_s: float = 10.0) -> None:
        self.rec.state.commanded_mode = mode  # fly-plan's own: not a take-over
        self.command(self.M.MAV_CMD_DO_SET_MODE, (1, mode), f"mode {name}")
        self.rec.wait(lambda st: st.custom_mode == mode, timeout_s,
                      f"the vehicle to report mode {name}", self.lt)

    def intervals(self) -> None:
        """Ask for the stream the record needs (runtime only: no parameter is changed),
        on a serial link at rates that fit the line (:mod:`mission.flight.streams`)."""
        from mission.flight.streams import link_rates, serial_baud, stream_bytes_s
        rates = link_rates(self.rec.conn)
        for msg_id, hz in rates.items():
            self.mav.command_long_send(*self.target, self.M.MAV_CMD_SET_MESSAGE_INTERVAL,
                                       0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)
        baud = serial_baud(self.rec.conn)
        if baud is not None:
            need = stream_bytes_s(rates, self.mav.signing.sign_outgoing)
            self.rec.record.event("link", f"serial at {baud} baud: streams of at most "
                                  f"{need:.0f} B/s requested ({baud / 10:.0f} B/s line)",
                                  rates_hz={str(k): v for k, v in rates.items()})

    def param(self, name: str, tries: int = 3, timeout_s: float = 2.0) -> float | None:
        """A parameter's value, or None when the vehicle does not answer."""
        for _ in range(tries):
            self.rec.flush("PARAM_VALUE")
            self.mav.param_request_read_send(*self.target, name.encode(), -1)
            pv = self.rec.take("PARAM_VALUE", timeout_s, lambda p: _param_id(p) == name)
            if pv is not None:
                return _param_number(pv, self.rec.state.autopilot)
        return None

    def set_param(self, name: str, value: float, integer: bool = False) -> None:
        M = self.M
        v, kind = float(value), M.MAV_PARAM_TYPE_REAL32
        if integer:
            kind = M.MAV_PARAM_TYPE_INT32
            if self.rec.state.autopilot == M.MAV_AUTOPILOT_PX4:  # bytewise (PX4)
                v = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        for _ in range(3):
            self.rec.flush("PARAM_VALUE")
            self.mav.param_set_send(*self.target, name.encode(), v, kind)
            pv = self.rec.take("PARAM_VALUE", 2.0, lambda p: _param_id(p) == name)
            self.rec.check(self.lt, f"setting {name}")
            if pv is not None:
                break
        # The vehicle's answer is its value after the set: read back, not assumed.
        got = None if pv is None else _param_number(pv, self.rec.state.autopilot)
        if got is None or abs(got - float(value)) > 1e-3 * max(1.0, abs(float(value))):
            raise FlightError(f"the vehicle did not take {name} = {value:g} (it reads "
                              f"{'nothing' if got is None else f'{got:g}'}): nothing was "
                              f"uploaded")
        self.rec.record.event("params", f"{name} set to {value:g} (read back)")

    def home(self, timeout_s: float = 60.0):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout_s:
            self.mav.command_long_send(*self.target, self.M.MAV_CMD_REQUEST_MESSAGE, 0, 242,
                                       0, 0, 0, 0, 0, 0)
            hp = self.rec.take("HOME_POSITION", 2.0)
            self.rec.check(self.lt, "the home position")
            if hp is not None and (hp.latitude, hp.longitude) != (0, 0):
                return hp
        raise FlightError(f"the vehicle reported no home position within {timeout_s:.0f} s "
                          f"(no GPS fix?): nothing was uploaded")

    def upload(self, items, what: str = "the mission upload") -> int:
        """The mission upload handshake, retried over a lossy link
        (:func:`mission.flight.upload.upload_mission`); returns the transfers it took."""
        return upload_mission(self, items, what)

    def arm(self, timeout_s: float = 90.0) -> None:
        """Arm, retrying while the pre-arm checks (EKF, GPS) are not yet passed."""
        t0 = time.monotonic()
        while True:
            try:
                self.command(self.M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "arming")
                break
            except FlightError as e:
                if "refused" not in str(e) or time.monotonic() - t0 > timeout_s:
                    raise
                time.sleep(1.0)
        self.rec.wait(lambda st: st.armed, 10, "the vehicle to report armed", self.lt)

    def _too_slow_for_log(self, size: int) -> bool:
        """On a serial radio a log of megabytes takes many minutes, and ArduPilot sends it
        as fast as it can (the radio drops most of it): leave it on the vehicle, say so."""
        from mission.flight.streams import serial_baud
        baud = serial_baud(self.rec.conn)
        if baud is None or _log_time_s(size, baud) <= SERIAL_LOG_MAX_S:
            return False
        self.rec.record.event("log", f"log of {size} bytes not downloaded over the serial link "
                              f"(about {_log_time_s(size, baud) / 60:.0f} min at {baud} baud): "
                              f"fetch it over USB or Wi-Fi and re-score it (fly-plan rescore)")
        return True

    def download_log(self, folder: Path, timeout_s: float = 300.0) -> Path | None:
        """The newest DataFlash log (LOG_REQUEST_LIST / LOG_REQUEST_DATA) into ``folder``."""
        self.rec.flush(("LOG_ENTRY", "LOG_DATA"))
        self.mav.log_request_list_send(*self.target, 0, 0xFFFF)
        entries = {}
        while True:
            e = self.rec.take("LOG_ENTRY", 3.0)
            if e is None:
                break
            if e.num_logs == 0:
                break
            entries[e.id] = e
            if len(entries) >= e.num_logs:
                break
        if not entries:
            self.rec.record.event("log", "the vehicle lists no log")
            return None
        entry = entries[max(entries)]
        size = entry.size
        if self._too_slow_for_log(size):
            return None
        data = bytearray(size)
        have = [False] * ((size + 89) // 90)
        got = [0]

        def sink(d):
            if d.id == entry.id and d.count and d.ofs < size and not have[d.ofs // 90]:
                data[d.ofs:d.ofs + d.count] = bytes(d.data[:d.count])
                have[d.ofs // 90] = True
                got[0] += 1
        self.rec.log_sink = sink
        t0 = time.monotonic()
        try:
            self.mav.log_request_data_send(*self.target, entry.id, 0, 0xFFFFFFFF)
            last = (got[0], time.monotonic())
            while got[0] < len(have) and time.monotonic() - t0 < timeout_s:
                time.sleep(0.2)
                self.rec.check(self.lt, "the log download")
                if got[0] != last[0]:
                    last = (got[0], time.monotonic())
                elif time.monotonic() - last[1] > 1.0:  # the stream stopped: ask for a gap
                    gap = have.index(False)
                    end = gap
                    while end < len(have) and not have[end]:
                        end += 1
                    self.mav.log_request_data_send(*self.target, entry.id, gap * 90,
                                                   (end - gap) * 90)
                    last = (got[0], time.monotonic())
        finally:
            self.rec.log_sink = None
        self.mav.log_request_end_send(*self.target)
        if not all(have):
            self.rec.record.event("log", f"log {entry.id}: {sum(have)} of {len(have)} "
                                  f"blocks after {timeout_s:.0f} s; not saved")
            return None
        path = Path(folder) / f"autopilot_{entry.id}.bin"
        path.write_bytes(bytes(data))
        self.rec.record.event("log", f"downloaded log {entry.id} ({size} bytes) to {path.name}")
        return path


SERIAL_LOG_MAX_S = 60.0  # longer than this over a radio: the log is left on the vehicle


def _log_time_s(size_bytes: int, baud: int) -> float:
    """Seconds a log takes over a serial line at ``baud``: half the line (the telemetry
    goes on) and LOG_DATA's 90 bytes of log in 97 + 12 bytes of message."""
    return size_bytes * (109 / 90) / (0.5 * baud / 10.0)


def _param_number(pv, autopilot: int | None) -> float:
    """PARAM_VALUE's number: PX4 sends integers bytewise in the float, ArduPilot as floats."""
    if autopilot == 12 and pv.param_type in (1, 2, 3, 4, 5, 6):
        return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
    return float(pv.param_value)


def _param_id(p) -> str:
    pid = p.param_id
    if isinstance(pid, bytes):
        pid = pid.decode(errors="replace")
    return pid.rstrip("\x00")
