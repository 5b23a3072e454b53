"""Fly a mission: upload with MAVSDK, arm, start, follow, return, record, re-score.

:func:`fly_mission` drives one vehicle through every sortie of a :class:`Mission`:
PX4 (and generic autopilots) through MAVSDK's mission plugin; ArduPilot through its own
raw mission items over pymavlink (MAVSDK's gimbal items are refused by ArduPilot).
The flight record comes from a :class:`mission.flight.record.LinkRecorder` on the
ground-station link. A vehicle that falls silent for ``link_timeout_s`` ends the flight
with :class:`FlightError` (the record so far stays on disk).
"""

from __future__ import annotations

import asyncio
import gc
import math
import time
from dataclasses import dataclass
from typing import Callable

from mission import encode
from mission.errors import MissionError
from mission.frames import lonlat_to_local_offset_m
from mission.build import Mission
from mission.flight.record import LinkRecorder

HOME_TOLERANCE_M = 50.0


class FlightError(MissionError, RuntimeError):
    """The flight could not go on (vehicle lost, refused command, wrong home)."""


@dataclass
class FlightStatus:
    """What the console and MQTT show while flying."""

    sortie: int = 0
    sorties: int = 0
    current: int = 0
    total: int = 0
    photos: int = 0
    battery_percent: float | None = None
    distance_m: float = 0.0
    phase: str = "connecting"


def _distance_m(lat1, lon1, lat2, lon2) -> float:
    east, north = lonlat_to_local_offset_m(lon1, lat1, lon2, lat2)
    return math.hypot(float(east), float(north))


def _begin_sortie(k: int, status: FlightStatus, on_status, battery_change) -> None:
    """Announce sortie k; before every sortie but the first, the battery is changed."""
    status.sortie, status.phase = k, "upload"
    on_status(status)
    if k > 1 and battery_change is not None:
        battery_change(k)


async def _watch(recorder: LinkRecorder, timeout_s: float, status: FlightStatus):
    t0 = time.monotonic()
    while True:
        await asyncio.sleep(0.2)
        if not recorder.heard.is_set():
            if time.monotonic() - t0 > 20.0:
                raise FlightError("the flight record hears no MAVLink from the vehicle "
                                  "after 20 s")
            continue
        if recorder.silence_s > timeout_s:
            raise FlightError(
                f"lost the vehicle: no MAVLink for {recorder.silence_s:.1f} s during "
                f"{status.phase} (sortie {status.sortie}/{status.sorties}, "
                f"{status.photos} photos recorded)")


async def _fly_px4(m: Mission, url: str, recorder: LinkRecorder, status: FlightStatus,
                   on_status: Callable[[FlightStatus], None], timeout_s: float,
                   battery_change: Callable[[int], None] | None,
                   forward_to: str | None = None) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, ForwardingOption, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    _quiet_mavsdk(recorder)
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    if forward_to:
        # The vehicle's whole stream is forwarded to the recorder (serial links have no
        # second ground-station port to listen to).
        await mav.add_any_connection(url, ForwardingOption.ON)
        await mav.add_any_connection(forward_to, ForwardingOption.ON)
    else:
        await mav.add_any_connection(url)
    system = await mav.first_autopilot(timeout_s=15)
    if system is None:
        raise FlightError(f"no autopilot answered on {url} within 15 s")
    mis, act, tel = MissionAsync(system), ActionAsync(system), TelemetryAsync(system)
    try:
        await _check_home(m, tel)
        for k, sortie in enumerate(m.sorties, start=1):
            _begin_sortie(k, status, on_status, battery_change)
            plan = encode.mavsdk_mission_plan(m, sortie)
            await mis.set_return_to_launch_after_mission(True)
            await asyncio.wait_for(mis.upload_mission(plan), 60)
            recorder.record.event("upload", f"sortie {k}: {len(plan.mission_items)} items")
            status.phase = "arming"
            await asyncio.wait_for(act.arm(), 15)
            await asyncio.wait_for(mis.start_mission(), 15)
            status.phase = "mission"
            async for p in mis.subscribe_mission_progress():
                status.current, status.total = p.current, p.total
                status.photos = recorder.photos
                status.battery_percent = recorder.battery_percent
                on_status(status)
                if p.total and p.current >= p.total:
                    break
            status.phase = "landing"
            on_status(status)
            async for in_air in tel.subscribe_in_air():
                if not in_air:
                    break
            recorder.record.event("sortie", f"sortie {k} landed")
    finally:
        del mis, act, tel, system  # MAVSDK aborts if Mavsdk dies before these
        gc.collect()
        del mav


def _quiet_mavsdk(recorder: LinkRecorder) -> None:
    """Keep MAVSDK's log off the console: warnings and errors go to the event log."""
    from mavsdk.logging import LogLevel, log_subscribe

    def handler(level, message, file, line):
        if level >= LogLevel.WARN:
            recorder.record.event("mavsdk", message, level=level.name)
        return True
    log_subscribe(handler)


async def _first_valid_home(tel):
    async for h in tel.subscribe_home():
        if math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg) and \
                (h.latitude_deg, h.longitude_deg) != (0.0, 0.0):
            return h


async def _check_home(m: Mission, tel) -> None:
    try:
        home = await asyncio.wait_for(_first_valid_home(tel), 15)
    except asyncio.TimeoutError:
        raise FlightError("the vehicle reported no home position within 15 s: nothing was "
                          "uploaded") from None
    d = _distance_m(m.home_lat_deg, m.home_lon_deg, home.latitude_deg, home.longitude_deg)
    if d > HOME_TOLERANCE_M:
        raise FlightError(
            f"the vehicle's home ({home.latitude_deg:.6f}, {home.longitude_deg:.6f}) is "
            f"{d:.0f} m from the site's home ({m.home_lat_deg:.6f}, {m.home_lon_deg:.6f}); "
            f"the limit is {HOME_TOLERANCE_M:g} m: nothing was uploaded")


