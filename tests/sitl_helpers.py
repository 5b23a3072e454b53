"""Helpers for tests that fly the built-in SITL over real UDP on 127.0.0.1."""

from __future__ import annotations

import time

import numpy as np

from mission.frames import LocalFrame, utm_crs_wkt
from mission.mission import VehicleConfig, build_mission
from sitl.runner import free_udp_port
from sitl.vehicle import SimConfig, SimVehicle
from tests.conftest import terrain_from_heights

HOME_LAT, HOME_LON, HOME_ALT = 40.27, -111.63, 1400.0


def start_vehicle(**kw) -> SimVehicle:
    faults = kw.pop("faults", None)
    args = dict(home_lat_deg=HOME_LAT, home_lon_deg=HOME_LON, home_alt_amsl_m=HOME_ALT,
                api_port=free_udp_port(), gcs_port=free_udp_port(), speedup=10.0, seed=3)
    args.update(kw)
    cfg = SimConfig(**args)
    if faults is not None:
        cfg.faults = faults
    return SimVehicle(cfg).start()


def small_mission(autopilot: str = "px4", n: int = 4):
    """A mission of n photos over flat ground around home, with mixed angles."""
    f0 = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    e, nn = f0.lonlat2enu(HOME_LON, HOME_LAT)
    frame = LocalFrame(f0.crs_wkt, float(e), float(nn))  # origin at home
    terrain = terrain_from_heights(np.full((121, 121), HOME_ALT), 1.0, 30.0, margin=30.0)
    az = [0.0, 90.0, 180.0, 270.0, 45.0, 135.0]
    el = [-90.0, -60.0, -45.0, -70.0, -80.0, -50.0]
    views = np.array([[10.0 * np.cos(k), 10.0 * np.sin(k) + 5.0, HOME_ALT + 20.0 + k,
                       az[k % 6], el[k % 6]] for k in range(n)])
    m = build_mission(views, frame, terrain, np.array([0.0, 0.0, HOME_ALT]), HOME_ALT,
                      VehicleConfig(autopilot=autopilot, settle_time_s=0.5))
    return m, views, frame


def wait_for(pred, timeout_s: float, what: str):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
