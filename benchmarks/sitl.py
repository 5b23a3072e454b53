"""Built-in SITL speed: a 48-photo mission flown through MAVLink over UDP.

    python benchmarks/sitl.py [--speedups 10 50 100] [--repeats 3]

A pymavlink ground station uploads the ArduPilot encoding of a 48-photo grid (about
6 minutes of simulated flight), arms and starts it, and waits for every CAMERA_FEEDBACK.
Printed per requested speed-up: the speed-up reached (simulated seconds per wall
second, median of the repeats) and the MAVLink messages per second the vehicle sent.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._machine import machine  # noqa: E402


def grid_mission():
    import numpy as np

    from mission.mission import VehicleConfig, build_mission
    from tests.sitl_helpers import HOME_ALT, small_mission
    _, _, frame = small_mission("ardupilot", n=1)
    from tests.conftest import terrain_from_heights
    terrain = terrain_from_heights(np.full((201, 201), HOME_ALT), 1.0, 60.0, margin=40.0)
    xs, ys = np.meshgrid(np.linspace(-40, 40, 8), np.linspace(-30, 30, 6))
    views = np.column_stack([xs.ravel(), ys.ravel(), np.full(48, HOME_ALT + 37.0),
                             np.zeros(48), np.full(48, -90.0)])
    return build_mission(views, frame, terrain, np.array([0.0, 0.0, HOME_ALT]), HOME_ALT,
                         VehicleConfig(autopilot="ardupilot"))


def fly_once(speedup: float) -> tuple[float, float, int]:
    from mission import encode
    from tests.sitl_helpers import start_vehicle
    from tests.test_sitl import _pymavlink, _upload_raw
    from pymavlink import mavutil
    M = mavutil.mavlink
    m = grid_mission()
    items = encode.ardupilot_items(m, m.sorties[0])
    v = start_vehicle(autopilot="ardupilot", speedup=speedup)
    try:
        conn = _pymavlink(v.cfg.gcs_port)
        assert _upload_raw(conn, items) == 0
        conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 3, 0, 0, 0, 0, 0)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        time.sleep(0.2)
        conn.mav.command_long_send(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        sent0, t_sim0, t0 = v.stats["sent"], v.t_s, time.monotonic()
        photos = 0
        while photos < 48 and time.monotonic() - t0 < 600:
            if conn.recv_match(type="CAMERA_FEEDBACK", blocking=True, timeout=5) is not None:
                photos += 1
        wall = time.monotonic() - t0
        return (v.t_s - t_sim0) / wall, (v.stats["sent"] - sent0) / wall, photos
    finally:
        v.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedups", nargs="+", type=float, default=[10, 50, 100])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"machine: {machine()}")
    for s in args.speedups:
        runs = [fly_once(s) for _ in range(args.repeats)]
        print(f"requested speed-up {s:5g}: reached {statistics.median(r[0] for r in runs):6.1f} "
              f"sim s / wall s, {statistics.median(r[1] for r in runs):7.0f} MAVLink msgs/s, "
              f"photos {min(r[2] for r in runs)}/48 (median of {args.repeats})", flush=True)


if __name__ == "__main__":
    main()
