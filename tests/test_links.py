"""Serial links: fly-plan over a pseudo-terminal at 57600 baud (a SiK radio's line),
bridged by :class:`sitl.radio.SerialRadio` to the built-in vehicle and to REAL ArduCopter
SITL, with MAVLink 2 signing on; the stream fits the line (nothing dropped). The radio
measures the bytes each way (printed with -s); fly-plan's own count is in the flight's
events ("link")."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest
import yaml

from flyplan.actions.fly import free_udp_port
from mission.flight.signing import passphrase_to_key
from mission.flight.streams import FLOOR_HZ, RADIO_SHARE, fit_rates, stream_bytes_s
from sitl.radio import SerialRadio
from tests.helpers import start_vehicle

PASSPHRASE = "radio check"
LINE_B_S = 5760.0  # 57600 baud, 8N1


def _events(out):
    return [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]


def test_requested_streams_fit_a_sik_radio():
    budget = RADIO_SHARE * LINE_B_S
    assert fit_rates(budget, False) == fit_rates(None, False)  # unsigned: the full rates fit
    signed = fit_rates(budget, True)  # 13 bytes more per message: the costliest is halved
    assert stream_bytes_s(signed, True) <= budget < stream_bytes_s(fit_rates(None, True), True)
    assert signed[33] == 10 and signed[285] == 5
    slow = fit_rates(RADIO_SHARE * 960, True)  # 9600 baud: every stream at its floor
    assert slow == FLOOR_HZ


def test_a_pty_at_57600_baud_passes_bytes_at_the_line_speed():
    """The radio is what a test relies on: it paces, and it loses what overflows."""
    import socket
    port = free_udp_port()
    radio = SerialRadio(udp_port=port, buffer_bytes=4096).start()
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        fd = os.open(radio.device, os.O_RDWR | os.O_NOCTTY)
        peer.sendto(b"x" * 3000, ("127.0.0.1", port))
        t0, got = time.monotonic(), 0
        while got < 3000 and time.monotonic() - t0 < 3:
            got += len(os.read(fd, 4096))
        took = time.monotonic() - t0
        assert got == 3000 and 0.4 < took < 0.9  # 3000 bytes at 5760 B/s: 0.52 s
        peer.sendto(b"y" * 3000, ("127.0.0.1", port))
        peer.sendto(b"z" * 3000, ("127.0.0.1", port))  # beyond the 4096-byte buffer
        time.sleep(0.8)
        assert radio.stats()["down_dropped"] == 3000
        os.close(fd)
    finally:
        peer.close()
        radio.stop()


def test_serial_flight_of_a_short_mission_signed(tmp_path):
    """The main job's flight step (links as --connect serial://DEV:57600 and
    --signing-key-file make them), ArduPilot path over the pty, signed both ways, a short
    mission (the demo: the next test, -m soak): every photo, nothing of ours rejected,
    streams requested to fit the line, nothing lost on it."""
    from flyplan.actions.fly import FlightHooks, FlightOptions, _fly, _link
    from mission.flight.record import FlightRecord
    from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, small_mission
    m, _, frame = small_mission("ardupilot", 4)
    api = free_udp_port()
    radio = SerialRadio(udp_port=api).start()
    v = start_vehicle(autopilot="ardupilot", speedup=20.0, api_port=api,
                      signing_key=passphrase_to_key(PASSPHRASE))
    opts = FlightOptions(connect=radio.url, download_log=False)
    home = {"lat_deg": HOME_LAT, "lon_deg": HOME_LON, "alt_amsl_m": HOME_ALT}
    record = FlightRecord(tmp_path, frame, HOME_ALT)
    try:
        link = _link(home, "ardupilot", opts, 20.0, tmp_path, passphrase_to_key(PASSPHRASE))
        status, aborted = _fly(m, link, record, lambda s: None, FlightHooks(), "serial",
                               False, opts, tmp_path)
    finally:
        record.close()
        v.stop()
        radio.stop()
    st = radio.stats()
    print(f"built-in vehicle over the pty, short mission: {st}")
    assert aborted is None and status.photos == len(v.captures) == m.n_photos == 4
    assert v.stats["rejected_unsigned"] == 0 and v.stats["received"] > 0
    assert st["down_dropped"] == st["up_dropped"] == 0
    assert 0 < st["down_B_s"] < 0.75 * LINE_B_S and st["up_B_s"] < 0.25 * LINE_B_S
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    link_events = [e for e in events if e["kind"] == "link"]
    assert link_events and "serial at 57600 baud" in link_events[0]["text"]
    carried = link_events[-1]  # what fly-plan itself counted on the line
    assert carried["text"].startswith("record link:")
    # (the radio runs on a moment after fly-plan has closed the port)
    assert 0.9 * st["down_bytes"] <= carried["bytes_received"] <= st["down_bytes"]
    assert 0.9 * st["up_bytes"] <= carried["bytes_sent"] <= st["up_bytes"]
    signing = [e["text"] for e in events if e["kind"] == "signing"]
    assert signing and "'rejected': 0" in signing[0] and "'good': 0" not in signing[0]


@pytest.mark.soak  # about 30 s (the demo planned, then flown over the pty)
def test_serial_flight_to_the_builtin_vehicle_signed(tmp_path, planned_demo):
    """ArduPilot path (pymavlink) over the pty, signed both ways: every photo; the
    vehicle rejected nothing of ours; the stream fitted the line with nothing lost."""
    from flyplan.actions.fly import run_flight
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    site, plan = planned_demo  # planned before: the radio measures the flight only
    lon, lat = yaml.safe_load(site.read_text())["roi"]["polygon_lonlat_deg"][0]
    out = tmp_path / "out"
    shutil.copytree(plan, out)
    api = free_udp_port()
    radio = SerialRadio(udp_port=api).start()
    v = start_vehicle(autopilot="ardupilot", home_lat_deg=lat, home_lon_deg=lon,
                      home_alt_amsl_m=1460.0, speedup=30.0, api_port=api,
                      signing_key=passphrase_to_key(PASSPHRASE))
    try:
        result = run_flight(str(site), str(out), connect=radio.url, rerun_mode="off",
                            autopilot="ardupilot", download_log=False,
                            signing_key_file=str(key_file))
    finally:
        v.stop()
        radio.stop()
    st = radio.stats()
    print(f"built-in vehicle over the pty: {st}")
    assert result["photos_taken"] == result["photos_planned"] == len(v.captures) > 0
    assert v.stats["rejected_unsigned"] == 0 and v.stats["received"] > 0
    assert st["down_dropped"] == st["up_dropped"] == 0
    assert 0 < st["down_B_s"] < 0.75 * LINE_B_S and st["up_B_s"] < 0.25 * LINE_B_S
    link = [e for e in _events(out) if e["kind"] == "link"]
    assert link and "serial at 57600 baud" in link[0]["text"]
    signing = [e["text"] for e in _events(out) if e["kind"] == "signing"]
    assert signing and "'rejected': 0" in signing[0] and "'good': 0" not in signing[0]


@pytest.mark.soak  # about 40 s: the PX4 personality must run at 5x over a 57600 line
def test_serial_flight_through_mavsdk_to_the_builtin_vehicle(tmp_path, planned_demo):
    """PX4 path over the pty, signed: MAVSDK through the signing relay, which holds the
    serial line (the recorder is fed by the relay). At 30x the built-in PX4's
    mission protocol (250 ms retries in simulated time, as PX4's) asks again every 8 ms,
    faster than the line carries an item: MAVSDK gives up ("retries exceeded"), as it
    would with a real PX4 SITL run that fast; 5x is a realistic radio."""
    from flyplan.actions.fly import run_flight
    site, plan = planned_demo
    lon, lat = yaml.safe_load(site.read_text())["roi"]["polygon_lonlat_deg"][0]
    out = tmp_path / "out"
    shutil.copytree(plan, out)
    api = free_udp_port()
    radio = SerialRadio(udp_port=api).start()
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    v = start_vehicle(autopilot="px4", home_lat_deg=lat, home_lon_deg=lon,
                      home_alt_amsl_m=1460.0, speedup=5.0, api_port=api,
                      signing_key=passphrase_to_key(PASSPHRASE))
    try:  # signed: MAVSDK -> signing relay -> the serial line
        result = run_flight(str(site), str(out), connect=radio.url, rerun_mode="off",
                            autopilot="px4", download_log=False,
                            signing_key_file=str(key_file))
    finally:
        v.stop()
        radio.stop()
    st = radio.stats()
    print(f"built-in PX4 over the pty through MAVSDK: {st}")
    assert result["photos_taken"] == result["photos_planned"] == len(v.captures) > 0
    assert st["down_dropped"] == st["up_dropped"] == 0
    assert v.stats["rejected_unsigned"] == 0 and v.stats["received"] > 0


# --- real ArduCopter SITL over the pty ------------------------------------------------
AP_SPEEDUP = 5


@pytest.fixture(scope="module")
def ardupilot_serial_flight(tmp_path_factory):
    """Real ArduCopter SITL in its own namespace: its key set with SETUP_SIGNING on
    SERIAL0 (5760, USB: ArduPilot takes it unsigned there), an unsigned ground station
    on SERIAL2 (5763) trying to arm and upload, then fly-plan over a pty at 57600 baud
    (in the vehicle's time) bridged to SERIAL1 (5762), signed."""
    from tests.test_real_autopilots import _need, _plan
    from sitl.launchers import isolated_argv
    from tests.conftest import REPO
    _need("ardupilot")
    tmp = tmp_path_factory.mktemp("ap_serial")
    site, out = _plan(tmp, vehicle={"autopilot": "ardupilot", "battery_minutes": 20})
    key_file = tmp / "key"
    key_file.write_text(PASSPHRASE + "\n")
    py = sys.executable
    script = (f"{py} -m sitl.signing setup tcp:127.0.0.1:5760 "
              f"{passphrase_to_key(PASSPHRASE).hex()} && "
              f"{{ {py} -m sitl.signing probe tcp:127.0.0.1:5763 --out {tmp}/probe.json; "
              f"{py} -m sitl.radio --tcp 127.0.0.1:5762 --time-scale {AP_SPEEDUP} "
              f"--stats {tmp}/radio.json -- {py} -m flyplan fly {site} --out {out} "
              f"--connect {{serial}} --signing-key-file {key_file} --rerun off --json "
              f"> {tmp}/fly.json; }}")
    inner = [py, "-m", "sitl.launchers", "--autopilot", "ardupilot", "--work",
             str(tmp / "ardupilot"), "--speedup", str(AP_SPEEDUP), "--", "sh", "-c", script]
    t0 = time.monotonic()
    r = subprocess.run(isolated_argv(inner, [tmp, REPO]), capture_output=True, text=True,
                       cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=600)
    return r, tmp, out, time.monotonic() - t0


@pytest.mark.soak  # about 80 s of real ArduCopter: not in the default run (-m soak)
def test_serial_flight_to_real_ardupilot_signed(ardupilot_serial_flight):
    r, tmp, out, wall = ardupilot_serial_flight
    assert r.returncode == 0, r.stderr[-3000:]
    result = json.loads((tmp / "fly.json").read_text())
    st = json.loads((tmp / "radio.json").read_text())
    print(f"real ArduCopter over the pty ({wall:.0f} s): {st}")
    assert result["photos_planned"] > 0
    assert result["photos_taken"] == result["photos_planned"]
    assert st["down_dropped"] == 0 and st["up_dropped"] == 0
    assert 0 < st["down_B_s"] < 0.75 * LINE_B_S
    events = _events(out)
    assert any(e["kind"] == "link" and "57600" in e["text"] for e in events)
    assert any(e["kind"] == "log" and "not downloaded over the serial link" in e["text"]
               for e in events)
    signing = [e["text"] for e in events if e["kind"] == "signing"]
    assert signing and "'good': 0" not in signing[0] and "'bad': 0" in signing[0]


@pytest.mark.soak
def test_real_ardupilot_ignores_an_unsigned_ground_station(ardupilot_serial_flight):
    r, tmp, _, _ = ardupilot_serial_flight
    assert (tmp / "probe.json").exists(), r.stderr[-3000:]
    probe = json.loads((tmp / "probe.json").read_text())
    assert probe == {"heartbeat_signed": True, "answers": []}  # it hears, but is not heard
