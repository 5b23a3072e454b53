"""End to end: plan, fly in the built-in SITL over UDP, record, Rerun, MQTT, re-score."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys
import threading
import time

import pytest

from mission.errors import MissionError
from tests.helpers import REPO, small_demo, wait_for

pytestmark = pytest.mark.slow  # every test here plans and flies a site end to end


def free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


@pytest.fixture
def broker():
    exe = shutil.which("mosquitto")
    if exe is None:
        pytest.skip("mosquitto is not installed (apt-get install -y mosquitto; .ci/run does)")
    port = free_tcp_port()
    proc = subprocess.Popen([exe, "-p", str(port)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    for _ in range(50):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    yield proc, port
    proc.kill()
    proc.wait(timeout=5)


class Subscriber:
    """A real MQTT client (paho) counting messages per topic."""

    def __init__(self, port: int):
        import paho.mqtt.client as mqtt
        self.topics: dict[str, list] = {}
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2)
        self.client.on_message = lambda c, u, m: self.topics.setdefault(
            m.topic.rsplit("/", 1)[-1], []).append(json.loads(m.payload))
        self.client.connect("127.0.0.1", port)
        self.client.subscribe("fly-plan/#")
        self.client.loop_start()

    def stop(self):
        self.client.loop_stop()
        self.client.disconnect()


def test_demo_flies_end_to_end(tmp_path, broker):
    from pymavlink import mavutil

    from flyplan.actions.fly import run_flight
    _, port = broker
    sub = Subscriber(port)
    out = tmp_path / "out"
    try:
        result = run_flight(str(small_demo(tmp_path)), str(out), speedup=40.0,
                            mqtt_url=f"mqtt://127.0.0.1:{port}")
        time.sleep(0.5)
    finally:
        sub.stop()
    caps = [json.loads(x) for x in (out / "flight" / "captures.jsonl").read_text().splitlines()]
    planned = json.loads((out / "plan.json").read_text())["plans"]["optimized"]["images"]
    assert len(caps) == len(planned) == result["photos_taken"]
    assert [c["image_index"] for c in caps] == list(range(len(caps)))
    for key in ("time_utc", "lat_deg", "lon_deg", "alt_amsl_m", "alt_rel_m", "east_m",
                "north_m", "up_m", "azimuth_deg", "elevation_deg", "roll_deg", "source"):
        assert key in caps[0]
    fc_p = result["planned"]["functional_coverage"]
    fc_e = result["executed"]["functional_coverage"]
    assert abs(fc_e - fc_p) < 0.05, (fc_p, fc_e)
    assert result["pose_errors"]["position_m"]["median"] < 3.0
    assert result["pose_errors"]["azimuth_deg"]["p95"] < 3.0
    doc = json.loads((out / "flight" / "rescore.json").read_text())
    assert set(doc) >= {"planned", "executed", "pose_errors"}
    # The flight's execution error model: one residual row per photo, labelled PX4.
    from planner.errormodel import ErrorModel
    model = ErrorModel.from_dict(json.loads((out / "flight" / "error_model.json").read_text()))
    assert model.n_samples == len(caps) and model.autopilot == "px4"
    assert doc["error_model"]["autopilot"] == "px4"
    assert model.summary()["axes"]["horizontal_m"]["median_abs"] < 3.0
    report = json.loads((out / "report.json").read_text())
    assert set(report["home"]) == {"lat_deg", "lon_deg", "alt_amsl_m"}
    assert "Flight re-score" in (out / "report.md").read_text()
    # The tlog holds the raw stream, photos included.
    log = mavutil.mavlink_connection(str(out / "flight" / "mavlink.tlog"))
    n_cap = 0
    while log.recv_match(type="CAMERA_IMAGE_CAPTURED") is not None:
        n_cap += 1
    assert n_cap == len(caps)
    track = (out / "flight" / "track.jsonl").read_text().splitlines()
    assert len(track) > 10
    # Rerun recording with the expected entities.
    import rerun.chunk as rrc
    paths = {str(c.entity_path) for c in rrc.RrdReader(out / "flight" / "flight.rrd").stream()}
    assert {"/world/terrain", "/world/terrain_executed", "/world/plan/tour",
            "/world/flight/track", "/world/plan/camera_0/frustum",
            "/world/flight/camera_0"} <= paths
    # MQTT: every capture, pose at >= 2 Hz of flight, progress and events.
    assert len(sub.topics.get("capture", [])) == len(caps)
    flight_s = result["flight_seconds"]
    assert len(sub.topics.get("pose", [])) >= 2 * 0.5 * flight_s
    assert sub.topics.get("progress") and sub.topics.get("event")


def test_plan_is_reused_when_site_unchanged(tmp_path):
    from flyplan.actions.fly import plan_or_reuse
    from mission.site import load_site
    site = small_demo(tmp_path)
    bundle = load_site(site)
    out = tmp_path / "o"
    out.mkdir()
    v1, _, reused1 = plan_or_reuse(bundle, out)
    v2, _, reused2 = plan_or_reuse(bundle, out)
    assert not reused1 and reused2 and (v1 == v2).all()
    site.write_text(site.read_text().replace("seed: 1", "seed: 2"))
    _, _, reused3 = plan_or_reuse(load_site(site), out)
    assert not reused3


def test_vehicle_lost_mid_flight_exits_with_one_line(tmp_path):
    site = small_demo(tmp_path)
    out = tmp_path / "out"
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "flyplan", str(site), "--out", str(out),
                        "--speedup", "20", "--sitl-link-drop-at-s", "150", "--rerun", "off"],
                       capture_output=True, text=True, cwd=REPO, timeout=300)
    assert r.returncode == 2, r.stdout + r.stderr
    err = [line for line in r.stderr.strip().splitlines() if line.startswith("fly-plan")]
    assert len(err) == 1 and "lost the vehicle" in err[0] and "Traceback" not in r.stderr
    caps = (out / "flight" / "captures.jsonl").read_text().splitlines()
    assert 0 < len(caps) < len(json.loads((out / "plan.json").read_text())
                               ["plans"]["optimized"]["images"])
    assert time.monotonic() - t0 < 200


def test_broker_dying_mid_flight_costs_only_a_warning(tmp_path, broker):
    from flyplan.actions.fly import run_flight
    proc, port = broker

    def kill_broker_later(vehicle):
        def go():
            wait_for(lambda: len(vehicle.captures) >= 2, 60, "two photos")
            proc.kill()
        threading.Thread(target=go, daemon=True).start()
    out = tmp_path / "out"
    result = run_flight(str(small_demo(tmp_path)), str(out), speedup=30.0,
                        mqtt_url=f"mqtt://127.0.0.1:{port}", vehicle_hook=kill_broker_later,
                        rerun_mode="off")
    assert result["photos_taken"] == result["photos_planned"]
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "mqtt" and "unavailable" in e["text"] for e in events)


def test_far_home_is_refused_before_upload(tmp_path):
    from flyplan.actions.fly import run_flight
    from tests.helpers import start_vehicle
    v = start_vehicle(home_lat_deg=40.2700, home_lon_deg=-111.6296)  # ~300 m away
    try:
        with pytest.raises(MissionError, match=r"m from the site's home .* nothing was uploaded"):
            run_flight(str(small_demo(tmp_path)), str(tmp_path / "out"),
                       connect=f"udpin://0.0.0.0:{v.cfg.api_port}",
                       record_url=f"udpin:127.0.0.1:{v.cfg.gcs_port}", rerun_mode="off")
        assert v.missions[0] == []
    finally:
        v.stop()


def test_rescore_cli_reproduces_the_flight(tmp_path):
    from flyplan.actions.fly import run_flight
    out = tmp_path / "out"
    site = small_demo(tmp_path)
    result = run_flight(str(site), str(out), speedup=40.0, rerun_mode="off")
    r = subprocess.run([sys.executable, "-m", "flyplan", "rescore",
                        str(out / "flight" / "captures.jsonl"), "--site", str(site), "--json"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert doc["executed"] == result["executed"] and doc["planned"] == result["planned"]


def test_connect_to_an_external_vehicle_records_through_mavsdk(tmp_path):
    """--connect: the vehicle is another program's; MAVSDK forwards its stream to the record."""
    from flyplan.actions.fly import run_flight
    from tests.helpers import start_vehicle
    import yaml as _yaml
    site = small_demo(tmp_path)
    doc = _yaml.safe_load(site.read_text())
    lon, lat = doc["roi"]["polygon_lonlat_deg"][0]
    v = start_vehicle(home_lat_deg=lat, home_lon_deg=lon, home_alt_amsl_m=1460.0, speedup=30.0)
    try:
        result = run_flight(str(site), str(tmp_path / "out"),
                            connect=f"udpin://0.0.0.0:{v.cfg.api_port}", rerun_mode="off")
    finally:
        v.stop()
    assert result["photos_taken"] == result["photos_planned"] == len(v.captures)


def test_sorties_are_flown_one_after_another(tmp_path):
    """A battery too small for the mission: sorties from home and back, battery changes."""
    from flyplan.actions.fly import run_flight
    site = small_demo(tmp_path, vehicle={"autopilot": "px4", "battery_minutes": 3.0})
    out = tmp_path / "out"
    result = run_flight(str(site), str(out), speedup=40.0, rerun_mode="off")
    report = json.loads((out / "report.json").read_text())
    sorties = report["plans"]["optimized"]["mission"]["sorties"]
    assert sorties >= 2
    assert result["photos_taken"] == result["photos_planned"]
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    assert sum(e["kind"] == "sortie" for e in events) == sorties
    assert sum(e["kind"] == "battery" for e in events) == sorties - 1
    assert (out / "mission_1.plan").exists() and (out / f"mission_{sorties}.plan").exists()
