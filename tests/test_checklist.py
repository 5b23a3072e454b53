"""Issue 19, the operator: the pre-flight checklist on the built-in SITL (refusals in one
line naming the check and its value, --override, the table saved beside the flight)."""

from __future__ import annotations

import json
import time

import pytest

from flyplan.actions.fly import free_udp_port, run_flight
from mission.flight.checklist import ChecklistError, wind_check
from mission.flight.record import FlightRecord, LinkRecorder
from sitl import Faults
from tests.helpers import (HOME_ALT, HOME_LAT, HOME_LON, copy_plan, fly_plan, planned_demo,
                           wait_for)


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The small demo, planned once for every test here (each flies a copy)."""
    return planned_demo(tmp_path_factory.mktemp("checklist"))


def _copy(planned, tmp_path):
    site, src = planned
    return site, copy_plan(src, tmp_path / "out")


def _no_camera(v):
    v.params.values["TRIG_MODE"] = 0.0


FAULTS = {"battery": (dict(sitl_faults=Faults(battery_start_percent=25.0)), "battery: 25 %"),
          "gps": (dict(sitl_faults=Faults(gps_fix_type=1, gps_satellites=3)),
                  "gps: fix type 1 (no fix), 3 satellites"),
          "camera": (dict(vehicle_hook=_no_camera), "camera: TRIG_MODE is 0, needs 1")}


@pytest.mark.parametrize("check", sorted(FAULTS))
def test_the_checklist_refuses_in_one_line_naming_check_and_value(planned, tmp_path, check):
    site, out = _copy(planned, tmp_path)
    kw, says = FAULTS[check]
    seen = []
    hook = kw.get("vehicle_hook")
    kw = {**kw, "vehicle_hook": lambda v: (seen.append(v), hook and hook(v))}
    with pytest.raises(ChecklistError) as e:
        run_flight(str(site), str(out), rerun_mode="off", speedup=40.0, **kw)
    line = str(e.value)
    assert "\n" not in line and line.startswith("pre-flight check failed: ")
    assert says in line and "nothing was uploaded" in line and f"--override {check}" in line
    failed = [c for c in line.split(": ", 1)[1].split("; ") if "(needs" in c]
    assert [c.split(":")[0] for c in failed] == [check], line  # only the faulty check
    assert seen[0].missions[0] == []  # nothing uploaded
    table = (out / "flight" / "checklist.txt").read_text()
    assert f"FAIL       {check}" in table
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "upload" for e in events)


def test_cli_refuses_a_low_battery_in_one_line_and_passes_the_rest(planned, tmp_path):
    """--connect --yes (no terminal): every other check of a default vehicle passes."""
    site, out = _copy(planned, tmp_path)
    from mission.flight.checklist import CHECKS
    from tests.helpers import start_vehicle
    import yaml
    lon, lat = yaml.safe_load(site.read_text())["roi"]["polygon_lonlat_deg"][0]
    v = start_vehicle(home_lat_deg=lat, home_lon_deg=lon, home_alt_amsl_m=1460.0,
                      speedup=40.0, faults=Faults(battery_start_percent=20.0))
    try:  # the command line, --connect: no terminal, so --yes; a low battery refuses
        r = fly_plan("fly", site, "--out", out, "--connect",
                     f"udpin://0.0.0.0:{v.cfg.api_port}", "--rerun", "off", "--yes")
    finally:
        v.stop()
    assert r.returncode == 2, r.stderr
    err = [x for x in r.stderr.splitlines() if x.startswith("fly-plan: error")]
    assert len(err) == 1 and "battery: 20 %" in err[0] and "Traceback" not in r.stderr
    rows = (out / "flight" / "checklist.txt").read_text().splitlines()
    assert [x.split()[1] for x in rows] == [c for c in CHECKS]
    assert all(x.startswith("pass") for x in rows if x.split()[1] != "battery"), rows
    assert "pre-flight checklist" in r.stderr  # shown on a plain terminal as saved


def test_connect_without_a_terminal_or_yes_is_refused_in_one_line(planned, tmp_path):
    site, out = _copy(planned, tmp_path)
    r = fly_plan("fly", site, "--out", out, "--connect", "udpin://0.0.0.0:14999",
                 "--rerun", "off")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--yes" in lines[0] and "not a terminal" in lines[0], lines
    assert not (out / "flight").exists()


def test_wind_the_vehicle_reports_is_a_line(tmp_path):
    from mission.frames import LocalFrame, utm_crs_wkt
    from pymavlink import mavutil
    port = free_udp_port()
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    rec = LinkRecorder(f"udpin:127.0.0.1:{port}", FlightRecord(tmp_path, frame, HOME_ALT))
    rec.start()
    out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                     source_component=1, dialect="ardupilotmega")
    M = mavutil.mavlink
    try:
        assert wind_check(rec).ok and "not reported" in wind_check(rec).value
        out.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
        wait_for(lambda: rec.state.sysid == 1, 5, "the heartbeat")
        out.mav.wind_send(250.0, 12.5, 0.0)  # ArduPilot's WIND: from 250 deg, 12.5 m/s
        wait_for(lambda: "WIND" in rec.latest, 5, "WIND")
        c = wind_check(rec)
        assert not c.ok and c.value.startswith("12.5 m/s from 250 deg")
        # a stock ArduCopter reports 0 m/s (no EKF3 drag fusion): on the ground unknown
        # until airborne, in flight not estimated, never "calm"
        out.mav.wind_send(180.0, 0.0, 0.0)
        wait_for(lambda: rec.latest["WIND"].speed == 0.0, 5, "WIND 0")
        assert "unknown until airborne" in wind_check(rec).value
        out.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 128 | 1,
                               3, 4)
        wait_for(lambda: rec.state.armed, 5, "an armed heartbeat")
        assert wind_check(rec).value.startswith("not estimated: 0.0 m/s reported in flight")
    finally:
        rec.stop()
        out.close()
        time.sleep(0.05)
