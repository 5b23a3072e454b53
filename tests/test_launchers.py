"""Launchers for real PX4 / ArduPilot SITL: found or a clear message (fake binaries here)."""

import os
import stat
import subprocess
import sys

import pytest

from sitl.launchers import LauncherNotFound, ardupilot_spec, launch, px4_spec
from tests.helpers import REPO


def fake_binary(path, record):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"#!/bin/sh\necho \"$@\" > {record}\nenv | grep ^PX4_ >> {record}\n")
    path.chmod(path.stat().st_mode | stat.S_IEXEC)


def test_not_found_says_what_to_do(monkeypatch, tmp_path):
    monkeypatch.delenv("PX4_DIR", raising=False)
    monkeypatch.delenv("ARDUPILOT_DIR", raising=False)
    monkeypatch.setenv("FLYPLAN_TOOLS", str(tmp_path / "no-tools"))
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(LauncherNotFound, match="PX4_DIR"):
        px4_spec((47.0, 8.0, 500.0))
    with pytest.raises(LauncherNotFound, match="ARDUPILOT_DIR"):
        ardupilot_spec((47.0, 8.0, 500.0))
    r = subprocess.run([sys.executable, "-m", "flyplan", "sitl", "--real", "--autopilot",
                        "ardupilot"], capture_output=True, text=True, cwd=REPO,
                       env={**os.environ, "PATH": str(tmp_path),
                            "FLYPLAN_TOOLS": str(tmp_path / "no-tools")})
    assert r.returncode == 2 and "ArduCopter SITL not found" in r.stderr


def test_px4_sih_launch_with_home(monkeypatch, tmp_path):
    record = tmp_path / "args.txt"
    fake_binary(tmp_path / "px4" / "build" / "px4_sitl_default" / "bin" / "px4", record)
    (tmp_path / "px4" / "build" / "px4_sitl_default" / "etc").mkdir()
    monkeypatch.setenv("PX4_DIR", str(tmp_path / "px4"))
    proc, spec = launch("px4", (40.27, -111.63, 1400.0), speedup=4)
    proc.wait(timeout=10)
    text = record.read_text()
    assert "-d" in text and "PX4_SYS_AUTOSTART=10040" in text
    assert "PX4_HOME_LAT=40.27" in text and "PX4_SIM_SPEED_FACTOR=4" in text
    assert spec.connect_url == "udpin://0.0.0.0:14540"


def test_ardupilot_launch_with_home(monkeypatch, tmp_path):
    record = tmp_path / "args.txt"
    fake_binary(tmp_path / "ap" / "build" / "sitl" / "bin" / "arducopter", record)
    monkeypatch.setenv("ARDUPILOT_DIR", str(tmp_path / "ap"))
    proc, spec = launch("ardupilot", (40.27, -111.63, 1400.0), speedup=10)
    proc.wait(timeout=10)
    text = record.read_text()
    assert "--home 40.27000000,-111.63000000,1400.00,0" in text and "--speedup 10" in text
    assert spec.connect_url == "tcpout://127.0.0.1:5760"
