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
