"""Launchers for real PX4 SITL (SIH quadcopter, no Gazebo) and ArduCopter SITL.

They are found in the shared tools folder (``../shared/tools`` beside the repository, or
``FLYPLAN_TOOLS``: ``px4-sitl/`` and ``ardupilot-sitl/``), through ``PX4_DIR`` /
``ARDUPILOT_DIR`` (a source tree that has been built) or on ``PATH`` (``px4``,
``arducopter``); where none is there, a clear :class:`LauncherNotFound` says what to
install or set. Ports are the autopilots' own: PX4 SITL sends MAVLink to 127.0.0.1:14540
(API) and 14550 (ground station); ArduCopter SITL serves MAVLink on TCP 5760
(``tcpout://127.0.0.1:5760``), shifted by 10 per instance.

PX4 takes a lock and a socket in /tmp and fixed local UDP ports, so two PX4 instances 0
cannot share a machine: :func:`isolated_argv` wraps a command in its own network
namespace (loopback only) with a private /tmp (``unshare``, as root), and
``python -m sitl.launchers`` runs a SITL beside a command inside it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from sitl.errors import SitlError

REPO = Path(__file__).resolve().parent.parent
# What a default vehicle needs for a photo survey (the tools README): PX4's MAVLink camera
# trigger and gimbal v2; ArduPilot's are in ``mount_camera.parm``.
PX4_CAMERA_GIMBAL = {"TRIG_MODE": "1", "TRIG_INTERFACE": "3", "MNT_MODE_IN": "4",
                     "MNT_MODE_OUT": "0", "MNT_MIN_PITCH": "-90"}

# Run inside `unshare --net --mount`: loopback up, a tmpfs over /tmp, and the folders the
# command needs that live under /tmp bound back into it. Args: KEEP... -- CMD...
_NS_SCRIPT = r"""set -e
ip link set lo up
O=$(mktemp -d /dev/shm/flyplan-tmp.XXXXXX)
mount --make-rprivate /
mount --bind /tmp "$O"
mount -t tmpfs tmpfs /tmp
while [ "$1" != "--" ]; do
  case "$1" in /tmp/*) mkdir -p "$1"; mount --bind "$O${1#/tmp}" "$1";; esac
  shift
done
shift
umount "$O"; rmdir "$O"
exec "$@"
"""


class LauncherNotFound(SitlError, FileNotFoundError):
    """The autopilot's SITL binary is not installed here."""


@dataclass(frozen=True)
class LaunchSpec:
    """What to run: argv, extra environment, working folder, and where to connect."""

    argv: tuple[str, ...]
    env: dict
    cwd: str
    connect_url: str


def tools_dir() -> Path | None:
    """The shared real-autopilot folder (``FLYPLAN_TOOLS`` or ``../shared/tools``), if any."""
    env = os.environ.get("FLYPLAN_TOOLS")
    cand = Path(env) if env else REPO.parent / "shared" / "tools"
    # resolved: a link under /tmp (../shared beside a clone in /tmp) would vanish behind the
    # private /tmp of the isolated namespace
    return cand.resolve() if cand.is_dir() else None


def _px4_bin_dir(tools: Path, work: Path) -> Path:
    """PX4's module commands (px4-param, px4-commander, ...) are links to ``px4`` that it
    dispatches on argv[0]; a copy that lost its links has 3-byte text files instead, so
    the links are made again in ``work/bin``."""
    src = tools / "px4-sitl" / "bin"
    dst = work / "bin"
    dst.mkdir(parents=True, exist_ok=True)
    for f in src.iterdir():
        link = dst / f.name
        if link.is_symlink() or link.exists():
            continue
        if f.name == "px4":
            link.symlink_to(f)
        elif f.name.startswith("px4-") and f.suffix != ".sh":
            link.symlink_to("px4")
        else:
            link.symlink_to(f)
    return dst


def px4_spec(home: tuple[float, float, float], speedup: float = 1.0, work: Path | None = None,
             params: dict | None = None, offboard_port: int = 14540,
             gcs_port: int = 14550) -> LaunchSpec:
    """PX4 SITL with the SIH quadcopter (``sihsim_quadx``, autostart 10040).

    ``params``: PX4 parameters applied at boot (``PX4_PARAM_<NAME>``, rcS); ``work``: its
    working folder (log/, eeprom/, parameters.bson), needed for the shared tools build.
    """
    env = {"PX4_SYS_AUTOSTART": "10040", "PX4_SIMULATOR": "sihsim",
           "PX4_SIM_MODEL": "sihsim_quadx",
           "PX4_HOME_LAT": f"{home[0]:.8f}", "PX4_HOME_LON": f"{home[1]:.8f}",
           "PX4_HOME_ALT": f"{home[2]:.2f}", "PX4_SIM_SPEED_FACTOR": f"{speedup:g}",
           "PX4_OFFBOARD_PORT_REMOTE": str(offboard_port), "PX4_GCS_PORT_REMOTE": str(gcs_port)}
    env.update({f"PX4_PARAM_{k}": str(v) for k, v in (params or {}).items()})
    url = f"udpin://0.0.0.0:{offboard_port}"
    tools = tools_dir()
    root = os.environ.get("PX4_DIR")
    if root:
        cand = Path(root) / "build" / "px4_sitl_default" / "bin" / "px4"
        if cand.is_file():
            build = cand.parent.parent
            etc = build / "etc"
            argv = (str(cand), "-d", str(etc)) if etc.is_dir() else (str(cand), "-d")
            return LaunchSpec(argv, env, str(build), url)
    if tools is not None and (tools / "px4-sitl" / "bin" / "px4").is_file():
        work = Path(work or Path.cwd() / "px4-work").resolve()
        work.mkdir(parents=True, exist_ok=True)
        binary = _px4_bin_dir(tools, work) / "px4"
        return LaunchSpec((str(binary), "-d", str(tools / "px4-sitl" / "etc"), "-w",
                           str(work)), env, str(work), url)
    if shutil.which("px4"):
        return LaunchSpec((shutil.which("px4"), "-d"), env, str(Path.cwd()), url)
    raise LauncherNotFound(
        "PX4 SITL not found: build PX4-Autopilot ('make px4_sitl') and set PX4_DIR to "
        "its folder, or put 'px4' on PATH; the built-in simulator needs neither "
        "(fly-plan sitl)")


def ardupilot_spec(home: tuple[float, float, float], speedup: float = 1.0,
                   work: Path | None = None, instance: int = 0,
                   defaults: list[str] | None = None) -> LaunchSpec:
    """ArduCopter SITL (quad model) at ``home``, serving MAVLink on TCP 5760 + 10 instance.

    ``defaults``: parameter files; by default ArduPilot's own ``copter.parm`` and, from
    the shared tools, ``mount_camera.parm`` (a servo gimbal and a servo camera).
    """
    root = os.environ.get("ARDUPILOT_DIR")
    tools = tools_dir()
    binary, parms = None, []
    if root:
        cand = Path(root) / "build" / "sitl" / "bin" / "arducopter"
        binary = cand if cand.is_file() else None
        parm = Path(root) / "Tools" / "autotest" / "default_params" / "copter.parm"
        parms = [str(parm)] if parm.is_file() else []
    if binary is None and tools is not None and \
            (tools / "ardupilot-sitl" / "arducopter").is_file():
        binary = tools / "ardupilot-sitl" / "arducopter"
        parms = [str(tools / "ardupilot-sitl" / "copter.parm"),
                 str(tools / "ardupilot-sitl" / "mount_camera.parm")]
    if binary is None and shutil.which("arducopter"):
        binary = Path(shutil.which("arducopter"))
    if binary is None:
        raise LauncherNotFound(
            "ArduCopter SITL not found: build ArduPilot ('./waf configure --board sitl && "
            "./waf copter') and set ARDUPILOT_DIR, or put 'arducopter' on PATH; the built-in "
            "simulator needs neither (fly-plan sitl --autopilot ardupilot)")
    if defaults is not None:
        parms = list(defaults)
    argv = [str(binary), "--model", "+", "--speedup", f"{speedup:g}", f"-I{instance}",
            "--home", f"{home[0]:.8f},{home[1]:.8f},{home[2]:.2f},0"]
    if parms:
        argv += ["--defaults", ",".join(parms)]
    cwd = Path(work).resolve() if work is not None else binary.parent
    if work is not None:
        cwd.mkdir(parents=True, exist_ok=True)
    return LaunchSpec(tuple(argv), {}, str(cwd), f"tcpout://127.0.0.1:{5760 + 10 * instance}")


def launch(autopilot: str, home: tuple[float, float, float], speedup: float = 1.0,
           log_path: str | None = None, work: Path | None = None,
           **kw) -> tuple[subprocess.Popen, LaunchSpec]:
    """Start the real SITL; returns the process and its spec (``connect_url``)."""
    spec = px4_spec(home, speedup, work, **kw) if autopilot == "px4" else \
        ardupilot_spec(home, speedup, work, **kw)
    out = open(log_path, "wb") if log_path else subprocess.DEVNULL
    proc = subprocess.Popen(spec.argv, cwd=spec.cwd, env={**os.environ, **spec.env},
                            stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT,
                            start_new_session=True)
    return proc, spec


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    """SIGTERM the SITL's process group, then SIGKILL what is left."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=timeout_s)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=timeout_s)


def can_isolate() -> str | None:
    """None when :func:`isolated_argv` can work here, else why not."""
    if os.geteuid() != 0:
        return "network namespaces need root (unshare --net --mount)"
    for tool in ("unshare", "ip", "mount"):
        if shutil.which(tool) is None:
            return f"'{tool}' is not installed (apt-get install -y iproute2 util-linux)"
    return None


def isolated_argv(argv: list[str], keep: list[str | Path]) -> list[str]:
    """``argv`` in a fresh network namespace (loopback only) with a private /tmp, where the
    folders ``keep`` (that may live under /tmp) stay visible."""
    # The tools folder found out here, named by its real path: ``../shared`` linked beside
    # a clone under /tmp would vanish behind the private /tmp.
    tools = tools_dir()
    pin = ["env", f"FLYPLAN_TOOLS={tools}"] if tools is not None else []
    return ["unshare", "--net", "--mount", "--", "sh", "-c", _NS_SCRIPT, "sh",
            *[str(Path(k).resolve()) for k in keep], "--", *pin, *argv]


def _main(argv: list[str] | None = None) -> int:
    """``python -m sitl.launchers --autopilot A --work W [--home ..] -- CMD ...``: start the
    SITL, run CMD (with ``{connect}`` replaced by the SITL's URL), stop the SITL, exit
    with CMD's status. Meant to run inside :func:`isolated_argv`."""
    ap = argparse.ArgumentParser(prog="python -m sitl.launchers")
    ap.add_argument("--autopilot", choices=["px4", "ardupilot"], required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--home", default="40.2674456,-111.6298338,1460.16")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--px4-param", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--ap-defaults", help="comma-separated ArduPilot parameter files")
    ap.add_argument("--startup-s", type=float, default=2.0)
    ap.add_argument("cmd", nargs=argparse.REMAINDER)
    a = ap.parse_args(argv)
    cmd = a.cmd[1:] if a.cmd[:1] == ["--"] else a.cmd
    home = tuple(float(x) for x in a.home.split(","))
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    kw = {}
    if a.autopilot == "px4":
        kw["params"] = dict(p.split("=", 1) for p in a.px4_param)
    elif a.ap_defaults:
        kw["defaults"] = a.ap_defaults.split(",")
    proc, spec = launch(a.autopilot, home, a.speedup, str(work / "sitl.out"), work, **kw)
    try:
        time.sleep(a.startup_s)
        if proc.poll() is not None:
            print(f"sitl.launchers: {a.autopilot} SITL exited at once (see "
                  f"{work / 'sitl.out'})", file=sys.stderr)
            return 2
        cmd = [c.replace("{connect}", spec.connect_url) for c in cmd]
        return subprocess.call(cmd)
    finally:
        stop(proc)


if __name__ == "__main__":
    sys.exit(_main())
