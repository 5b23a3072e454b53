"""Ctrl-C and SIGTERM outside a flight (issue 18): planning stops within a second, in one
line, exit 130, nothing written; files being put in place are finished first."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from flyplan import interrupts

REPO = Path(__file__).resolve().parents[1]
SITE = REPO / "configs" / "case1_spillway.yaml"
SETTLE_S = 1.0  # after the sign that planning has begun


def _catches_sigterm(pid: int) -> bool:
    """Whether the process has its SIGTERM handler (the command line's session is on)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))
    return False


def _interrupt(args: list[str], sig: int, ready) -> tuple[subprocess.CompletedProcess, float]:
    """Run fly-plan, send ``sig`` once ``ready(pid)`` holds and a second has passed (it is
    planning); (the result, seconds from the signal to its exit)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-m", "flyplan", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t_start = time.monotonic()
    while not ready(proc.pid):
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        assert time.monotonic() - t_start < 120, "fly-plan never began to plan"
        time.sleep(0.05)
    time.sleep(SETTLE_S)
    assert proc.poll() is None, f"fly-plan ended before the signal: {proc.stderr.read()}"
    t0 = time.monotonic()
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), \
        time.monotonic() - t0


def _written(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob("*")) if folder.exists() else []


def test_ctrl_c_during_plan_stops_at_once_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    r, took = _interrupt(["plan", str(SITE), "--out", str(out)], signal.SIGINT,
                         _catches_sigterm)
    assert r.returncode == 130, r.stderr[-2000:]
    assert took < 1.5, took
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "interrupted (Ctrl-C) during " in lines[0], lines
    assert "nothing was written" in lines[0]  # loading the site, or planning
    assert _written(out) == []


def test_sigterm_while_the_main_job_plans_stops_at_once_and_writes_nothing(tmp_path):
    out = tmp_path / "out"
    # The main job makes its folder once the site is loaded, just before it plans.
    r, took = _interrupt([str(SITE), "--out", str(out), "--rerun", "off"], signal.SIGTERM,
                         lambda pid: out.is_dir())
    assert r.returncode == 130, r.stderr[-2000:]
    assert took < 1.5, took
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and "interrupted (SIGTERM) during planning" in lines[0], lines
    assert _written(out) == []  # the folder it made, empty


def test_a_signal_while_files_are_put_in_place_waits_for_the_last_one(tmp_path):
    with interrupts.session():
        with pytest.raises(interrupts.Interrupted, match="files are complete"):
            with interrupts.committing():
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.1)  # the handler has run: it only noted the signal
                (tmp_path / "last").write_text("whole")
        assert (tmp_path / "last").read_text() == "whole"
        with pytest.raises(interrupts.Interrupted, match="SIGTERM"):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_without_the_command_line_session_nothing_changes():
    before = signal.getsignal(signal.SIGINT)
    with interrupts.computing(), interrupts.committing():
        assert signal.getsignal(signal.SIGINT) is before
