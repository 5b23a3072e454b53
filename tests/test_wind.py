"""Issue 25 items 3-4 on the built-in vehicle: in 9 m/s of wind its ArduPilot servo mount
(AP_Mount_Servo: body-frame demand, -90 deg limit, no roll servo) cannot hold the plan's
angles; the record composes the true direction, the re-score says by how much each photo
missed and why, the checklist says the wind is unknown until airborne."""

from __future__ import annotations

import json

import pytest

from flyplan.actions.fly import run_flight
from mission.frames import angle_between_deg
from tests.helpers import copy_plan, planned_demo, small_demo


@pytest.fixture(scope="module")
def windy(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wind")
    site, src = planned_demo(tmp, vehicle={"autopilot": "ardupilot"})
    out = copy_plan(src, tmp / "out")
    result = run_flight(str(site), str(out), rerun_mode="off", speedup=40.0,
                        sitl_wind=(9.0, 270.0, 1.5), vehicle_hook=drag_fusion)
    return site, out, result


# ArduCopter's EKF3 estimates the wind only with drag fusion configured (its defaults are 0:
# it then reports none, tests/golden/transcripts/ardupilot_wind.json); these are the values
# ArduPilot's autotest uses for its SITL quad.
DRAG_FUSION = {"EK3_DRAG_BCOEF_X": 9.5, "EK3_DRAG_BCOEF_Y": 9.5, "EK3_DRAG_MCOEF": 0.082}


def drag_fusion(vehicle) -> None:
    vehicle.params.values.update(DRAG_FUSION)


def _lines(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


@pytest.mark.slow  # flies the built-in SITL
def test_the_record_holds_the_cameras_true_direction_in_wind(windy):
    _, out, result = windy
    caps = _lines(out / "flight" / "captures.jsonl")
    truth = {t["image_index"]: t for t in _lines(out / "flight" / "sitl_truth.jsonl")}
    off = [angle_between_deg(c["azimuth_deg"], c["elevation_deg"],
                             truth[c["image_index"]]["true_azimuth_deg"],
                             truth[c["image_index"]]["true_elevation_deg"]) for c in caps]
    assert max(off) < 1.0, off  # the shutter's jitter only (0.3 deg az, 0.2 deg el)
    assert result["photos_taken"] == result["photos_planned"]
    assert max(abs(c["vehicle_rpy_deg"][0]) for c in caps) > 8  # the airframe leans


@pytest.mark.slow
def test_each_photo_says_how_far_it_missed_and_why(windy):
    _, out, result = windy
    photos = result["photos"]
    missed = [p for p in photos if p["miss_reasons"]]
    assert missed and all(p["direction_miss_deg"] >= 3 for p in missed)
    why = " ".join(r for p in missed for r in p["miss_reasons"])
    assert "roll not stabilised" in why
    assert result["pose_errors"]["direction_miss_deg"]["max"] > 5
    report = (out / "report.md").read_text()
    assert "| Photo | direction off the plan (deg) | why |" in report


@pytest.mark.slow
def test_wind_is_unknown_on_the_ground_and_measured_aloft(windy):
    _, out, _ = windy
    table = (out / "flight" / "checklist.txt").read_text()
    wind = [x for x in table.splitlines() if x.split()[1:2] == ["wind"]]
    assert wind and "unknown until airborne" in wind[0] and "pass 0.0" not in wind[0]
    aloft = [e for e in _lines(out / "flight" / "events.jsonl") if e["kind"] == "wind_aloft"]
    assert len(aloft) == 1 and "9.0 m/s from 270 deg" in aloft[0]["text"] and aloft[0]["ok"]


def test_too_much_wind_aloft_holds_and_the_pilot_may_return(windy, tmp_path):
    """Above the limit aloft, with a pilot to ask (--connect without --yes), the vehicle
    holds while he decides; "n" returns it: the run ends as a pilot's RTL (exit 130)
    with the --resume command. Just above the 10 m/s limit: ArduCopter at its 30-deg
    ANGLE_MAX makes about 10.7 m/s through the air (sitl.dynamics), so in 12 m/s it
    drifts downwind and its RTL never gets home (the battery fail-safe ends it)."""
    from flyplan.cli.operator import Operator
    from mission.flight.errors import FlightAborted, TakenOver
    site, out, _ = windy
    out2 = copy_plan(out, tmp_path / "out")
    pilot = Operator(interactive=False, confirm=True, swap_prompt=False)
    for key in ("y", "n"):  # arm the sortie; then, held in the wind: return
        pilot.answers.put(key)
    with pytest.raises(FlightAborted) as e:
        run_flight(str(site), str(out2), rerun_mode="off", speedup=40.0, operator=pilot,
                   sitl_wind=(10.5, 270.0, 0.5), vehicle_hook=drag_fusion)
    assert not isinstance(e.value, TakenOver) and "--resume" in str(e.value)
    events = _lines(out2 / "flight" / "events.jsonl")
    aloft = [x for x in events if x["kind"] == "wind_aloft"]
    assert len(aloft) == 1 and not aloft[0]["ok"] and "10.5 m/s" in aloft[0]["text"]
    decision = [x for x in events if x["kind"] == "wind_decision"]
    assert len(decision) == 1 and decision[0]["go_on"] is False


@pytest.mark.slow
def test_a_px4_aux_mount_leans_with_the_airframe_and_every_reader_says_so(tmp_path):
    """PX4 as it ships (MNT_MODE_OUT 0, MNT_DO_STAB 0): camera_capture.q holds the output
    angles, not the camera's; the record and the ULog compose them with the vehicle's
    attitude, and agree with where the camera really looked."""
    from mission.logs import read_log
    site = small_demo(tmp_path, vehicle={"autopilot": "px4"})
    out = tmp_path / "out"
    result = run_flight(str(site), str(out), rerun_mode="off", speedup=40.0,
                        sitl_wind=(9.0, 270.0, 1.5))
    caps = _lines(out / "flight" / "captures.jsonl")
    truth = {t["image_index"]: t for t in _lines(out / "flight" / "sitl_truth.jsonl")}
    log = read_log(out / "flight" / "onboard.ulg")
    assert len(log.poses) == len(caps) and any("AUX mount" in n for n in log.notes)
    for c, p in zip(caps, log.poses):
        t = truth[c["image_index"]]
        assert angle_between_deg(c["azimuth_deg"], c["elevation_deg"], t["true_azimuth_deg"],
                                 t["true_elevation_deg"]) < 1.0
        assert angle_between_deg(c["azimuth_deg"], c["elevation_deg"], p.azimuth_deg,
                                 p.elevation_deg) < 0.05
    why = " ".join(r for p in result["photos"] for r in p["miss_reasons"])
    assert "mount not stabilised" in why
    assert result["pose_errors"]["direction_miss_deg"]["median"] > 5
    table = (out / "flight" / "checklist.txt").read_text()
    assert "AUX mount not stabilised" in table
