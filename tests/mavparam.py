"""``python -m tests.mavparam URL NAME=VALUE ...``: set parameters of a vehicle over MAVLink
and print each one's read-back value (``NAME=VALUE``), as a ground station would.

The real-autopilot tests run it inside an autopilot's network namespace, beside fly-plan,
to turn a configured vehicle into one that lacks what a survey needs (``CAM1_TYPE=0``)
without booting another one. URL: fly-plan's ``--connect`` syntax (``tcpout://H:P``...).
"""

from __future__ import annotations

import struct
import sys
import time

from pymavlink import mavutil

from mission.flight.link import pymavlink_url

PX4 = mavutil.mavlink.MAV_AUTOPILOT_PX4


def set_param(conn, name: str, value: float, px4: bool, timeout_s: float = 10.0) -> float:
    """PARAM_SET until the vehicle's PARAM_VALUE answers; returns the value it reads."""
    M = mavutil.mavlink
    kind, v = M.MAV_PARAM_TYPE_REAL32, float(value)
    if px4 and float(value).is_integer():  # PX4 carries integers bytewise in the float
        kind, v = M.MAV_PARAM_TYPE_INT32, struct.unpack("<f", struct.pack("<i", int(value)))[0]
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        conn.mav.param_set_send(conn.target_system, conn.target_component, name.encode(), v,
                                kind)
        pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        while pv is not None and pv.param_id != name:
            pv = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if pv is None:
            continue
        if px4 and pv.param_type == M.MAV_PARAM_TYPE_INT32:
            return float(struct.unpack("<i", struct.pack("<f", pv.param_value))[0])
        return float(pv.param_value)
    raise TimeoutError(f"{name}: no PARAM_VALUE within {timeout_s:g} s")


def main(argv: list[str]) -> int:
    url, *assigns = argv
    dev, baud = pymavlink_url(url)
    conn = mavutil.mavlink_connection(dev, baud=baud, source_system=254,
                                      dialect="ardupilotmega")
    try:
        hb = conn.wait_heartbeat(timeout=60)
        if hb is None:
            print("no heartbeat", file=sys.stderr)
            return 1
        for a in assigns:
            name, value = a.split("=", 1)
            got = set_param(conn, name, float(value), hb.autopilot == PX4)
            print(f"{name}={got:g}")
    finally:
        conn.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
