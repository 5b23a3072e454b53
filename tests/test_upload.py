"""The mission upload over a lossy link (issue 18 soak): fly-plan's own handshake gets the
whole mission across where MAVSDK's MissionRaw gave up, restarts a transfer the vehicle
dropped, and asks for a lost final acknowledgement again; a refusal stays final."""

from __future__ import annotations

import threading
import time

import pytest

from flyplan.actions.fly import free_udp_port
from mission.flight.link import FlightError, _Link
from mission.flight.px4_items import px4_upload_items
from mission.flight.record import FlightRecord, LinkRecorder
from mission.frames import LocalFrame, utm_crs_wkt
from sitl import Faults
from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, small_mission, start_vehicle


def _recorder(tmp_path, port: int) -> LinkRecorder:
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    return LinkRecorder(f"udpin:127.0.0.1:{port}", FlightRecord(tmp_path, frame,
                                                                HOME_ALT)).start()


@pytest.mark.parametrize("loss,latency_s", [(0.3, 0.0), (0.0, 0.1)])
def test_the_whole_mission_crosses_a_lossy_or_slow_link(tmp_path, loss, latency_s):
    """The built-in PX4 at 10x: 30 % loss each way; or 100 ms latency, 1 s of its own time,
    so that it asks again for every item several times (MAVSDK's MissionRaw counts each
    repeat against its five retries). Both at once, and a link drop: the soak
    (tests/test_soak.py)."""
    v = start_vehicle(faults=Faults(packet_loss=loss, latency_s=latency_s))
    rec = _recorder(tmp_path, v.cfg.gcs_port)
    try:
        rec.wait(lambda st: st.sysid is not None, 10, "the vehicle's heartbeat")
        m, _, _ = small_mission("px4", n=2)
        items = px4_upload_items(m, m.sorties[0])
        _Link(rec, 5.0).upload(items, "the upload of sortie 1")
        got = v.missions[0]
        assert [it["command"] for it in got] == [it.command for it in items]
        assert [it["seq"] for it in got] == list(range(len(items)))
        assert got[1]["x"] == pytest.approx(items[1].x, abs=1e-6)
    finally:
        rec.stop()
        v.stop()


class DroppingVehicle:
    """A PX4-like mission server that drops the first transfer after one item (as PX4 does
    after its own timeout) and loses the final acknowledgement of the second: it answers
    the repeated last item with MAV_MISSION_ACCEPTED, as PX4 does once idle
    (MavlinkMissionManager::handle_mission_item_both). ``refuse``: MAV_MISSION_DENIED."""

    def __init__(self, port: int, refuse: bool = False):
        from pymavlink import mavutil
        self.M = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                               source_component=1, dialect="ardupilotmega")
        self.refuse, self.counts, self.items = refuse, 0, {}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        M, c = self.M, self.conn
        n, last_hb, done, acked_once = 0, 0.0, False, False
        while not self._stop.is_set():
            if time.monotonic() - last_hb > 0.2:
                c.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
                last_hb = time.monotonic()
            m = c.recv_match(blocking=True, timeout=0.05)
            if m is None:
                continue
            t = m.get_type()
            if t == "MISSION_COUNT":
                self.counts += 1
                n, done, self.items = m.count, False, {}
                if self.refuse:
                    c.mav.mission_ack_send(255, 191, M.MAV_MISSION_DENIED, 0)
                    continue
                c.mav.mission_request_int_send(255, 191, 0, 0)
            elif t == "MISSION_ITEM_INT" and done and m.seq == n - 1:
                c.mav.mission_ack_send(255, 191, M.MAV_MISSION_ACCEPTED, 0)
            elif t == "MISSION_ITEM_INT" and m.seq == len(self.items):
                self.items[m.seq] = m
                if self.counts == 1:  # the first transfer dies after one item
                    c.mav.mission_ack_send(255, 191, M.MAV_MISSION_OPERATION_CANCELLED, 0)
                elif len(self.items) < n:
                    c.mav.mission_request_int_send(255, 191, len(self.items), 0)
                else:
                    done = True
                    if acked_once:
                        c.mav.mission_ack_send(255, 191, M.MAV_MISSION_ACCEPTED, 0)
                    acked_once = True  # the first final acknowledgement is "lost"

    def stop(self):
        self._stop.set()
        self.thread.join(timeout=2)
        self.conn.close()


