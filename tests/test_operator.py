"""Issue 19, the operator: keys in flight through a terminal (a pty), sorties with a
battery swap, and a restart (``--resume DIR``) that flies every photo exactly once."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import threading
import time

import pytest

from flyplan.actions.fly import plan_or_reuse
from tests.helpers import REPO, fly_plan, small_demo, wait_for



class Pilot:
    """fly-plan with a terminal for stdin (os.openpty): keys in, stderr lines out."""

    def __init__(self, *args):
        self.master, slave = os.openpty()
        self.proc = subprocess.Popen([sys.executable, "-m", "flyplan", *map(str, args)],
                                     cwd=REPO, stdin=slave, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        os.close(slave)
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.proc.stderr:
            self.lines.append(line.rstrip("\n"))

    def key(self, k: str) -> None:
        os.write(self.master, k.encode())

    def said(self, text: str, timeout_s: float = 60) -> str:
        wait_for(lambda: any(text in x for x in self.lines), timeout_s, repr(text))
        return next(x for x in self.lines if text in x)

    def finish(self, timeout_s: float = 120) -> int:
        rc = self.proc.wait(timeout=timeout_s)
        self._t.join(timeout=5)
        os.close(self.master)
        return rc


def _planned(tmp_path, **vehicle):
    from mission.site import load_site
    site = small_demo(tmp_path, vehicle={"autopilot": "px4", "cruise_speed_m_s": 5,
                                         **vehicle})
    out = tmp_path / "out"
    out.mkdir()
    plan_or_reuse(load_site(site), out)
    return site, out


def _photos(out):
    return [json.loads(x) for x in (out / "flight" / "captures.jsonl").read_text()
            .splitlines()]


def _each_photo_once(out, site):
    """Every planned photo taken once, each where the plan put it (matched in order)."""
    r = fly_plan("rescore", out / "flight" / "captures.jsonl", "--site", site, "--json",
                 "--out", out / "rescore-all")
    assert r.returncode == 0, r.stderr
    doc = json.loads(r.stdout)
    caps = _photos(out)
    assert len({c["image_index"] for c in caps}) == len(caps)
    assert doc["photos_taken"] == doc["photos_planned"] == len(caps)
    assert all(p["position_error_m"] < 3.0 for p in doc["photos"]), doc["photos"]
    return doc


@pytest.mark.slow  # flies the demo twice
def test_keys_pause_resume_rtl_then_resume_after_a_restart(tmp_path):
    site, out = _planned(tmp_path, battery_minutes=20)
    pilot = Pilot(site, "--out", out, "--rerun", "off", "--speedup", "15")
    pilot.said("keys: p pause")
    wait_for(lambda: len(_photos(out)) >= 2, 90, "two photos")
    pilot.key("p")
    assert "AUTO.LOITER" in pilot.said("p: hold - the vehicle reports mode")
    held = len(_photos(out))
    time.sleep(1.5)
    assert len(_photos(out)) <= held + 1  # held (a photo already due may still come)
    pilot.key("r")
    assert "AUTO.MISSION" in pilot.said("r: resume - the vehicle reports mode")
    n = len(_photos(out))
    wait_for(lambda: len(_photos(out)) >= n + 2, 90, "two more photos")
    pilot.key("h")
    assert "AUTO.RTL" in pilot.said("h: rtl - the vehicle reports mode")
    assert pilot.finish() == 130, pilot.lines[-5:]
    err = [x for x in pilot.lines if x.startswith("fly-plan: error")]
    assert len(err) == 1 and "the pilot commanded RTL" in err[0] and "--resume" in err[0]
    taken = len(_photos(out))
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    assert [e["action"] for e in events if e["kind"] == "key"] == ["hold", "resume", "rtl"]
    # fly-plan again, on from the first photo not taken (no terminal: no questions)
    r = fly_plan("fly", site, "--resume", out, "--rerun", "off", "--speedup", "40", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    doc = _each_photo_once(out, site)
    assert doc["photos_taken"] > taken
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    assert any(e["kind"] == "resume" and e["photos_taken"] == taken for e in events)


@pytest.mark.slow  # flies three sorties
def test_sorties_with_a_battery_swap_and_a_restart_take_every_photo_once(tmp_path):
    """Three sorties: the pilot swaps the pack after the first (Enter), stops at the next
    swap (q), and fly-plan, started again with --resume, flies the rest."""
    site, out = _planned(tmp_path, battery_minutes=2.5)
    report = json.loads((out / "report.json").read_text())
    assert report["plans"]["optimized"]["mission"]["sorties"] == 3
    pilot = Pilot(site, "--out", out, "--rerun", "off", "--speedup", "40")
    pilot.said("sortie 1 landed: battery swapped? press Enter", 120)
    first = len(_photos(out))
    pilot.key("\n")
    pilot.said("sortie 2 landed: battery swapped?", 120)
    second = len(_photos(out))
    pilot.key("q")
    assert pilot.finish() == 130, pilot.lines[-5:]
    assert 0 < first < second < report["plans"]["optimized"]["n_images"]
    events = [json.loads(x) for x in (out / "flight" / "events.jsonl").read_text().splitlines()]
    level = [e for e in events if e["kind"] == "battery_level"]
    assert len(level) == 1 and level[0]["battery_percent"] >= 95  # the new pack, checked
    r = fly_plan("fly", site, "--resume", out, "--rerun", "off", "--speedup", "40", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    _each_photo_once(out, site)
    shutil.rmtree(out / "rescore-all")


def test_a_real_vehicle_is_armed_only_once_the_pilot_says_yes(tmp_path):
    """--connect on a terminal: the plan, sortie, time and battery, then the question; a
    'no' leaves the vehicle disarmed on the ground (exit 130, the rest resumable)."""
    import yaml
    from tests.helpers import start_vehicle
    site, out = _planned(tmp_path, battery_minutes=20)
    lon, lat = yaml.safe_load(site.read_text())["roi"]["polygon_lonlat_deg"][0]
    v = start_vehicle(home_lat_deg=lat, home_lon_deg=lon, home_alt_amsl_m=1460.0,
                      speedup=20.0)
    try:
        pilot = Pilot(site, "--out", out, "--rerun", "off", "--connect",
                      f"udpin://0.0.0.0:{v.cfg.api_port}")
        q = pilot.said("ready to arm: sortie 1/1", 90)
        assert "18 photos" in q and " min " in q and "battery 100 %" in q, q
        assert len(v.missions[0]) > 0 and not v.armed  # uploaded, not armed
        pilot.key("n")
        assert pilot.finish() == 130
        assert not v.armed and v.landed
    finally:
        v.stop()
    err = [x for x in pilot.lines if x.startswith("fly-plan: error")]
    assert len(err) == 1 and "on the ground, disarmed" in err[0] and "--resume" in err[0]
