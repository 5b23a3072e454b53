"""MAVLink 2 signing (--signing-key-file): a ground station without the key (or with
another) can neither arm the built-in vehicle nor upload to it, and fly-plan, with the
key, flies the demo on both autopilot paths (ArduPilot over pymavlink; PX4 through
MAVSDK and the signing relay)."""

from __future__ import annotations

import hashlib
import json
import time

import pytest
from pymavlink import mavutil

from flyplan.actions.fly import free_udp_port
from mission.flight.signing import (SigningKeyError, mismatch_hint, passphrase_to_key,
                                    read_signing_key, sign_link)
from sitl import SimConfig, SimVehicle
from tests.helpers import fly_plan, small_demo

PASSPHRASE = "survey at dawn"
KEY = passphrase_to_key(PASSPHRASE)


def test_a_passphrase_gives_the_key_qgc_and_mavproxy_derive(tmp_path):
    """SHA-256 of the passphrase, as MAVProxy's ``signing setup`` (and QGC) compute it."""
    f = tmp_path / "key"
    f.write_text(PASSPHRASE + "\n")
    assert read_signing_key(f) == hashlib.sha256(PASSPHRASE.encode()).digest()
    try:
        from MAVProxy.modules.mavproxy_signing import SigningModule
    except ImportError:
        pass
    else:
        assert read_signing_key(f) == SigningModule.passphrase_to_key(None, PASSPHRASE)
    f.write_text("hex:" + KEY.hex().upper() + "\r\n")
    assert read_signing_key(f) == KEY


@pytest.mark.parametrize("content, says", [
    (None, "cannot read"), (b"", "0 non-empty lines"), (b"a\nb\n", "2 non-empty lines"),
    (b"hex:00ff\n", "64 hex digits"), (b"hex:" + b"0" * 64, "all-zero"),
    (b"\xff\xfe\n", "not UTF-8")])
def test_a_bad_key_file_is_refused(tmp_path, content, says):
    f = tmp_path / "key"
    if content is not None:
        f.write_bytes(content)
    with pytest.raises(SigningKeyError, match=says):
        read_signing_key(f)


def test_a_bad_key_file_is_one_line_exit_2_and_nothing_is_written(tmp_path):
    f = tmp_path / "key"
    f.write_text("hex:1234\n")
    out = tmp_path / "out"
    r = fly_plan(small_demo(tmp_path), "--out", out, "--signing-key-file", f)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--signing-key-file" in lines[0] and "64 hex" in lines[0]
    assert not out.exists()


def _ground(port: int, key: bytes | None, sysid: int):
    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=sysid,
                                   source_component=190, dialect="ardupilotmega")
    sign_link(c, key)
    return c


def _try_to_take_over(c, seconds: float = 1.0) -> list[str]:
    """Heartbeat, ARM and a mission upload's MISSION_COUNT; what the vehicle answered."""
    answers, t0 = [], time.monotonic()
    while time.monotonic() - t0 < seconds:
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
        c.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm
        c.mav.mission_count_send(1, 1, 3, 0)
        end = time.monotonic() + 0.3
        while time.monotonic() < end:
            m = c.recv_match(type=["COMMAND_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT"],
                             blocking=True, timeout=0.1)
            if m is not None:
                answers.append(m.get_type())
    return answers


