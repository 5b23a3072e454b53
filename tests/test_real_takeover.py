"""Issue 25 items 1-2 on the REAL autopilots: someone else takes the vehicle while fly-plan
flies the demo, then the vehicle is power-cycled (a battery swap) and ``--resume`` flies
the photos left.

A second ground station (``tests.second_gcs``) on another MAVLink port of the same SITL
(ArduCopter: SERIAL1, tcp 5762; PX4: its GCS link, udp 14550 / 18570) watches the photos
and, at photo N, switches the mode as a pilot or another console would, or makes the
autopilot's own failsafe fire (the simulated battery goes low). fly-plan must then command
nothing more, follow the vehicle down, fetch its log, re-score, say who took it and exit 4
with the ``--resume`` command; after the restart that command flies every photo left, once.

Each scenario is one namespace (``sitl.launchers`` once per power cycle, same --work: the
vehicle's eeprom / parameters persist as on a real one). Measured on this 2-core machine:
ArduCopter (speed-up 10) 33 + 32 + 45 s for its three boots, 120 s with the planning, in
the default suite; PX4 SIH (speed-up 5) 67 + 79 + 114 s, most of it the three ULog
downloads (34-53 MB each), so it runs only with FLYPLAN_REAL_LONG=1.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from mission.flight.takeover import vehicle_mode_name
from sitl.launchers import PX4_CAMERA_GIMBAL, isolated_argv
from tests.conftest import REPO
from tests.test_real_autopilots import SPEEDUP, _need, _plan

LONG = os.environ.get("FLYPLAN_REAL_LONG") == "1"
SECOND_GCS = {"ardupilot": "tcpout://127.0.0.1:5762",  # SITL SERIAL1 (MAVLink 2)
              "px4": "udpin://0.0.0.0:14550"}  # PX4 SITL's GCS link sends here
PX4_PARAMS = [f"--px4-param={k}={v}" for k, v in PX4_CAMERA_GIMBAL.items()]


def _boots(tmp, kind: str, boots: list[str], sitl_args=(), timeout_s: float = 600):
    """Power-cycle the real SITL once per entry of ``boots`` (a sh script run while it is
    up; FLY: fly-plan's command, PY: python, GCS: the second ground station, CONNECT:
    fly-plan's URL), all in one network namespace and one --work folder. Each boot's
    start and end times go to tmp/boot<i>.t. The CompletedProcess."""
    py = sys.executable
    fly = (f"{py} -m flyplan fly --connect \"$1\" --rerun off --yes --override fence "
           f"--override failsafe")
    gcs = f"{py} -m tests.second_gcs {SECOND_GCS[kind]}"
    lines = ["set -u"]
    for i, body in enumerate(boots):
        script = tmp / f"boot{i}.sh"
        script.write_text(body.replace("FLY", fly).replace("GCS", gcs).replace("PY", py)
                          .replace("CONNECT", '"$1"') + "\n")
        lines.append(f"{py} -c 'import time; print(time.time())' > {tmp}/boot{i}.t0")
        lines.append(f"{py} -m sitl.launchers --autopilot {kind} --work {tmp / kind} "
                     f"--speedup {SPEEDUP[kind]} {' '.join(sitl_args)} -- sh {script} "
                     f"{{connect}} > {tmp}/boot{i}.out 2> {tmp}/boot{i}.err")
        lines.append(f"echo $? > {tmp}/boot{i}.rc")
        lines.append(f"{py} -c 'import time; print(time.time())' > {tmp}/boot{i}.t1")
    (tmp / "boots.sh").write_text("\n".join(lines) + "\n")
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(isolated_argv(["sh", str(tmp / "boots.sh")], [tmp, REPO]),
                          capture_output=True, text=True, cwd=REPO, env=env,
                          timeout=timeout_s)


def _wall(tmp, i: int) -> float:
    return float((tmp / f"boot{i}.t1").read_text()) - float((tmp / f"boot{i}.t0").read_text())


def _jsonl(path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.strip()]


def _events(out) -> list[dict]:
    return _jsonl(out / "flight" / "events.jsonl")


def _runs(events: list[dict]) -> list[list[dict]]:
    """The record's events cut into runs (a --resume run begins with "resume")."""
    runs: list[list[dict]] = [[]]
    for e in events:
        if e["kind"] == "resume":
            runs.append([])
        runs[-1].append(e)
    return runs


def _after_takeover(run: list[dict]) -> list[dict]:
    i = next(k for k, e in enumerate(run) if e["kind"] == "takeover")
    return run[i:]


def _arms(events: list[dict]) -> list[dict]:
    """The disarmed -> armed transitions among ``events``' "mode" events."""
    modes = [e for e in events if e["kind"] == "mode"]
    return [b for a, b in zip(modes, modes[1:]) if b["armed"] and not a["armed"]]


def _dataflash(path, types=("MODE", "ARM", "EV")) -> list:
    from pymavlink import DFReader
    log = DFReader.DFReader_binary(str(path))
    out = []
    while (m := log.recv_match(type=list(types))) is not None:
        out.append(m)
    return out


def _takeover_lines(err: str, site, out) -> tuple[str, str]:
    """(the console's TAKEN OVER line, the last line); one error line, no traceback."""
    lines = err.strip().splitlines()
    assert "Traceback" not in err, err[-3000:]
    took = [x for x in lines if x.startswith("TAKEN OVER: ")]
    assert len(took) == 1, err[-3000:]
    last = lines[-1]
    assert last.startswith("fly-plan: error: ") and \
        last.endswith(f"fly-plan fly {site} --resume {out}"), last
    assert sum(x.startswith("fly-plan: error") for x in lines) == 1
    return took[0], last


# --- ArduCopter: a second ground station, then the battery failsafe, then the rest ------
@pytest.fixture(scope="module")
def copter(tmp_path_factory):
    """One ArduCopter SITL, power-cycled twice (same eeprom, as a battery swap does):

    0. fly-plan flies the demo; at photo 3 a second ground station on SERIAL1 holds the
       throttle stick at mid (RC override: the SITL's throttle sits at 1000 without a
       transmitter, and LOITER would then descend), switches to LOITER and, 3 s later, to
       LAND;
    1. restart, ``--resume``, with BATT_FS_LOW_ACT 2 (RTL) and BATT_LOW_VOLT 11.5 set
       before it: at photo 3 of that run the second station sets SIM_BATT_VOLTAGE 11.4
       (the simulated pack sags, as ArduPilot's own autotest does it): the autopilot's
       battery failsafe returns the vehicle;
    2. restart with a fresh pack (SIM_BATT_VOLTAGE 12.6), ``--resume`` flies the rest.
    """
    _need("ardupilot")
    tmp = tmp_path_factory.mktemp("copter")
    site, out = _plan(tmp, vehicle={"autopilot": "ardupilot", "battery_minutes": 20})
    T, keep = tmp, f"cp {out}/flight/rescore.json"
    boots = [
        f"GCS --log {T}/gcs0.jsonl --at-photo 3 rc:3=1500 mode:LOITER sleep:3 mode:LAND "
        f"> {T}/gcs0.out 2>&1 &\n"
        f"FLY {site} --out {out} > {T}/fly0.out 2> {T}/fly0.err; echo $? > {T}/fly0.rc\n"
        f"wait; {keep} {T}/rescore0.json",
        f"PY -m tests.mavparam CONNECT BATT_FS_LOW_ACT=2 BATT_LOW_VOLT=11.5 "
        f"> {T}/param1.out\n"
        f"GCS --log {T}/gcs1.jsonl --at-photo 3 param:SIM_BATT_VOLTAGE=11.4 "
        f"> {T}/gcs1.out 2>&1 &\n"
        f"FLY {site} --resume {out} > {T}/fly1.out 2> {T}/fly1.err; echo $? > {T}/fly1.rc\n"
        f"wait; {keep} {T}/rescore1.json",
        f"PY -m tests.mavparam CONNECT SIM_BATT_VOLTAGE=12.6 > {T}/param2.out\n"
        f"FLY {site} --resume {out} > {T}/fly2.out 2> {T}/fly2.err; echo $? > {T}/fly2.rc",
    ]
    r = _boots(tmp, "ardupilot", boots)
    walls = [_wall(tmp, i) for i in range(len(boots)) if (tmp / f"boot{i}.t1").exists()]
    print(f"ArduCopter boots (s): {[round(w, 1) for w in walls]}")
    return r, site, out, tmp, walls


def _rc(tmp, name: str) -> int:
    return int((tmp / f"{name}.rc").read_text())


def test_copter_a_second_ground_station_takes_over(copter):
    """Boot 0: the second station's LOITER at photo 3 is a take-over by "the pilot or
    another ground station": exit 4, nothing commanded after it (the autopilot's own
    DataFlash log: no arming, only the station's LOITER and LAND), log downloaded,
    rescore.json's interruption, the --resume command last. ~35 s here."""
    r, site, out, tmp, walls = copter
    assert _rc(tmp, "fly0") == 4, r.stderr[-2000:] + (tmp / "fly0.err").read_text()[-3000:]
    took, last = _takeover_lines((tmp / "fly0.err").read_text(), site, out)
    assert took.startswith("TAKEN OVER: the pilot or another ground station took the "
                           "vehicle in sortie 1/1 after "), took
    assert ": mode LOITER - the autopilot gave no reason" in took and \
        took.endswith("fly-plan commands nothing more"), took
    assert "it landed and disarmed" in last
    gcs = _jsonl(tmp / "gcs0.jsonl")
    acks = [e for e in gcs if e["kind"] == "step_done" and e["what"].startswith("mode:")]
    assert [(e["what"], e["result"]) for e in acks] == [("mode:LOITER", 0), ("mode:LAND", 0)]
    at = next(e for e in gcs if e["kind"] == "at_photo")
    assert at["photos"] == 3 and at["armed"] and at["custom_mode"] == 3  # in AUTO

    run = _runs(_events(out))[0]
    after = _after_takeover(run)
    assert sum(e["kind"] == "takeover" for e in run) == 1
    assert _arms(after) == []
    modes = {e["custom_mode"] for e in after if e["kind"] == "mode"}
    assert modes <= {5, 9}, modes  # LOITER, LAND: the second station's only
    logs = [e for e in after if e["kind"] == "log"]
    assert len(logs) == 1, logs
    binlog = out / "flight" / logs[0]["text"].rsplit(" to ", 1)[1]
    assert binlog.suffix == ".bin" and binlog.stat().st_size > 0
    # The autopilot's own account: from the LOITER on, the modes were set by a ground
    # station's command (ModeReason GCS_COMMAND = 2) and it was never armed again.
    df = _dataflash(binlog)
    i = next(k for k, m in enumerate(df) if m.get_type() == "MODE" and m.Mode == 5)
    assert [(m.Mode, m.Rsn) for m in df[i:] if m.get_type() == "MODE"] == [(5, 2), (9, 2)]
    assert not [m for m in df[i:] if (m.get_type() == "ARM" and m.ArmState) or
                (m.get_type() == "EV" and m.Id == 10)]  # LogEvent::ARMED

    doc = json.loads((tmp / "rescore0.json").read_text())
    it = doc["interruption"]
    assert it["by"] == "the pilot or another ground station" and it["mode"] == "LOITER"
    assert it["photos_taken"] == doc["photos_taken"] >= 3 and it["photos_left"] > 0
    assert it["photos_taken"] + it["photos_left"] == doc["photos_planned"]
    assert it["resume_command"] == f"fly-plan fly {site} --resume {out}"
    assert doc["autopilot_log"]["path"] == str(binlog)


def test_copter_battery_failsafe_is_the_autopilots_with_its_reason(copter):
    """Boot 1 (power-cycled, --resume): the simulated pack sags below BATT_LOW_VOLT; the
    autopilot's battery failsafe (BATT_FS_LOW_ACT 2) switches to RTL and says why in a
    WARNING STATUSTEXT: fly-plan names the autopilot, quotes it, never re-arms. ~32 s."""
    r, site, out, tmp, walls = copter
    assert (tmp / "param1.out").read_text().split() == ["BATT_FS_LOW_ACT=2",
                                                        "BATT_LOW_VOLT=11.5"]
    assert _rc(tmp, "fly1") == 4, r.stderr[-2000:] + (tmp / "fly1.err").read_text()[-3000:]
    took, last = _takeover_lines((tmp / "fly1.err").read_text(), site, out)
    assert took.startswith("TAKEN OVER: the autopilot (a failsafe) took the vehicle"), took
    assert ": mode RTL - Battery 1 is low 11." in took, took
    gcs = _jsonl(tmp / "gcs1.jsonl")
    said = [e for e in gcs if e["kind"] == "statustext" and e["text"].startswith("Battery")]
    assert said and said[0]["severity"] == 4, gcs  # MAV_SEVERITY_WARNING
    assert said[0]["text"] in took

    run = _runs(_events(out))[1]
    assert run[0]["kind"] == "resume"
    after = _after_takeover(run)
    assert _arms(after) == []
    assert {e["custom_mode"] for e in after if e["kind"] == "mode"} == {6}  # RTL only
    doc = json.loads((tmp / "rescore1.json").read_text())
    it = doc["interruption"]
    assert it["by"] == "the autopilot (a failsafe)" and it["mode"] == "RTL"
    assert it["reason"].startswith("Battery 1 is low") and it["photos_left"] > 0
    binlog = doc["autopilot_log"]["path"]
    df = _dataflash(binlog)
    i = next(k for k, m in enumerate(df) if m.get_type() == "MODE" and m.Mode == 6)
    assert df[i].Rsn == 4  # ModeReason::BATTERY_FAILSAFE
    assert not [m for m in df[i:] if (m.get_type() == "ARM" and m.ArmState) or
                (m.get_type() == "EV" and m.Id == 10)]
    # this run's log against this run's photos (the resumed run's, not the plan's first)
    before = json.loads((tmp / "rescore0.json").read_text())["photos_taken"]
    d = doc["autopilot_log"]["record_vs_log"]
    assert d["matched"] == doc["photos_taken"] - before and d["position_m_max"] < 0.5, d


def test_copter_resume_after_the_restart_flies_every_photo_left_once(copter):
    """Boot 2 (a fresh pack): --resume flies the rest; every planned photo once across the
    three runs; rescore.json covers them all; the vehicle's log matches this run's. ~45 s."""
    r, site, out, tmp, walls = copter
    assert _rc(tmp, "fly2") == 0, r.stderr[-2000:] + (tmp / "fly2.err").read_text()[-3000:]
    doc = json.loads((out / "flight" / "rescore.json").read_text())
    idx = [c["image_index"] for c in _jsonl(out / "flight" / "captures.jsonl")]
    assert idx == sorted(set(idx)) and len(idx) == doc["photos_planned"] == doc["photos_taken"]
    assert "interruption" not in doc
    before = json.loads((tmp / "rescore1.json").read_text())["photos_taken"]
    log = doc["autopilot_log"]
    assert log["photos_taken"] == len(idx) - before
    d = log["record_vs_log"]
    assert d["matched"] == len(idx) - before and d["position_m_max"] < 0.5, d
    assert d["direction_deg_max"] < 1.0, d  # near nadir the azimuth turns with any lean
    runs = _runs(_events(out))
    assert [sum(e["kind"] == "takeover" for e in x) for x in runs] == [1, 1, 0]


# --- PX4 SIH: the same drill; longer (its ULog download alone takes ~45 s here) -------
PX4_HOLD, PX4_LAND = (4 << 16) | (3 << 24), (4 << 16) | (6 << 24)


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    """One PX4 SIH (camera and gimbal configured, SYS_FAILURE_EN 1), power-cycled twice:

    0. at photo 3 the second ground station (PX4's GCS link, udp 14550) switches to Hold
       and, 3 s later, to Land;
    1. restart, ``--resume``: at photo 3 of that run it injects a battery failure
       (MAV_CMD_INJECT_FAILURE, FAILURE_UNIT_SYSTEM_BATTERY, FAILURE_TYPE_OFF: PX4's
       battery simulator reads the pack empty): PX4's own failsafe holds, then lands;
    2. restart, ``--resume`` flies the rest.
    """
    if not LONG:
        pytest.skip("the PX4 take-over drill takes ~4.5 min (three flights, three ULog "
                    "downloads): set FLYPLAN_REAL_LONG=1 to run it")
    _need("px4")
    tmp = tmp_path_factory.mktemp("px4")
    site, out = _plan(tmp)
    T, keep = tmp, f"cp {out}/flight/rescore.json"
    boots = [
        f"GCS --log {T}/gcs0.jsonl --at-photo 3 mode:Hold sleep:3 mode:Land "
        f"> {T}/gcs0.out 2>&1 &\n"
        f"FLY {site} --out {out} > {T}/fly0.out 2> {T}/fly0.err; echo $? > {T}/fly0.rc\n"
        f"wait; {keep} {T}/rescore0.json",
        f"GCS --log {T}/gcs1.jsonl --at-photo 3 inject:battery:off > {T}/gcs1.out 2>&1 &\n"
        f"FLY {site} --resume {out} > {T}/fly1.out 2> {T}/fly1.err; echo $? > {T}/fly1.rc\n"
        f"wait; {keep} {T}/rescore1.json",
        f"FLY {site} --resume {out} > {T}/fly2.out 2> {T}/fly2.err; echo $? > {T}/fly2.rc",
    ]
    r = _boots(tmp, "px4", boots, PX4_PARAMS + ["--px4-param=SYS_FAILURE_EN=1"])
    walls = [_wall(tmp, i) for i in range(len(boots)) if (tmp / f"boot{i}.t1").exists()]
    print(f"PX4 boots (s): {[round(w, 1) for w in walls]}")
    return r, site, out, tmp, walls


def test_px4_a_second_ground_station_holds_then_lands_it(px4):
    """Boot 0 (~65 s): Hold from the second station is the pilot's or a station's."""
    r, site, out, tmp, walls = px4
    assert _rc(tmp, "fly0") == 4, r.stderr[-2000:] + (tmp / "fly0.err").read_text()[-3000:]
    took, last = _takeover_lines((tmp / "fly0.err").read_text(), site, out)
    assert took.startswith("TAKEN OVER: the pilot or another ground station took the "
                           "vehicle"), took
    assert ": mode Hold - the autopilot gave no reason" in took, took
    gcs = _jsonl(tmp / "gcs0.jsonl")
    done = [(e["what"], e["result"]) for e in gcs if e["kind"] == "step_done"]
    assert done == [("mode:Hold", 0), ("mode:Land", 0)], done
    run = _runs(_events(out))[0]
    after = _after_takeover(run)
    assert _arms(after) == []
    assert {e["custom_mode"] for e in after if e["kind"] == "mode"} <= {PX4_HOLD, PX4_LAND}
    names = [vehicle_mode_name(True, e["custom_mode"]) for e in after if e["kind"] == "mode"]
    assert "Land" in names, names
    logs = [e for e in after if e["kind"] == "log"]
    assert len(logs) == 1 and logs[0]["text"].endswith(".ulg"), logs
    doc = json.loads((tmp / "rescore0.json").read_text())
    it = doc["interruption"]
    assert it["by"] == "the pilot or another ground station" and it["mode"] == "Hold"
    assert it["photos_left"] > 0 and it["resume_command"] == \
        f"fly-plan fly {site} --resume {out}"
    assert doc["autopilot_log"]["path"].endswith(".ulg")


def test_px4_battery_failure_injection_is_px4s_failsafe_with_its_reason(px4):
    """Boot 1 (~80 s): PX4's failsafe (its texts end in a tab on MAVLink) is quoted without
    the tab; this boot's ULog is the one downloaded."""
    r, site, out, tmp, walls = px4
    assert _rc(tmp, "fly1") == 4, r.stderr[-2000:] + (tmp / "fly1.err").read_text()[-3000:]
    took, last = _takeover_lines((tmp / "fly1.err").read_text(), site, out)
    assert took.startswith("TAKEN OVER: the autopilot (a failsafe) took the vehicle"), took
    assert ": mode Land - Low battery; Failsafe activated" in took and "\t" not in took, took
    gcs = _jsonl(tmp / "gcs1.jsonl")
    assert [(e["what"], e["result"]) for e in gcs if e["kind"] == "step_done"] == \
        [("inject:battery:off", 0)]
    run = _runs(_events(out))[1]
    said = [e["text"] for e in run if e["kind"] == "statustext" and e["severity"] <= 4]
    assert "Low battery\t" in said, said  # as PX4 sent it
    after = _after_takeover(run)
    assert _arms(after) == []
    doc = json.loads((tmp / "rescore1.json").read_text())
    it = doc["interruption"]
    assert it["by"] == "the autopilot (a failsafe)" and it["mode"] == "Land"
    assert it["reason"].startswith("Low battery") and it["photos_left"] > 0
    # this boot's ULog, not the one before (PX4 does not number its logs by age)
    before = json.loads((tmp / "rescore0.json").read_text())["photos_taken"]
    d = doc["autopilot_log"]["record_vs_log"]
    assert d["matched"] == doc["photos_taken"] - before and d["position_m_max"] < 0.5, d


def test_px4_resume_after_the_restart_flies_every_photo_left_once(px4):
    r, site, out, tmp, walls = px4
    assert _rc(tmp, "fly2") == 0, r.stderr[-2000:] + (tmp / "fly2.err").read_text()[-3000:]
    doc = json.loads((out / "flight" / "rescore.json").read_text())
    idx = [c["image_index"] for c in _jsonl(out / "flight" / "captures.jsonl")]
    assert idx == sorted(set(idx)) and len(idx) == doc["photos_planned"] == doc["photos_taken"]
    assert "interruption" not in doc
    before = json.loads((tmp / "rescore1.json").read_text())["photos_taken"]
    d = doc["autopilot_log"]["record_vs_log"]
    assert d["matched"] == len(idx) - before and d["position_m_max"] < 0.5, d
    runs = _runs(_events(out))
    assert [sum(e["kind"] == "takeover" for e in x) for x in runs] == [1, 1, 0]
    # each run's ULog kept beside the others (PX4 gave the newest id 0 every time here)
    names = [e["text"].rsplit(" to ", 1)[1] for x in runs for e in x if e["kind"] == "log"
             and e["text"].startswith("downloaded")]
    assert len(set(names)) == 3 and all((out / "flight" / n).is_file() for n in names), names
