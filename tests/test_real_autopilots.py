"""The demo mission flown end to end on REAL PX4 SIH and REAL ArduCopter SITL.

The autopilots come from ``../shared/tools`` (skipped with a reason where absent); each
flight runs in its own network namespace with a private /tmp (PX4 takes fixed ports and a
lock in /tmp), so tests and other users can fly at once. Every photo is counted from the
autopilot's OWN log (ULog ``camera_capture``, DataFlash ``CAM``), downloaded over MAVLink
after landing.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from sitl.launchers import PX4_CAMERA_GIMBAL, can_isolate, isolated_argv, tools_dir
from tests.conftest import REPO
from tests.helpers import copy_plan, small_demo

TOOLS = (REPO.parent / "shared" / "tools").resolve()  # as tools_dir(): links under /tmp vanish in the namespace


def _need(kind: str) -> None:
    exe = TOOLS / ("px4-sitl/bin/px4" if kind == "px4" else "ardupilot-sitl/arducopter")
    if not exe.is_file():
        pytest.skip(f"{exe} is absent: the real {kind} SITL is not installed here")
    why = can_isolate()
    if why:
        pytest.skip(f"cannot isolate a real SITL: {why}")
    assert tools_dir() == TOOLS


def _plan(tmp, **changes):
    """The demo site, planned here (outside the namespace) so that the flight re-uses it."""
    from mission.site import load_site
    from flyplan.actions.fly import plan_or_reuse
    site = small_demo(tmp, **changes)
    out = tmp / "out"
    out.mkdir(parents=True, exist_ok=True)
    plan_or_reuse(load_site(site), out)
    return site, out


# Speed-ups of the real SITLs: ArduCopter flew the demo at 10 on this 2-core machine
# (every photo, its upload's duplicate requests answered: issue 14 item 6); PX4's
# lockstep SIH at 5.
SPEEDUP = {"px4": 5, "ardupilot": 10}


def fly_real(tmp, kind: str, fly_args: list[str], sitl_args: list[str] = (),
             shell: str | None = None, timeout_s: float = 420):
    """Run ``fly-plan`` against a real SITL in a namespace; the CompletedProcess. With
    ``shell``, a sh script where FLY is the fly-plan command and PY python."""
    py = sys.executable
    fly = [py, "-m", "flyplan", "fly", "--connect", "{connect}", "--rerun", "off", "--yes",
           "--override", "fence", "--override", "failsafe", *fly_args]
    cmd = ["sh", "-c", shell.replace("FLY", " ".join(fly)).replace("PY", py)] if shell \
        else fly
    inner = [py, "-m", "sitl.launchers", "--autopilot", kind, "--work", str(tmp / kind),
             "--speedup", str(SPEEDUP[kind]), *sitl_args, "--", *cmd]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(isolated_argv(inner, [tmp, REPO]), capture_output=True,
                          text=True, cwd=REPO, env=env, timeout=timeout_s)


def _one_line(r) -> str:
    return _err_line(r.stderr)


def _err_line(stderr: str) -> str:
    err = [x for x in stderr.splitlines() if x.startswith("fly-plan: error")]
    assert len(err) == 1 and "Traceback" not in stderr, stderr[-3000:]
    return err[0]


PX4_PARAMS = [f"--px4-param={k}={v}" for k, v in PX4_CAMERA_GIMBAL.items()]


@pytest.fixture(scope="module")
def px4_flight(tmp_path_factory):
    """The demo on PX4 SIH (camera + gimbal configured), then the SAME mission again."""
    _need("px4")
    tmp = tmp_path_factory.mktemp("px4")
    site, out = _plan(tmp)
    t0 = time.monotonic()
    # Item 2: the second upload is the mission PX4 has just flown ("finished").
    shell = (f"FLY {site} --out {out} --json > {tmp}/first.json && "
             f"FLY {site} --out {tmp}/again --no-log-download --json > {tmp}/again.json")
    copy_plan(out, tmp / "again")
    r = fly_real(tmp, "px4", [], PX4_PARAMS, shell=shell)
    return r, site, out, tmp, time.monotonic() - t0


@pytest.fixture(scope="module")
def ardupilot_flight(tmp_path_factory):
    """The demo on ArduCopter SITL with mount_camera.parm (servo gimbal + camera); before
    it, on the same vehicle, the no-camera drill (issue 14 item 10): CAM1_TYPE set to 0
    (what a default vehicle without the camera .parm reads), fly-plan refuses; with
    --set-params it sets CAM1_TYPE (read back) and asks for the restart that AP_Camera
    needs; the camera driver booted with the .parm, so the flight then goes on."""
    _need("ardupilot")
    tmp = tmp_path_factory.mktemp("ardupilot")
    site, out = _plan(tmp, vehicle={"autopilot": "ardupilot", "battery_minutes": 20})
    copy_plan(out, tmp / "nocam")
    copy_plan(out, tmp / "setp")
    t0 = time.monotonic()
    now = "PY -c 'import time; print(time.time())'"
    shell = (f"PY -m tests.mavparam {{connect}} CAM1_TYPE=0 > {tmp}/nocam.set; "
             f"{now} > {tmp}/nocam.t0; FLY {site} --out {tmp}/nocam 2> {tmp}/nocam.err; "
             f"echo $? > {tmp}/nocam.rc; {now} > {tmp}/nocam.t1; "
             f"FLY {site} --out {tmp}/setp --set-params 2> {tmp}/setp.err; "
             f"echo $? > {tmp}/setp.rc; FLY {site} --out {out} --json > {tmp}/first.json")
    r = fly_real(tmp, "ardupilot", [], shell=shell)
    return r, site, out, tmp, time.monotonic() - t0


def _flown(flight):
    r, site, out, tmp, wall = flight
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads((tmp / "first.json").read_text()), site, out, wall


def _check_flight(result, n_log_photos: int):
    planned = result["photos_planned"]
    assert planned > 0 and result["photos_taken"] == planned == n_log_photos
    # Every photo where and how the plan put it.
    for p in result["photos"]:
        assert p["position_error_m"] < 3.0, p
        assert p["azimuth_error_deg"] < 3.0 and p["elevation_error_deg"] < 3.0, p
    fc_p = result["planned"]["functional_coverage"]
    assert result["executed"]["functional_coverage"] > fc_p - 0.02


def _check_log_equals_record(result, site, out):
    log = result["autopilot_log"]
    d = log["record_vs_log"]
    assert d["matched"] == result["photos_taken"]
    assert d["position_m_max"] < 0.5 and d["direction_deg_max"] < 1.0 and \
        d["elevation_deg_max"] < 1.0, d
    r = subprocess.run([sys.executable, "-m", "flyplan", "rescore", log["path"], "--site",
                        str(site), "--plan", str(out / "plan.json"), "--json", "--out",
                        str(out / "rescore-log")], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    assert abs(doc["executed"]["functional_coverage"]
               - result["executed"]["functional_coverage"]) <= 0.01


def _ulog_captures(path) -> int:
    from pyulog import ULog
    return len(ULog(str(path), ["camera_capture"]).get_dataset("camera_capture")
               .data["timestamp"])


def _dataflash_cams(path) -> int:
    from pymavlink import DFReader
    log = DFReader.DFReader_binary(str(path))
    n = 0
    while log.recv_match(type="CAM") is not None:
        n += 1
    return n


def test_px4_sih_flies_every_photo_of_the_demo(px4_flight):
    result, _, out, wall = _flown(px4_flight)
    log = result["autopilot_log"]
    assert log["path"].endswith(".ulg")
    _check_flight(result, _ulog_captures(log["path"]))
    assert wall < 300


def test_px4_flies_a_mission_it_has_already_flown(px4_flight):
    """Issue 14 item 2: PX4 keeps a flown mission 'finished'; fly-plan resets it to item 0."""
    r, _, _, tmp, _ = px4_flight
    assert r.returncode == 0, r.stderr[-3000:]
    again = json.loads((tmp / "again.json").read_text())
    assert again["photos_taken"] == again["photos_planned"] > 0


def test_px4_ulog_equals_the_flight_record(px4_flight):
    result, site, out, _ = _flown(px4_flight)
    _check_log_equals_record(result, site, out)


def test_ardupilot_flies_every_photo_of_the_demo(ardupilot_flight):
    result, _, out, wall = _flown(ardupilot_flight)
    log = result["autopilot_log"]
    assert log["path"].endswith(".bin")
    _check_flight(result, _dataflash_cams(log["path"]))
    assert wall < 300


def test_ardupilot_dataflash_equals_the_flight_record(ardupilot_flight):
    result, site, out, _ = _flown(ardupilot_flight)
    _check_log_equals_record(result, site, out)


# --- refusals: one line, non-zero exit, within 30 s, record kept -----------------------
def test_ardupilot_without_camera_is_refused_before_upload(ardupilot_flight):
    """Issue 14 item 10: CAM1_TYPE 0 -> one line before upload, exit 2, within 30 s, the
    record kept; the parameter is left as it was."""
    r, _, _, tmp, _ = ardupilot_flight
    assert (tmp / "nocam.set").read_text().strip() == "CAM1_TYPE=0", r.stderr[-3000:]
    assert int((tmp / "nocam.rc").read_text()) == 2
    line = _err_line((tmp / "nocam.err").read_text())
    assert "CAM1_TYPE is 0" in line and "nothing was uploaded" in line, line
    took = float((tmp / "nocam.t1").read_text()) - float((tmp / "nocam.t0").read_text())
    assert took < 30
    events = (tmp / "nocam" / "flight" / "events.jsonl").read_text()
    assert '"kind": "start"' in events and '"upload"' not in events


def test_ardupilot_set_params_sets_the_camera_and_reads_it_back(ardupilot_flight):
    """--set-params on the real ArduCopter: CAM1_TYPE set and read back; AP_Camera takes it
    at boot, so: one line asking for the restart, exit 2, nothing uploaded."""
    _, _, _, tmp, _ = ardupilot_flight
    assert int((tmp / "setp.rc").read_text()) == 2
    line = _err_line((tmp / "setp.err").read_text())
    assert "parameters set (CAM1_TYPE is 0" in line and "restart the vehicle" in line, line
    events = (tmp / "setp" / "flight" / "events.jsonl").read_text()
    assert "CAM1_TYPE set to 1 (read back)" in events and '"upload"' not in events


def test_px4_without_camera_trigger_is_refused_before_upload(tmp_path):
    """Stock PX4 SITL: TRIG_MODE 0 - a mission would fly and take no photo."""
    _need("px4")
    site, out = _plan(tmp_path)
    t0 = time.monotonic()
    r = fly_real(tmp_path, "px4", [str(site), "--out", str(out)], timeout_s=120)
    took = time.monotonic() - t0
    assert r.returncode == 2
    line = _one_line(r)
    assert "TRIG_MODE is 0, needs 1" in line and "nothing was uploaded" in line, line
    assert took < 45
    assert (out / "flight" / "events.jsonl").exists()