def _intrude(vehicle_addr) -> None:
    """An unsigned ARM from another port, straight to the vehicle's socket (unsigned, a
    datagram moves the vehicle's replies to its sender)."""
    import socket
    from pymavlink.dialects.v20 import ardupilotmega as M
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        buf = M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(
            M.MAVLink(None, srcSystem=204, srcComponent=190))
        for _ in range(3):
            s.sendto(buf, vehicle_addr)
            time.sleep(0.1)
    finally:
        s.close()


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_without_the_key_a_ground_station_can_neither_arm_nor_upload(autopilot):
    api, gcs = free_udp_port(), free_udp_port()
    v = SimVehicle(SimConfig(autopilot=autopilot, api_port=api, gcs_port=gcs, speedup=10,
                             signing_key=KEY)).start()
    try:
        for key, sysid in ((None, 201), (passphrase_to_key("a guess"), 202)):
            before = v.stats["rejected_unsigned"]
            c = _ground(gcs, key, sysid)
            try:
                assert _try_to_take_over(c) == []
            finally:
                c.close()
            assert not v.armed and v.missions[0] == []
            assert v.stats["rejected_unsigned"] >= before + 6  # heard, and dropped
        _intrude(v.links.items[1].sock.getsockname())
        assert v.links.items[1].peer == ("127.0.0.1", gcs)  # its replies stayed with us
        refused = v.stats["rejected_unsigned"]
        assert refused >= 10 and v.stats["received"] == 0
        radio = _ground(gcs, None, 51)  # a SiK radio's own report: accepted unsigned
        try:
            radio.recv_match(type="HEARTBEAT", blocking=True, timeout=3)  # learn the peer
            radio.mav.radio_status_send(200, 190, 50, 100, 80, 0, 0)
            time.sleep(0.5)
        finally:
            radio.close()
        assert v.stats["received"] == 1 and v.stats["rejected_unsigned"] == refused
        ours = _ground(gcs, KEY, 203)  # the same exchange, signed: answered (and armed)
        try:
            answers = _try_to_take_over(ours)
        finally:
            ours.close()
        assert "COMMAND_ACK" in answers
        assert {"MISSION_REQUEST", "MISSION_REQUEST_INT"} & set(answers)
        assert v.stats["rejected_unsigned"] == refused
    finally:
        v.stop()


@pytest.mark.parametrize("autopilot", ["px4"])  # ArduPilot: tests/test_links.py (serial)
def test_with_the_key_fly_plan_flies(tmp_path, autopilot):
    """fly-plan's own flight step (links from --signing-key-file, as the main job makes
    them) on the built-in vehicle, a short mission: PX4 through MAVSDK and the signing
    relay, the recorder on the ground-station port signed itself (ArduPilot: the
    recorder's signed pymavlink link). Every photo, nothing of ours rejected, every
    message of the vehicle's signed and checked. (The demo flies signed over a serial line
    in tests/test_links.py, ArduPilot in the default run, PX4 under -m soak.)"""
    from flyplan.actions.fly import FlightHooks, FlightOptions, _fly, _link
    from mission.flight.record import FlightRecord
    from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, small_mission
    m, _, frame = small_mission(autopilot, 4)
    # 10x: the built-in PX4 asks again for a mission item 250 ms of simulated time after
    # asking (as PX4 does); at 40x that is 6 ms, less than a busy machine may take to
    # relay an item, and MAVSDK gives up on the repeats ("retries exceeded").
    opts = FlightOptions(speedup=10.0, download_log=False)
    home = {"lat_deg": HOME_LAT, "lon_deg": HOME_LON, "alt_amsl_m": HOME_ALT}
    link = _link(home, autopilot, opts, 20.0, tmp_path, KEY)
    assert (link.relay is not None) == (autopilot == "px4")
    record = FlightRecord(tmp_path, frame, HOME_ALT)
    try:
        status, aborted = _fly(m, link, record, lambda s: None, FlightHooks(), "signed",
                               False, opts, tmp_path)
    finally:
        record.close()
    v = link.vehicle
    assert aborted is None and status.photos == m.n_photos == len(v.captures) == 4
    assert v.stats["rejected_unsigned"] == 0 and v.stats["received"] > 0
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    signing = {e["text"].split(":")[0]: e["text"] for e in events if e["kind"] == "signing"}
    assert set(signing) == ({"record link", "relay"} if autopilot == "px4" else {"record link"})
    assert all("'bad': 0" in t and "'rejected': 0" in t and "'good': 0" not in t
               for t in signing.values())


def test_a_vehicle_with_another_key_is_named_as_the_reason():
    """A flight that hears no vehicle because every message failed the signature says so;
    with the vehicle's key there is nothing to say."""
    theirs = passphrase_to_key("the vehicle's key")
    api, gcs = free_udp_port(), free_udp_port()
    v = SimVehicle(SimConfig(api_port=api, gcs_port=gcs, speedup=5, signing_key=theirs)).start()
    try:
        for key, heard in ((KEY, False), (theirs, True)):
            c = _ground(gcs, key, 205)
            try:
                hb = c.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5)
                time.sleep(0.3)
                hint = mismatch_hint([c])
            finally:
                c.close()
            assert (hb is not None) == heard
            if heard:
                assert hint is None
            else:
                assert "signed with another key" in hint and "--signing-key-file" in hint
    finally:
        v.stop()
