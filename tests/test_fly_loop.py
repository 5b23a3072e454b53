"""The flight loop's pieces over real MAVLink links on 127.0.0.1: URLs, the mission upload
handshake with duplicates and NACKs, the record's camera poses, and interrupts."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import threading
import time

import pytest

from mission.flight.fly import FlightError, _Link, parse_connect_url, pymavlink_url
from mission.flight.record import FlightRecord, LinkRecorder
from flyplan.actions.fly import free_udp_port
from tests.conftest import REPO
from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, small_mission, wait_for
from tests.helpers import small_demo


# --- --connect URLs (issue 14 item 9) ---------------------------------------------------
@pytest.mark.parametrize("url,expect", [
    ("udpin://0.0.0.0:14540", ("udpin:0.0.0.0:14540", 57600)),
    ("udpout://127.0.0.1:14550", ("udpout:127.0.0.1:14550", 57600)),
    ("tcpout://127.0.0.1:5760", ("tcp:127.0.0.1:5760", 57600)),
    ("tcpin://0.0.0.0:5760", ("tcpin:0.0.0.0:5760", 57600)),
    ("serial:///dev/ttyACM0:57600", ("/dev/ttyACM0", 57600)),
    ("serial:///dev/ttyUSB1:921600", ("/dev/ttyUSB1", 921600)),
])
def test_connect_urls_in_mavsdk_syntax(url, expect):
    assert pymavlink_url(url) == expect


@pytest.mark.parametrize("url,says", [
    ("udp://:14540", "use udpin://"), ("tcpout://127.0.0.1", "needs HOST:PORT"),
    ("serial:///dev/ttyACM0", "needs DEV:BAUD"), ("udpin://0.0.0.0:70000", "not in 1..65535"),
    ("127.0.0.1:5760", "use udpin://"),
])
def test_bad_connect_urls_are_one_line(url, says):
    with pytest.raises(FlightError, match=says) as e:
        parse_connect_url(url)
    assert "\n" not in str(e.value)


def test_nothing_on_the_port_ends_in_one_line_within_30_s(tmp_path):
    """A silent vehicle (nothing listens, nothing sends): one line, exit 2, record kept."""
    site = small_demo(tmp_path, vehicle={"autopilot": "ardupilot", "battery_minutes": 20})
    out = tmp_path / "out"
    from mission.site import load_site
    from flyplan.actions.fly import plan_or_reuse
    out.mkdir()
    plan_or_reuse(load_site(site), out)
    for url in (f"tcpout://127.0.0.1:{free_udp_port()}", f"udpin://127.0.0.1:{free_udp_port()}"):
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "flyplan", str(site), "--out", str(out),
                            "--connect", url, "--rerun", "off", "--yes"], capture_output=True,
                           text=True, cwd=REPO, timeout=60)
        assert time.monotonic() - t0 < 30
        err = [x for x in r.stderr.splitlines() if x.startswith("fly-plan: error")]
        assert r.returncode == 2 and len(err) == 1 and "Traceback" not in r.stderr, r.stderr
        assert "127.0.0.1" in err[0] or "no autopilot" in err[0], err[0]
        assert (out / "flight" / "events.jsonl").exists()


# --- a MAVLink peer that behaves as ArduPilot does at --speedup 10 ----------------------
class Peer:
    """An ArduPilot-like mission server on UDP: re-requests item 0 several times in a
    burst and NACKs the extra copies with INVALID_SEQUENCE, as ArduCopter SITL does at
    --speedup 10 (issue 14 item 6); ``final`` is its last MISSION_ACK type."""

    def __init__(self, port: int, dup_requests: int = 5, final: int = 0):
        from pymavlink import mavutil
        self.M = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="ardupilotmega")
        self.dup, self.final = dup_requests, final
        self.items: dict[int, object] = {}
        self.nacks = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        M, c = self.M, self.conn
        n, asked, last_hb = None, 0, 0.0
        while not self._stop.is_set():
            if time.monotonic() - last_hb > 0.2:
                c.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                     0, 0, 0)
                last_hb = time.monotonic()
            m = c.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            if m.get_type() == "MISSION_COUNT":
                n, asked = m.count, 0
                for _ in range(self.dup):  # a burst of requests for item 0
                    c.mav.mission_request_int_send(255, 190, 0, 0)
            elif m.get_type() == "MISSION_ITEM_INT" and n is not None:
                if m.seq in self.items or m.seq != asked:
                    self.nacks += 1
                    c.mav.mission_ack_send(255, 190, M.MAV_MISSION_INVALID_SEQUENCE, 0)
                    continue
                self.items[m.seq] = m
                asked += 1
                if asked == n:
                    c.mav.mission_ack_send(255, 190, self.final, 0)
                else:
                    c.mav.mission_request_int_send(255, 190, asked, 0)

    def stop(self):
        self._stop.set()
        self.thread.join(timeout=2)
        self.conn.close()


def _recorder(tmp_path, port):
    from mission.frames import LocalFrame, utm_crs_wkt
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    rec = LinkRecorder(f"udpin:127.0.0.1:{port}", FlightRecord(tmp_path, frame, HOME_ALT))
    return rec.start()


def test_upload_survives_duplicate_requests_and_their_nacks(tmp_path):
    from mission import encode
    port = free_udp_port()
    rec = _recorder(tmp_path, port)
    peer = Peer(port, dup_requests=5)
    try:
        rec.wait(lambda st: st.sysid == 1, 5, "the peer's heartbeat")
        m, _, _ = small_mission("ardupilot", n=4)
        items = encode.ardupilot_items(m, m.sorties[0])
        _Link(rec, 3.0).upload(items)
        assert sorted(peer.items) == list(range(len(items)))
        assert peer.nacks == 4  # the four extra copies of item 0 were NACKed, not fatal
        for it in items:
            got = peer.items[it.seq]
            assert (got.command, got.frame) == (it.command, it.frame)
            assert got.x == round(it.x * encode.xy_scale(it.frame))
    finally:
        peer.stop()
        rec.stop()


def test_a_refused_upload_is_one_line_naming_the_result(tmp_path):
    from mission import encode
    port = free_udp_port()
    rec = _recorder(tmp_path, port)
    peer = Peer(port, dup_requests=1, final=5)  # MAV_MISSION_INVALID
    try:
        rec.wait(lambda st: st.sysid == 1, 5, "the peer's heartbeat")
        m, _, _ = small_mission("ardupilot", n=2)
        with pytest.raises(FlightError, match="refused the mission upload: "
                                              "MAV_MISSION_INVALID") as e:
            _Link(rec, 3.0).upload(encode.ardupilot_items(m, m.sorties[0]))
        assert "\n" not in str(e.value)
    finally:
        peer.stop()
        rec.stop()


# --- the record's camera pose (issue 14 item 8) and one shutter, one photo --------------
def _send_photo_messages(port, tmp_path, msgs):
    from pymavlink import mavutil
    rec = _recorder(tmp_path, port)
    with pytest.MonkeyPatch.context() as mp:  # MAVLink 2 (the gimbal messages need it)
        mp.setenv("MAVLINK20", "1")
        out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                         source_component=1, dialect="ardupilotmega")
    M = mavutil.mavlink
    try:
        out.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
        wait_for(lambda: rec.state.sysid == 1, 5, "the heartbeat")
        for build in msgs:
            out.mav.send(build(M))
            time.sleep(0.05)
        time.sleep(0.3)
        return rec
    finally:
        rec.stop()
        out.close()


def test_camera_feedback_angles_are_the_vehicles_composed_with_the_gimbal(tmp_path):
    """ArduPilot's CAMERA_FEEDBACK roll/pitch/yaw are the vehicle's
    (AP_Camera_Backend::prep_mavlink_msg_camera_feedback): the camera is the gimbal's
    earth-stabilised pitch, and the vehicle's yaw turned by the gimbal's yaw."""
    from sitl.onboard_log import quaternion_ned
    gq = [float(x) for x in quaternion_ned(0.0, -62.0, 0.0)]
    msgs = [lambda M: M.MAVLink_gimbal_device_attitude_status_message(
                0, 0, 0, M.GIMBAL_DEVICE_FLAGS_ROLL_LOCK | M.GIMBAL_DEVICE_FLAGS_PITCH_LOCK
                | M.GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME, gq, 0, 0, 0, 0, 0, 0, 1),
            lambda M: M.MAVLink_camera_feedback_message(
                int(1.75e15), 0, 0, 1, int(HOME_LAT * 1e7), int(HOME_LON * 1e7),
                HOME_ALT + 30.0, 30.0, 3.0, 4.0, 123.0, 0.0, 0, 1)]
    rec = _send_photo_messages(free_udp_port(), tmp_path, msgs)
    (cap,) = rec.record.captures
    assert cap["elevation_deg"] == pytest.approx(-62.0, abs=0.05)   # not the body's 4 deg
    assert cap["azimuth_deg"] == pytest.approx(123.0, abs=0.05)
    assert cap["alt_amsl_m"] == pytest.approx(HOME_ALT + 30.0, abs=0.01)


def test_one_shutter_is_one_photo(tmp_path):
    """CAMERA_IMAGE_CAPTURED and CAMERA_TRIGGER are one shutter; a re-sent
    CAMERA_IMAGE_CAPTURED (same index) is the same photo."""
    from sitl.onboard_log import quaternion_ned
    q = [float(x) for x in quaternion_ned(0.0, -70.0, 40.0)]

    def captured(M):
        return M.MAVLink_camera_image_captured_message(
            1000, int(1.75e15), 0, int(HOME_LAT * 1e7), int(HOME_LON * 1e7),
            int((HOME_ALT + 20) * 1000), 20000, q, 0, 1, b"")
    msgs = [lambda M: M.MAVLink_camera_trigger_message(int(1.75e15), 0), captured, captured,
            lambda M: M.MAVLink_camera_trigger_message(int(1.75e15) + 10, 1)]
    rec = _send_photo_messages(free_udp_port(), tmp_path, msgs)
    assert rec.photos == 1 and len(rec.record.captures) == 1
    cap = rec.record.captures[0]
    assert cap["elevation_deg"] == pytest.approx(-70.0, abs=0.05)
    assert cap["azimuth_deg"] == pytest.approx(40.0, abs=0.05)


# --- interrupts (issue 18) ---------------------------------------------------------------
def _fly_subprocess(tmp_path, autopilot: str, *extra):
    site = small_demo(tmp_path, vehicle={"autopilot": autopilot, "battery_minutes": 20})
    out = tmp_path / "out"
    from mission.site import load_site
    from flyplan.actions.fly import plan_or_reuse
    out.mkdir()
    plan_or_reuse(load_site(site), out)
    proc = subprocess.Popen([sys.executable, "-m", "flyplan", str(site), "--out", str(out),
                             "--speedup", "10", "--rerun", "off", *extra], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    caps = out / "flight" / "captures.jsonl"
    wait_for(lambda: caps.exists() and len(caps.read_text().splitlines()) >= 2, 120,
             "two photos")
    return proc, out


@pytest.mark.parametrize("autopilot,rtl_mode", [("px4", (4 << 16) | (5 << 24)),
                                                ("ardupilot", 6)])
def test_ctrl_c_in_flight_commands_rtl_rescores_and_exits_130(tmp_path, autopilot,
                                                              rtl_mode):
    proc, out = _fly_subprocess(tmp_path, autopilot)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert time.monotonic() - t0 < 20
    err = [x for x in stderr.splitlines() if x.startswith("fly-plan: error")]
    assert len(err) == 1 and "interrupted" in err[0] and "returning to launch" in err[0]
    assert "Traceback" not in stderr
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text()
              .splitlines()]
    kinds = [e["kind"] for e in events]
    assert "aborted" in kinds
    # The vehicle acknowledged: it reported the RTL mode before fly-plan wrote "aborted".
    modes = [e.get("custom_mode") for e in events[:kinds.index("aborted")]
             if e["kind"] == "mode"]
    assert rtl_mode in modes
    doc = json.loads((out / "flight" / "rescore.json").read_text())
    assert doc["photos_taken"] >= 2 and "aborted" in doc
    assert 0 < doc["executed"]["coverage"] <= 1


def test_a_second_ctrl_c_leaves_at_once_with_the_record_intact(tmp_path):
    proc, out = _fly_subprocess(tmp_path, "px4", "--on-interrupt", "none")
    proc.send_signal(signal.SIGINT)
    time.sleep(0.05)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=20)
    assert proc.returncode == 130 and time.monotonic() - t0 < 5, stderr
    assert "Traceback" not in stderr
    for name in ("captures", "events", "track"):
        for line in (out / "flight" / f"{name}.jsonl").read_text().splitlines():
            json.loads(line)
    assert math.isfinite(json.loads(
        (out / "flight" / "captures.jsonl").read_text().splitlines()[0])["lat_deg"])


@pytest.mark.parametrize("heeds_effect", [True, False])
def test_a_lost_takeoff_ack_is_not_a_refused_takeoff(tmp_path, heeds_effect):
    """The take-off's COMMAND_ACK lost: ArduCopter refuses a second take-off once it has
    left the ground ("can't takeoff again!", Mode::do_user_takeoff), so the retry's FAILED
    must not end the flight when the vehicle is seen climbing; without that, it does."""
    from pymavlink import mavutil
    from sitl import Faults
    from tests.helpers import start_vehicle
    M = mavutil.mavlink
    v = start_vehicle(autopilot="ardupilot", speedup=5.0,
                      faults=Faults(lose_first_ack_of=(M.MAV_CMD_NAV_TAKEOFF,)))
    rec = _recorder(tmp_path, v.cfg.gcs_port)
    try:
        rec.wait(lambda st: st.sysid == 1, 10, "the vehicle's heartbeat")
        link = _Link(rec, 10.0)
        link.set_mode(4, "GUIDED")
        link.arm()
        if heeds_effect:
            link.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10.0), "the take-off",
                         took_effect=lambda st: (st.relative_alt_m or 0.0) > 1.0)
            rec.wait(lambda st: (st.relative_alt_m or 0.0) > 8.0, 30, "the climb")
        else:
            with pytest.raises(FlightError, match="refused the take-off"):
                link.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, 10.0), "the take-off")
    finally:
        rec.stop()
        v.stop()