def _fly_ardupilot(m: Mission, url: str, recorder: LinkRecorder, status: FlightStatus,
                   on_status: Callable[[FlightStatus], None], timeout_s: float,
                   battery_change: Callable[[int], None] | None) -> None:
    from pymavlink import mavutil
    M = mavutil.mavlink
    conn = mavutil.mavlink_connection(url.replace("udpin://0.0.0.0:", "udpin:127.0.0.1:"),
                                      source_system=255, source_component=190,
                                      dialect="ardupilotmega")
    try:
        if conn.wait_heartbeat(timeout=15) is None:
            raise FlightError(f"no autopilot answered on {url} within 15 s")
        conn.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0)
        hp = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=10)
        if hp is not None:
            d = _distance_m(m.home_lat_deg, m.home_lon_deg, hp.latitude / 1e7,
                            hp.longitude / 1e7)
            if d > HOME_TOLERANCE_M:
                raise FlightError(f"the vehicle's home is {d:.0f} m from the site's home; "
                                  f"the limit is {HOME_TOLERANCE_M:g} m: nothing was uploaded")
        for k, sortie in enumerate(m.sorties, start=1):
            _begin_sortie(k, status, on_status, battery_change)
            items = encode.ardupilot_items(m, sortie)
            _upload(conn, items)
            recorder.record.event("upload", f"sortie {k}: {len(items)} items")
            status.phase = "arming"
            for cmd, params in ((M.MAV_CMD_DO_SET_MODE, (1, 3)),
                                (M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                                (M.MAV_CMD_MISSION_START, (0, 0))):
                _command(conn, cmd, params)
            status.phase, status.total = "mission", len(items)
            n_photos = sum(1 for w in sortie.waypoints if w.photo >= 0)
            start_photos = recorder.photos
            t0 = time.monotonic()
            while True:
                msg = conn.recv_match(type=["MISSION_CURRENT", "HEARTBEAT"], blocking=True,
                                      timeout=0.5)
                if recorder.silence_s > timeout_s:
                    raise FlightError(f"lost the vehicle: no MAVLink for "
                                      f"{recorder.silence_s:.1f} s during the mission")
                if msg is not None and msg.get_type() == "MISSION_CURRENT":
                    status.current = msg.seq
                status.photos = recorder.photos
                status.battery_percent = recorder.battery_percent
                on_status(status)
                if (msg is not None and msg.get_type() == "HEARTBEAT"
                        and not msg.base_mode & 128 and recorder.photos - start_photos >= 1
                        and time.monotonic() - t0 > 1.0):
                    break  # landed and disarmed after the mission
                if recorder.photos - start_photos >= n_photos and msg is not None and \
                        msg.get_type() == "HEARTBEAT" and not msg.base_mode & 128:
                    break
            recorder.record.event("sortie", f"sortie {k} landed")
    finally:
        conn.close()


def _command(conn, cmd: int, params: tuple) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    for _ in range(3):
        conn.mav.command_long_send(1, 1, cmd, 0, *p)
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3,
                              condition=f"COMMAND_ACK.command=={cmd}")
        if ack is not None:
            if ack.result != 0:
                raise FlightError(f"the vehicle refused command {cmd} (result {ack.result})")
            return
    raise FlightError(f"no answer to command {cmd}")


def _upload(conn, items) -> None:
    for _ in range(5):
        conn.mav.mission_count_send(1, 1, len(items), 0)
        while True:
            msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"],
                                  blocking=True, timeout=3)
            if msg is None:
                break  # lost: start over
            if msg.get_type() == "MISSION_ACK":
                if msg.type == 0:
                    return
                raise FlightError(f"the vehicle refused the mission upload "
                                  f"(MAV_MISSION_RESULT {msg.type})")
            it = items[msg.seq]
            k = encode.xy_scale(it.frame)
            conn.mav.mission_item_int_send(1, 1, it.seq, it.frame, it.command, it.current,
                                           it.autocontinue, it.param1, it.param2, it.param3,
                                           it.param4, int(round(it.x * k)),
                                           int(round(it.y * k)), it.z, 0)
    raise FlightError("mission upload failed: no acknowledgement after 5 tries")


def fly_mission(m: Mission, api_url: str, recorder: LinkRecorder,
                on_status: Callable[[FlightStatus], None] = lambda s: None,
                link_timeout_s: float = 3.0,
                battery_change: Callable[[int], None] | None = None,
                forward_to: str | None = None) -> FlightStatus:
    """Fly every sortie of ``m`` on the vehicle at ``api_url``; returns the last status.

    ``forward_to`` (PX4/MAVSDK only): a MAVSDK URL where MAVSDK forwards the vehicle's
    stream for the recorder, when the recorder cannot listen to the vehicle itself.
    """
    status = FlightStatus(sorties=len(m.sorties))
    if m.vehicle.autopilot == "ardupilot":
        _fly_ardupilot(m, api_url, recorder, status, on_status, link_timeout_s,
                       battery_change)
        return status

    async def main():
        watch = asyncio.create_task(_watch(recorder, link_timeout_s, status))
        fly = asyncio.create_task(_fly_px4(m, api_url, recorder, status, on_status,
                                           link_timeout_s, battery_change, forward_to))
        done, _ = await asyncio.wait({watch, fly}, return_when=asyncio.FIRST_COMPLETED)
        for t in (watch, fly):
            if t not in done:
                t.cancel()
        for t in done:
            t.result()

    asyncio.run(main())
    status.phase = "done"
    on_status(status)
    return status
