"""The built-in vehicle answers the fixed MAVLink script as the real autopilots did.

The golden files were recorded by playing ``sitl.transcript`` against the real PX4 SIH
and the real ArduCopter SITL of ``../shared/tools`` (see that module for how). Here the
same script plays against the built-in vehicle and every answer is compared field by
field; the only fields let through are listed in ``ALLOWED`` with the reason.
"""

from __future__ import annotations

import json

import pytest

from sitl import transcript
from sitl.transcript_compare import differences
from tests.conftest import REPO
from tests.helpers import start_vehicle

GOLDEN = REPO / "tests" / "golden" / "transcripts"
COMPONENTS = ("the built-in vehicle adds a MAVLink camera (100) and gimbal (154) so that "
              "MAVSDK's has_camera / has_gimbal are true (issue 14); the real SIH/servo "
              "setups have neither")
ALLOWED = {
    "px4": {
        "components.heartbeats": COMPONENTS,
        "requests.CAMERA_INFORMATION": COMPONENTS,
    },
    "ardupilot": {
        "components.heartbeats": COMPONENTS,
        "requests.CAMERA_INFORMATION": COMPONENTS,
    },
}


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_builtin_vehicle_answers_the_script_as_the_real_autopilot(autopilot):
    golden = json.loads((GOLDEN / f"{autopilot}.json").read_text())
    v = start_vehicle(autopilot=autopilot, speedup=4.0)
    try:
        got = transcript.play(f"udpin:127.0.0.1:{v.cfg.gcs_port}", autopilot,
                              transcript.STEPS, boot_wait_s=1.0)
    finally:
        v.stop()
    diff = differences(golden, got, ALLOWED[autopilot])
    assert not diff, "\n".join(diff)
    assert not v.errors


def test_differences_name_each_field():
    """The comparison is field by field and cannot pass a changed answer."""
    golden = {"a": {"b": 1, "c": [1, 2]}, "_note": 5, "d": "x"}
    assert differences(golden, golden, {}) == []
    got = {"a": {"b": 2, "c": [1, 2]}, "_note": 6}
    assert differences(golden, got, {}) == [
        "a.b: real 1, built-in 2", "d: real 'x', built-in '<absent>'"]
    assert differences(golden, got, {"a": "why", "d": "why"}) == []


# The wind script (sitl.transcript_wind) against ArduCopter in 9 m/s from 270 deg, steady:
# the golden file is the real ArduCopter SITL's (tests/golden/transcripts/README.md).
WIND_ALLOWED = {
    "land": "the real ArduCopter SITL touched down in the steady 9 m/s wind ('SIM Hit "
            "ground at 0.5 m/s', throttle out 0) but its land detector never disarmed it "
            "(290 s of simulated time on the ground, in both recordings; SITL's wind keeps "
            "pushing the landed airframe): the built-in lands and disarms as in calm air",
}


def test_builtin_vehicle_answers_the_wind_script_as_the_real_arducopter():
    from mission.frames import wind_components_m_s
    from sitl import transcript_wind
    golden = json.loads((GOLDEN / "ardupilot_wind.json").read_text())
    e, n = wind_components_m_s(9.0, 270.0)  # SIM_WIND_SPD 9, SIM_WIND_DIR 270
    v = start_vehicle(autopilot="ardupilot", speedup=8.0, wind_e_m_s=e, wind_n_m_s=n,
                      gust_m_s=0.0)  # SIM_WIND_TURB 0
    try:
        got = transcript_wind.play(f"udpin:127.0.0.1:{v.cfg.gcs_port}", boot_wait_s=1.0)
    finally:
        v.stop()
    diff = differences(golden, got, WIND_ALLOWED)
    assert not diff, "\n".join(diff)
    assert not v.errors


def test_the_wind_script_reads_a_servo_demand_through_the_euler_flip():
    from sitl.mount import _euler_q
    from sitl.transcript_wind import demand_deg, earth_lean, q_to_euler_deg
    q = _euler_q(0.0, -106.0, 0.0)
    assert q_to_euler_deg(q) == pytest.approx((180.0, -74.0, 180.0))
    assert demand_deg(q) == pytest.approx((0.0, -106.0))
    assert demand_deg(_euler_q(15.0, -90.0, 0.0)) == pytest.approx((15.0, -90.0))
    # rolled left facing north, pitched up facing east: both lean west
    assert earth_lean(-24.0, 0.0, 0.0) == pytest.approx((24.0, 270.0))
    assert earth_lean(0.0, 24.0, 90.0) == pytest.approx((24.0, 270.0))


def test_with_drag_fusion_and_a_roll_servo_the_builtin_reports_wind_and_roll_as_the_real():
    """The same wind with EKF3 drag fusion and a mount roll servo (ardupilot_wind_drag_
    roll.parm): the real ArduCopter then estimated the wind (8.6 m/s, direction -90: from
    270 in -180..180) and its mount demanded roll against the lean; the built-in plays the
    take-off and the first hold of the script."""
    from mission.frames import wind_components_m_s
    from sitl import transcript_wind
    steps = transcript_wind.WIND_STEPS[:2]
    golden = json.loads((GOLDEN / "ardupilot_wind_drag_roll.json").read_text())
    golden = {name: golden[name] for name, _ in steps}
    e, n = wind_components_m_s(9.0, 270.0)
    params = {"EK3_DRAG_BCOEF_X": 9.5, "EK3_DRAG_BCOEF_Y": 9.5, "EK3_DRAG_MCOEF": 0.082,
              "SERVO8_FUNCTION": 8}
    v = start_vehicle(autopilot="ardupilot", speedup=8.0, wind_e_m_s=e, wind_n_m_s=n,
                      gust_m_s=0.0, params=params)
    try:
        got = transcript_wind.play(f"udpin:127.0.0.1:{v.cfg.gcs_port}", steps,
                                   boot_wait_s=1.0)
    finally:
        v.stop()
    diff = differences(golden, got, {})
    assert not diff, "\n".join(diff)
    assert got["hold_north"]["photo"]["mount"]["roll_demand"] == 25.0
    assert not v.errors