def test_a_dropped_transfer_is_restarted_and_a_lost_final_ack_asked_again(tmp_path):
    port = free_udp_port()
    rec = _recorder(tmp_path, port)
    peer = DroppingVehicle(port)
    try:
        rec.wait(lambda st: st.sysid == 1, 5, "the peer's heartbeat")
        m, _, _ = small_mission("px4", n=2)
        items = px4_upload_items(m, m.sorties[0])
        assert _Link(rec, 5.0).upload(items) == 2
        assert peer.counts == 2 and sorted(peer.items) == list(range(len(items)))
        events = (tmp_path / "events.jsonl").read_text()
        assert "transfer 1 of 5 failed" in events and "OPERATION_CANCELLED" in events
    finally:
        peer.stop()
        rec.stop()


def test_a_refusal_is_final_and_one_line(tmp_path):
    port = free_udp_port()
    rec = _recorder(tmp_path, port)
    peer = DroppingVehicle(port, refuse=True)
    try:
        rec.wait(lambda st: st.sysid == 1, 5, "the peer's heartbeat")
        m, _, _ = small_mission("px4", n=2)
        with pytest.raises(FlightError, match="refused the upload of sortie 1: "
                                              "MAV_MISSION_DENIED") as e:
            _Link(rec, 5.0).upload(px4_upload_items(m, m.sorties[0]), "the upload of sortie 1")
        assert "\n" not in str(e.value) and peer.counts == 1
    finally:
        peer.stop()
        rec.stop()


# --- photo messages lost on the link, recovered from the vehicle's log -----------------
@pytest.mark.parametrize("autopilot,log_name", [("px4", "onboard.ulg"),
                                                ("ardupilot", "onboard.bin")])
def test_a_photo_lost_on_the_link_is_taken_from_the_vehicle_log(tmp_path, autopilot,
                                                                log_name):
    import json

    from mission.flight.gaps import recover_lost_photos
    from sitl.onboard_log import OnboardLog
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    log = OnboardLog(tmp_path / log_name, autopilot)
    t0 = 1.75e9
    for k in range(3):  # three photos, each with the telemetry around it
        for dt in (0.0, 0.5):
            log.state(10.0 * k + dt, t0 + 10.0 * k + dt, HOME_LAT + 1e-4 * k, HOME_LON,
                      HOME_ALT + 30.0, 30.0, 0.0, 0.0, 90.0, -60.0, 0.0, False)
        log.capture(10.0 * k + 0.25, t0 + 10.0 * k + 0.25, k, HOME_LAT + 1e-4 * k, HOME_LON,
                    HOME_ALT + 30.0, 30.0, (0.0, 0.0, 90.0), 90.0, -60.0)
    log.close()
    record = FlightRecord(tmp_path / "flight", frame, HOME_ALT)
    for k in (0, 2):  # photo 1's message was lost
        record.capture(k, HOME_LAT + 1e-4 * k, HOME_LON, HOME_ALT + 30.0, 90.0, -60.0, 0.0,
                       "CAMERA_IMAGE_CAPTURED", t0 + 10.0 * k)
    assert recover_lost_photos(record, [tmp_path / log_name], expected=3) == [1]
    assert recover_lost_photos(record, [tmp_path / log_name], expected=3) == []
    record.close()
    lines = [json.loads(x) for x in (tmp_path / "flight" / "captures.jsonl").read_text()
             .splitlines()]
    assert [r["image_index"] for r in lines] == [0, 1, 2]
    got = lines[1]
    assert got["source"].startswith(f"vehicle log {log_name}")
    assert got["lat_deg"] == pytest.approx(HOME_LAT + 1e-4, abs=1e-7)
    assert got["elevation_deg"] == pytest.approx(-60.0, abs=0.5)
    assert "recovered from the vehicle's log: image(s) 1" in \
        (tmp_path / "flight" / "events.jsonl").read_text()
