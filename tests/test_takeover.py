"""Issue 25 item 1: who is flying. A mode fly-plan did not command (a pilot on the
transmitter, a failsafe) or a landing it did not plan ends fly-plan's command of the
vehicle: never armed again in that run, followed down, re-scored, reported, exit 4 with the
--resume command; --resume (a new run, the pilot's choice) then flies the photos left."""

from __future__ import annotations

import json

import pytest

from flyplan.actions.fly import run_flight
from flyplan.cli.exitcodes import EXIT_TAKEN_OVER, exit_code_for
from mission.flight.errors import TakenOver
from mission.flight.takeover import vehicle_mode_name
from sitl import Faults
from tests.helpers import copy_plan, fly_plan, planned_demo


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return planned_demo(tmp_path_factory.mktemp("takeover"))


def _events(out):
    return [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]


def _arms_after(events, kind: str) -> list[dict]:
    """The vehicle's disarmed -> armed transitions after the first ``kind`` event."""
    i = next(k for k, e in enumerate(events) if e["kind"] == kind)
    modes = [e for e in events[i:] if e["kind"] == "mode"]
    return [b for a, b in zip(modes, modes[1:]) if b["armed"] and not a["armed"]]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_pilot_takes_over_nothing_is_commanded_then_resume_flies_the_rest(
        planned, tmp_path, autopilot):
    site, src = planned
    out = copy_plan(src, tmp_path / "out")
    with pytest.raises(TakenOver) as e:
        run_flight(str(site), str(out), rerun_mode="off", speedup=40.0, autopilot=autopilot,
                   sitl_faults=Faults(pilot_takeover_at_photo=3))
    err = e.value
    assert exit_code_for(err) == EXIT_TAKEN_OVER == 4
    assert err.by == "the pilot or another ground station"
    assert err.mode == ("Position" if autopilot == "px4" else "LOITER")
    assert f"fly-plan fly {site} --resume {out}" in str(err) and "landed and disarmed" in str(err)
    events = _events(out)
    took = [x for x in events if x["kind"] == "takeover"]
    assert len(took) == 1 and took[0]["photos"] >= 3
    assert _arms_after(events, "takeover") == []  # never armed again
    # from the pilot's first switch on, only the pilot's modes: none that fly-plan sent
    names = [vehicle_mode_name(autopilot == "px4", x["custom_mode"]) for x in events
             if x["kind"] == "mode"]
    mission = "Mission" if autopilot == "px4" else "AUTO"
    after = names[len(names) - names[::-1].index(mission):]
    assert after[0] == err.mode and not {"Mission", "AUTO", "GUIDED"} & set(after), names
    assert after[1] == ("Land" if autopilot == "px4" else "LAND"), names  # the pilot's
    result = json.loads((out / "flight" / "rescore.json").read_text())
    it = result["interruption"]
    assert it["photos_taken"] == result["photos_taken"] < result["photos_planned"]
    assert it["photos_left"] == result["photos_planned"] - result["photos_taken"]
    assert it["by"] == err.by and it["resume_command"] in str(err)
    report = (out / "report.md").read_text()
    assert "### The flight ended early" in report and it["resume_command"] in report

    # the pilot chose to go on: a new run flies the photos left, each once
    result2 = run_flight(str(site), str(out), rerun_mode="off", speedup=40.0,
                         autopilot=autopilot, resume=True)
    assert result2["photos_taken"] == result2["photos_planned"]
    assert "interruption" not in result2
    idx = [json.loads(x)["image_index"] for x in
           (out / "flight" / "captures.jsonl").read_text().splitlines()]
    assert idx == sorted(set(idx)) and len(idx) == result2["photos_planned"]


def test_a_low_battery_failsafe_is_a_take_over_with_the_autopilots_reason(planned, tmp_path):
    """--override battery lets a 19 % pack fly; the vehicle's own failsafe returns it at
    15 %: fly-plan no longer flies on after the landing (it did: issue 25), it says why."""
    site, src = planned
    out = copy_plan(src, tmp_path / "out")
    with pytest.raises(TakenOver) as e:
        run_flight(str(site), str(out), rerun_mode="off", speedup=40.0,
                   sitl_faults=Faults(battery_start_percent=19.0), overrides=("battery",))
    assert e.value.by == "the autopilot (a failsafe)"
    assert "Low battery" in e.value.reason and e.value.mode == "Return"
    events = _events(out)
    assert _arms_after(events, "takeover") == []
    table = (out / "flight" / "checklist.txt").read_text().splitlines()
    assert any(x.startswith("OVERRIDDEN battery") and "19 %" in x for x in table)


def test_the_command_line_says_who_took_it_and_exits_4(planned, tmp_path):
    site, src = planned
    out = copy_plan(src, tmp_path / "out")
    r = fly_plan("fly", site, "--out", out, "--rerun", "off", "--speedup", "40",
                 "--sitl-pilot-at-photo", "2")
    assert r.returncode == 4, r.stderr
    lines = r.stderr.strip().splitlines()
    assert any(x.startswith("TAKEN OVER: the pilot or another ground station took the "
                            "vehicle") for x in lines), r.stderr
    last = lines[-1]
    assert last.startswith("fly-plan: error: ") and "Traceback" not in r.stderr
    assert last.endswith(f"fly-plan fly {site} --resume {out}")


def test_a_px4_failsafe_reason_is_its_message_without_the_tab():
    """Real PX4 ends the STATUSTEXT of a message it also sends as an event (its failsafes')
    with a tab, so that a ground station with the events interface can hide it: the
    reason quotes the words, not the tab (the console line had "Low battery\t; ...")."""
    from types import SimpleNamespace
    from mission.flight.takeover import autopilot_reason
    st = SimpleNamespace(statustext_log=[(10.0, 6, "Takeoff detected\t"),
                                         (11.0, 4, "Low battery\t"),
                                         (11.1, 2, "Failsafe activated: entering Hold for 5 "
                                                   "seconds\t"),
                                         (11.2, 4, "Low battery\t")])
    assert autopilot_reason(st, 11.5) == ("Low battery; Failsafe activated: entering Hold "
                                          "for 5 seconds")


def test_a_long_statustext_is_joined_from_its_chunks(tmp_path, monkeypatch):
    """MAVLink 2 splits a text over 50 bytes into chunks of one id: the reason a failsafe
    gives is the whole text, as PX4 sends it."""
    monkeypatch.setenv("MAVLINK20", "1")
    from pymavlink import mavutil
    from flyplan.actions.fly import free_udp_port
    from mission.flight.record import FlightRecord, LinkRecorder
    from mission.frames import LocalFrame, utm_crs_wkt
    from tests.helpers import HOME_ALT, HOME_LAT, HOME_LON, wait_for
    port = free_udp_port()
    frame = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    rec = LinkRecorder(f"udpin:127.0.0.1:{port}", FlightRecord(tmp_path, frame, HOME_ALT))
    rec.start()
    out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                     source_component=1, dialect="ardupilotmega")
    M = mavutil.mavlink
    text = "RTL: start return at 1503 m (43 m above destination)"
    try:
        out.mav.heartbeat_send(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0)
        wait_for(lambda: rec.state.sysid == 1, 5, "the heartbeat")
        out.mav.statustext_send(4, text[:50].encode(), 9, 0)
        out.mav.statustext_send(4, text[50:].encode(), 9, 1)
        out.mav.statustext_send(6, b"short one", 10, 0)
        wait_for(lambda: len(rec.state.statustexts) >= 2, 5, "the texts")
    finally:
        rec.stop()
        out.close()
    assert rec.state.statustexts[-2:] == [text, "short one"]
