"""Launchers for real PX4 SITL (SIH quadcopter, no Gazebo) and ArduCopter SITL.

They are found through ``PX4_DIR`` / ``ARDUPILOT_DIR`` (a source tree that has been
built) or on ``PATH`` (``px4``, ``arducopter``); where neither is there, a clear
:class:`LauncherNotFound` says what to install or set. Ports are the autopilots' own:
PX4 SITL sends MAVLink to 127.0.0.1:14540 (API) and 14550 (ground station); ArduCopter
SITL serves MAVLink on TCP 5760 (``tcpout://127.0.0.1:5760``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

from sitl.errors import SitlError


class LauncherNotFound(SitlError, FileNotFoundError):
    """The autopilot's SITL binary is not installed here."""


@dataclass(frozen=True)
class LaunchSpec:
    """What to run: argv, extra environment, working folder, and where to connect."""

    argv: tuple[str, ...]
    env: dict
    cwd: str
    connect_url: str


def px4_spec(home: tuple[float, float, float], speedup: float = 1.0) -> LaunchSpec:
    """PX4 SITL with the SIH quadcopter (``sihsim_quadx``, autostart 10040)."""
    root = os.environ.get("PX4_DIR")
    binary = None
    if root:
        cand = Path(root) / "build" / "px4_sitl_default" / "bin" / "px4"
        binary = cand if cand.is_file() else None
    if binary is None and shutil.which("px4"):
        binary = Path(shutil.which("px4"))
    if binary is None:
        raise LauncherNotFound(
            "PX4 SITL not found: build PX4-Autopilot ('make px4_sitl') and set PX4_DIR to "
            "its folder, or put 'px4' on PATH; the built-in simulator needs neither "
            "(fly-plan sitl)")
    build = binary.parent.parent
    env = {"PX4_SYS_AUTOSTART": "10040", "PX4_SIMULATOR": "sihsim",
           "PX4_HOME_LAT": f"{home[0]:.8f}", "PX4_HOME_LON": f"{home[1]:.8f}",
           "PX4_HOME_ALT": f"{home[2]:.2f}", "PX4_SIM_SPEED_FACTOR": f"{speedup:g}"}
    etc = build / "etc"
    argv = (str(binary), "-d", str(etc)) if etc.is_dir() else (str(binary), "-d")
    return LaunchSpec(argv, env, str(build), "udpin://0.0.0.0:14540")


def ardupilot_spec(home: tuple[float, float, float], speedup: float = 1.0) -> LaunchSpec:
    """ArduCopter SITL (quad model) at ``home``, serving MAVLink on TCP 5760."""
    root = os.environ.get("ARDUPILOT_DIR")
    binary = None
    defaults = None
    if root:
        cand = Path(root) / "build" / "sitl" / "bin" / "arducopter"
        binary = cand if cand.is_file() else None
        parm = Path(root) / "Tools" / "autotest" / "default_params" / "copter.parm"
        defaults = parm if parm.is_file() else None
    if binary is None and shutil.which("arducopter"):
        binary = Path(shutil.which("arducopter"))
    if binary is None:
        raise LauncherNotFound(
            "ArduCopter SITL not found: build ArduPilot ('./waf configure --board sitl && "
            "./waf copter') and set ARDUPILOT_DIR, or put 'arducopter' on PATH; the built-in "
            "simulator needs neither (fly-plan sitl --autopilot ardupilot)")
    argv = [str(binary), "--model", "+", "--speedup", f"{speedup:g}", "-I0",
            "--home", f"{home[0]:.8f},{home[1]:.8f},{home[2]:.2f},0"]
    if defaults is not None:
        argv += ["--defaults", str(defaults)]
    return LaunchSpec(tuple(argv), {}, str(binary.parent), "tcpout://127.0.0.1:5760")


def launch(autopilot: str, home: tuple[float, float, float], speedup: float = 1.0,
           log_path: str | None = None) -> tuple[subprocess.Popen, LaunchSpec]:
    """Start the real SITL; returns the process and its spec (``connect_url``)."""
    spec = px4_spec(home, speedup) if autopilot == "px4" else ardupilot_spec(home, speedup)
    out = open(log_path, "wb") if log_path else subprocess.DEVNULL
    proc = subprocess.Popen(spec.argv, cwd=spec.cwd, env={**os.environ, **spec.env},
                            stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)
    return proc, spec
