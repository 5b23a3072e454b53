"""Fly a mission: pre-flight checks, upload, arm, start, follow, land, fetch the vehicle's log.

:func:`fly_mission` drives one vehicle through every sortie of a :class:`Mission` as a
state machine that only moves on when the vehicle has confirmed the last step (mission
accepted and current, mode reported, armed, in the air, items reached, photos, landed,
disarmed). Every wait has a timeout and ends, when it fails, in a one-line
:class:`FlightError`; the record so far stays on disk.

* PX4 (and generic autopilots): MAVSDK for the commands; the mission (the raw items the
  .plan export holds) uploaded with our own handshake (:mod:`mission.flight.upload`:
  MAVSDK's gives up on a lossy link); the confirmations read from the vehicle's own
  stream, which MAVSDK forwards to the :class:`~mission.flight.record.LinkRecorder`.
* ArduPilot: pymavlink on one link that the recorder reads; the mission protocol as QGC
  and MAVSDK implement it; arm in GUIDED, take off, then AUTO (a default ArduCopter
  refuses to arm in AUTO: ``AUTO_OPTIONS`` bit 0).

A Ctrl-C / SIGTERM sets ``recorder.abort``: the current wait stops, the vehicle is told to
return (``on_interrupt``) and :class:`FlightAborted` is raised once it has acknowledged.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import gc
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from mission import encode
from mission.build import Mission, Sortie
from mission.flight.checklist import ChecklistError as PreflightError
from mission.flight.checklist import check_new_battery, preflight
from mission.flight.errors import FlightAborted, FlightError, Interrupted, TakenOver
from mission.flight.link import _Link, parse_connect_url, pymavlink_url
from mission.flight.mavsdk_calls import call as _await, command
from mission.flight.px4_items import px4_upload_items
from mission.flight.px4_log import download_px4_log
from mission.flight.record import LinkRecorder
from mission.flight.takeover import GRACE_S, Watch, follow_down, taken_over
from mission.flight.wind import wind_aloft
from mission.flight.upload import set_current_item

ON_INTERRUPT = ("rtl", "hold", "land", "none")

# PX4 custom modes (px4_custom_mode.h): main mode in bits 16-23, AUTO sub mode in 24-31.
PX4_AUTO_MISSION = (4 << 16) | (4 << 24)
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_RTL = (4 << 16) | (5 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)
# ArduCopter modes (Copter/mode.h).
AP_AUTO, AP_GUIDED, AP_LOITER, AP_RTL, AP_LAND = 3, 4, 5, 6, 9
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED, MISSION_STATE_COMPLETE = 1, 2, 5
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF = 1, 2, 3  # MAV_LANDED_STATE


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
    logs: list = field(default_factory=list)  # the autopilot's own logs, downloaded


@dataclass(frozen=True)
class FlyOptions:
    """How to fly: link timeout, what an interrupt commands, parameters, log download."""

    link_timeout_s: float = 3.0
    on_interrupt: str = "rtl"
    set_params: bool = False
    download_log: bool = True
    log_dir: Path | None = None
    # the pre-flight checklist (mission.flight.checklist): what it may let through, the
    # highest ground on the way home (DEM), and who shows it
    overrides: tuple[str, ...] = ()
    home_path_terrain_max_amsl_m: float | None = None
    on_checklist: Callable | None = None
    before_arm: Callable | None = None  # (k, sortie, status): the pilot's go, or Interrupted
    # (wind Check) -> bool: above the limit aloft, the vehicle holds and the pilot says
    # whether to go on (True) or return (False); None: a warning only (--yes)
    on_wind_aloft: Callable | None = None


# --- shared steps -----------------------------------------------------------------------
def _flight_timeout_s(s: Sortie) -> float:
    """Generous wall-clock limit for one sortie: a vehicle at real time, then some."""
    return 2.0 * s.flight_time_s + 120.0


def _wait_sortie(rec: LinkRecorder, status: FlightStatus, on_status, n_items: int,
                 n_photos: int, start_photos: int, timeout_s: float, lt: float,
                 watch: Watch) -> None:
    """Follow the mission until the vehicle has landed and disarmed after its last item;
    a mode fly-plan did not command, or a landing before the end, is a take-over."""
    t0 = last = time.monotonic()
    flew = False
    while True:
        st = rec.state
        seen = watch.check()
        if seen is not None:
            raise _taken(rec, seen, status)
        rec.check(lt, "the mission to complete")
        if st.custom_mode in (PX4_AUTO_LOITER, AP_LOITER) and status.phase == "mission":
            t0 += time.monotonic() - last  # the pilot's pause does not count
        last = time.monotonic()
        status.current = st.mission_seq or 0
        status.photos = rec.photos
        status.battery_percent = rec.battery_percent
        on_status(status)
        flew = flew or (st.armed and (st.landed_state == LANDED_IN_AIR or
                                      (st.relative_alt_m or 0.0) > 1.0))
        if flew:
            wind_aloft(rec, watch, lt)
        if not flew and not st.armed:  # e.g. a mission PX4 reports finished at once
            raise FlightError(f"the vehicle disarmed without flying the mission (item "
                              f"{st.mission_seq} of {n_items}{_complete(st)})")
        if flew and not st.armed:
            at_end = _confirmed_end(rec, n_items, lt)
            if not at_end and getattr(rec, "operator_action", None):
                raise FlightAborted(f"the pilot commanded {rec.operator_action.upper()} in "
                                    f"sortie {status.sortie}/{status.sorties}: landed with "
                                    f"{rec.photos - start_photos} of {n_photos} photos",
                                    rec.operator_action)
            if not at_end:  # landed where fly-plan did not plan it: never armed again
                time.sleep(GRACE_S)  # a crash check's or failsafe's text can trail
                raise _taken(rec, watch.takeover(landed=True), status)
            return
        if time.monotonic() - t0 > timeout_s:
            raise FlightError(f"timed out after {timeout_s:.0f} s waiting for the mission to "
                              f"complete (item {st.mission_seq} of {n_items}, "
                              f"{rec.photos - start_photos} of {n_photos} photos)")
        time.sleep(0.1)


def _taken(rec: LinkRecorder, seen, status: FlightStatus) -> TakenOver:
    return taken_over(rec, seen, status.sortie, status.sorties, rec.photos)


def _still_ours(rec: LinkRecorder, px4: bool, mode: int, status: FlightStatus) -> None:
    """Before fly-plan's next command: the vehicle is armed and in the mode fly-plan left
    it in, or someone else has it (a take-over: nothing more is commanded)."""
    st = rec.state
    if st.armed and st.custom_mode == mode:
        return
    time.sleep(GRACE_S)  # the autopilot's reason can trail its mode change
    raise _taken(rec, Watch(rec, px4, 0, mode).takeover(landed=not rec.state.armed), status)


def _at_end(st, n_items: int) -> bool:
    return st.mission_state == MISSION_STATE_COMPLETE or (st.mission_seq or 0) >= n_items - 1


def _confirmed_end(rec: LinkRecorder, n_items: int, lt: float) -> bool:
    """Whether the disarmed vehicle finished its mission; the MISSION_CURRENT saying so can
    be lost on the link, so a few fresh ones decide (PX4 streams it, 1 Hz at least)."""
    seen = rec.state.mission_currents
    try:
        rec.wait(lambda st: _at_end(st, n_items) or st.mission_currents >= seen + 3, 5.0,
                 "MISSION_CURRENT after the landing", lt)
    except FlightError:
        pass  # silent or lost: what it said last decides
    return _at_end(rec.state, n_items)


def _complete(st) -> str:
    return ("; it reports the mission finished: one it had flown already?"
            if st.mission_state == MISSION_STATE_COMPLETE else "")


def _settle_photos(rec: LinkRecorder, start_photos: int, n_photos: int, k: int) -> None:
    """The last photo events can trail the disarm; then 0 of N photos is a failure."""
    t0 = time.monotonic()
    while rec.photos - start_photos < n_photos and time.monotonic() - t0 < 2.0:
        time.sleep(0.1)
    got = rec.photos - start_photos
    rec.record.event("sortie", f"sortie {k} landed: {got} of {n_photos} photos")
    if got == 0 and n_photos:
        raise FlightError(f"sortie {k} was flown but the vehicle reported no photo (0 of "
                          f"{n_photos}): is its camera configured and connected?")


# --- PX4 (MAVSDK) -----------------------------------------------------------------------
async def _wait(rec: LinkRecorder, pred, timeout_s: float, what: str, lt: float, fail=None):
    return await asyncio.to_thread(rec.wait, pred, timeout_s, what, lt, fail)


async def _px4_sortie(m: Mission, k: int, sortie: Sortie, raw, act, rec: LinkRecorder,
                      status: FlightStatus, on_status, lt: float, before_arm=None,
                      on_wind=None) -> None:
    items = px4_upload_items(m, sortie)
    n = len(items)
    if rec.state.custom_mode == PX4_AUTO_MISSION:
        # PX4 stays in Mission mode after it has landed a mission; there, a reset mission
        # finishes again at once ("Mission finished, landed"). Hold first, as a pilot would.
        rec.state.commanded_mode = PX4_AUTO_LOITER
        await command(act.hold, 10, "mode HOLD (leaving the finished mission)")
        await _wait(rec, lambda st: st.custom_mode == PX4_AUTO_LOITER, 10,
                    "the vehicle to report mode HOLD", lt)
    # Our own handshake, not MAVSDK's MissionRaw: that one gives up on a lossy link.
    link = _Link(rec, lt)
    await asyncio.to_thread(link.upload, items, f"the upload of sortie {k}")
    rec.record.event("upload", f"sortie {k}: {n} items")
    t_set = rec.state.mission_currents
    # PX4 takes a new mission asynchronously (dataman, then the navigator's feasibility
    # check): a start before that is refused ("Switching to Mission is currently not
    # available"). A mission PX4 has already flown stays "finished" until its current
    # item is reset (MissionBase::set_mission_result on a changed current_seq).

    def ready(st):
        # (a vehicle on MAVLink before 2023 leaves MISSION_CURRENT.total 0)
        # (MISSION_CURRENT.mission_state is recomputed only when vehicle_status changes,
        # MavlinkMissionManager::update_mission_state: a flown mission may still read
        # COMPLETE here although the reset has cleared it; only NO_MISSION is trusted.)
        return (st.mission_currents > t_set and st.mission_total in (n, 0, None)
                and st.mission_seq == 0 and st.mission_state != MISSION_STATE_NO_MISSION)
    await asyncio.to_thread(set_current_item, link, 0, ready, 15.0, "PX4 to take the new "
                            f"mission (MISSION_CURRENT total {n}, item 0)")
    status.phase, status.total = "arming", n
    on_status(status)
    if before_arm is not None:
        await asyncio.to_thread(before_arm, k, sortie, status)
    on_ground_mode = rec.state.custom_mode
    await command(act.arm, 20, "arming")
    await _wait(rec, lambda st: st.armed, 10, "the vehicle to report armed", lt)
    await asyncio.to_thread(_still_ours, rec, True, on_ground_mode, status)
    rec.state.commanded_mode = PX4_AUTO_MISSION
    for attempt in range(3):
        try:
            await _await(raw.start_mission(), 10, "the mission start")
            break
        except FlightError:
            if attempt == 2:
                raise
            await asyncio.sleep(1.0)

    def refused(st):
        return f"the vehicle disarmed before the mission started{_complete(st)}" if \
            not st.armed else None
    await _wait(rec, lambda st: st.custom_mode == PX4_AUTO_MISSION or
                (st.mission_seq or 0) > 0, 15, "the vehicle to report mode AUTO.MISSION", lt,
                refused)
    status.phase = "mission"
    n_photos, start = sortie.n_photos, rec.photos
    await asyncio.to_thread(_wait_sortie, rec, status, on_status, n, n_photos, start,
                            _flight_timeout_s(sortie), lt,
                            Watch(rec, True, n, PX4_AUTO_MISSION, on_wind))
    status.phase = "landed"
    on_status(status)
    await asyncio.to_thread(_settle_photos, rec, start, n_photos, k)


async def _px4_interrupt(action: str, act, rec: LinkRecorder, lt: float) -> None:
    """Command the interrupt action and wait until the vehicle reports it."""
    if action == "none" or not rec.state.armed or not _ours(rec, PX4_AUTO_MISSION):
        return
    call, mode = {"rtl": (act.return_to_launch, PX4_AUTO_RTL),
                  "hold": (act.hold, PX4_AUTO_LOITER),
                  "land": (act.land, PX4_AUTO_LAND)}[action]
    rec.state.commanded_mode = mode
    await command(call, 10, f"the vehicle's acknowledgement of {action.upper()}")
    await _wait(rec, lambda st: st.custom_mode == mode or not st.armed, 10,
                f"the vehicle to report {action.upper()}", lt)


async def _fly_px4(m: Mission, url: str, rec: LinkRecorder, status: FlightStatus,
                   on_status: Callable[[FlightStatus], None], opts: FlyOptions,
                   battery_change: Callable[[int], None] | None,
                   forward_to: str | None = None) -> None:
    from mavsdk.asyncio import ComponentType, Configuration, ForwardingOption, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    _quiet_mavsdk(rec)
    lt = opts.link_timeout_s
    mav = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        if forward_to:
            # The vehicle's whole stream is forwarded to the recorder (a serial or TCP
            # link has no second ground-station port to listen to).
            await mav.add_any_connection(url, ForwardingOption.ON)
            await mav.add_any_connection(forward_to, ForwardingOption.ON)
        else:
            await mav.add_any_connection(url)
    except Exception as e:  # refused TCP, missing serial device, port in use
        raise FlightError(f"cannot open {url}: {e}".replace("\n", " ")) from None
    system = await mav.first_autopilot(timeout_s=15)
    if system is None:
        raise FlightError(f"no autopilot answered on {url} within 15 s")
    raw, act, tel = MissionRawAsync(system), ActionAsync(system), TelemetryAsync(system)
    logs = LogFilesAsync(system)
    try:
        home = await _px4_home(tel)
        health = await _px4_health(tel, rec)
        await asyncio.to_thread(preflight, m, _Link(rec, lt), True, opts, home, health)
        try:
            for k, sortie in enumerate(m.sorties, 1):
                _begin_sortie(k, sortie, status, on_status, battery_change, rec, opts,
                              m.vehicle)
                await _px4_sortie(m, k, sortie, raw, act, rec, status, on_status, lt,
                                  opts.before_arm, opts.on_wind_aloft)
        except Interrupted:
            rec.abort.clear()
            await _px4_interrupt(opts.on_interrupt, act, rec, lt)
            raise FlightAborted(_aborted_text(opts.on_interrupt, status, rec),
                                opts.on_interrupt)
        except TakenOver as e:
            await asyncio.to_thread(_followed_down, e, rec, status, on_status, lt)
            await _px4_log(logs, rec, status, on_status, opts)
            raise
        await _px4_log(logs, rec, status, on_status, opts)
    finally:
        del raw, act, tel, logs, system  # MAVSDK aborts if Mavsdk dies before these
        gc.collect()
        del mav


async def _px4_log(logs, rec: LinkRecorder, status: FlightStatus, on_status,
                   opts: FlyOptions) -> None:
    if opts.download_log and opts.log_dir is not None and not rec.state.armed:
        status.phase = "log download"
        on_status(status)
        path = await download_px4_log(logs, opts.log_dir, rec)
        if path is not None:
            status.logs.append(path)


def _followed_down(e: TakenOver, rec: LinkRecorder, status: FlightStatus, on_status,
                   lt: float) -> None:
    """Follow the taken vehicle down; the error then says how it ended."""
    ended = follow_down(rec, status, on_status, lt)
    e.args = (f"{e.args[0]}; {ended}",)
    e.status = status


def _ours(rec: LinkRecorder, mission_mode: int) -> bool:
    """Whether the vehicle is in a mode fly-plan commanded (else nothing more is sent)."""
    return rec.state.custom_mode in (mission_mode, rec.state.commanded_mode)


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


async def _px4_home(tel) -> tuple[float, float] | None:
    """The home MAVSDK reports (None after 30 s without one: the checklist says so)."""
    try:
        home = await asyncio.wait_for(_first_valid_home(tel), 30)
    except asyncio.TimeoutError:
        return None
    return home.latitude_deg, home.longitude_deg


async def _px4_health(tel, rec: LinkRecorder) -> dict | None:
    """MAVSDK's health flags (calibrations, local/global/home position: from SYS_STATUS),
    read once a SYS_STATUS has come (before, MAVSDK holds its defaults, all false)."""
    t0 = time.monotonic()
    while "SYS_STATUS" not in rec.latest and time.monotonic() - t0 < 5.0:
        await asyncio.sleep(0.1)
    await asyncio.sleep(0.3)
    try:
        h = await asyncio.wait_for(tel.health(), 5)
    except Exception:  # a MAVSDK without it, or no answer: SYS_STATUS still decides
        return None
    return {k: bool(v) for k, v in vars(h).items() if k.startswith("is_")}


def _begin_sortie(k: int, sortie: Sortie, status: FlightStatus, on_status, battery_change,
                  rec: LinkRecorder, opts: FlyOptions, vehicle) -> None:
    """Announce sortie k; before every sortie but the first, the battery is changed (the
    pilot says so) and the new one must hold the sortie and the reserve."""
    status.sortie, status.phase = k, "upload"
    on_status(status)
    if k > 1 and battery_change is not None:
        status.phase = "battery swap"
        on_status(status)
        battery_change(k)
        check_new_battery(rec, sortie, vehicle, k, opts.overrides)
        status.phase = "upload"


def _aborted_text(action: str, status: FlightStatus, rec: LinkRecorder) -> str:
    told = {"rtl": "returning to launch", "hold": "holding", "land": "landing",
            "none": "left as it was"}[action]
    if not rec.state.armed:  # stopped on the ground (declined, or at a battery swap)
        told = "on the ground, disarmed"
    return (f"interrupted during {status.phase} (sortie {status.sortie}/{status.sorties}, "
            f"{status.photos} photos): the vehicle is {told}")


# --- ArduPilot (pymavlink) ----------------------------------------------------------------
def _ap_sortie(m: Mission, k: int, sortie: Sortie, ap: _Link, rec: LinkRecorder,
               status: FlightStatus, on_status, before_arm=None, on_wind=None) -> None:
    M, lt = ap.M, ap.lt
    items = encode.ardupilot_items(m, sortie)
    ap.upload(items)
    rec.record.event("upload", f"sortie {k}: {len(items)} items")
    status.phase, status.total = "arming", len(items)
    on_status(status)
    if before_arm is not None:
        before_arm(k, sortie, status)
    # A default ArduCopter refuses to arm in AUTO (AUTO_OPTIONS bit 0): arm in GUIDED,
    # take off, then AUTO, as a pilot would.
    ap.set_mode(AP_GUIDED, "GUIDED")
    ap.arm()
    _still_ours(rec, False, AP_GUIDED, status)
    alt = float(items[1].z) if len(items) > 1 else 10.0
    status.phase = "takeoff"
    on_status(status)
    ap.command(M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, alt), "the take-off",
               took_effect=lambda st: (st.relative_alt_m or 0.0) > 1.0
               or st.landed_state in (LANDED_IN_AIR, LANDED_TAKEOFF))
    try:
        rec.wait(lambda st: (st.relative_alt_m or 0.0) > min(2.0, 0.5 * alt)
                 or st.landed_state == LANDED_IN_AIR, 60,
                 "the vehicle to report it is in the air", lt,
                 lambda st: "it left GUIDED" if not st.armed or st.custom_mode != AP_GUIDED
                 else None)
    except FlightError:
        if rec.state.armed and rec.state.custom_mode == AP_GUIDED:
            raise
    _still_ours(rec, False, AP_GUIDED, status)  # a switch during the climb is the pilot's
    ap.mav.mission_set_current_send(*ap.target, 1)
    rec.wait(lambda st: st.mission_seq == 1, 10, "the vehicle to make item 1 current", lt)
    _still_ours(rec, False, AP_GUIDED, status)
    ap.set_mode(AP_AUTO, "AUTO")
    status.phase = "mission"
    n_photos, start = sortie.n_photos, rec.photos
    _wait_sortie(rec, status, on_status, len(items), n_photos, start,
                 _flight_timeout_s(sortie), lt, Watch(rec, False, len(items), AP_AUTO, on_wind))
    status.phase = "landed"
    on_status(status)
    _settle_photos(rec, start, n_photos, k)


def _ap_interrupt(action: str, ap: _Link) -> None:
    if action == "none" or not ap.rec.state.armed or not _ours(ap.rec, AP_AUTO):
        return
    mode, name = {"rtl": (AP_RTL, "RTL"), "hold": (AP_LOITER, "LOITER"),
                  "land": (AP_LAND, "LAND")}[action]
    ap.set_mode(mode, name)


def _fly_ardupilot(m: Mission, url: str, rec: LinkRecorder, status: FlightStatus,
                   on_status: Callable[[FlightStatus], None], opts: FlyOptions,
                   battery_change: Callable[[int], None] | None) -> None:
    ap = _Link(rec, opts.link_timeout_s)
    try:
        rec.wait(lambda st: st.sysid is not None, 15, "an autopilot's heartbeat",
                 opts.link_timeout_s)
    except FlightError:
        raise FlightError(f"no autopilot answered on {url} within 15 s") from None
    ap.intervals()
    try:
        hp = ap.home()
        home = (hp.latitude / 1e7, hp.longitude / 1e7)
    except FlightError:
        home = None  # no fix, no home: the checklist says so
    preflight(m, ap, False, opts, home, None)
    try:
        for k, sortie in enumerate(m.sorties, 1):
            _begin_sortie(k, sortie, status, on_status, battery_change, rec, opts, m.vehicle)
            _ap_sortie(m, k, sortie, ap, rec, status, on_status, opts.before_arm,
                       opts.on_wind_aloft)
    except Interrupted:
        rec.abort.clear()
        _ap_interrupt(opts.on_interrupt, ap)
        raise FlightAborted(_aborted_text(opts.on_interrupt, status, rec), opts.on_interrupt)
    except TakenOver as e:
        _followed_down(e, rec, status, on_status, opts.link_timeout_s)
        _ap_log(ap, status, on_status, opts)
        raise
    _ap_log(ap, status, on_status, opts)


def _ap_log(ap: _Link, status: FlightStatus, on_status, opts: FlyOptions) -> None:
    if opts.download_log and opts.log_dir is not None and not ap.rec.state.armed:
        status.phase = "log download"
        on_status(status)
        time.sleep(1.0)  # ArduPilot closes the log a moment after the disarm
        path = ap.download_log(opts.log_dir)
        if path is not None:
            status.logs.append(path)


def fly_mission(m: Mission, api_url: str, recorder: LinkRecorder,
                on_status: Callable[[FlightStatus], None] = lambda s: None,
                link_timeout_s: float = 3.0,
                battery_change: Callable[[int], None] | None = None,
                forward_to: str | None = None, options: FlyOptions | None = None
                ) -> FlightStatus:
    """Fly every sortie of ``m`` on the vehicle at ``api_url``; returns the last status.

    ArduPilot: ``recorder`` must read the vehicle's own link (``api_url`` is only named in
    messages); commands go out on it. PX4: MAVSDK connects to ``api_url``;
    ``forward_to`` is a MAVSDK URL where MAVSDK forwards the vehicle's stream for the
    recorder, when the recorder cannot listen to the vehicle itself.
    """
    opts = options or FlyOptions(link_timeout_s=link_timeout_s)
    status = FlightStatus(sorties=len(m.sorties))
    if m.vehicle.autopilot == "ardupilot":
        _fly_ardupilot(m, api_url, recorder, status, on_status, opts, battery_change)
    else:
        _run_async(_fly_px4_watched(m, api_url, recorder, status, on_status, opts,
                                    battery_change, forward_to))
    status.phase = "done"
    on_status(status)
    return status


class _DaemonExecutor(concurrent.futures.ThreadPoolExecutor):
    """Each call in its own daemon thread: a MAVSDK call blocked in C on a vehicle that
    went silent must not keep fly-plan from ending (asyncio.run and the interpreter's
    exit both join the default executor's threads)."""

    def submit(self, fn, /, *args, **kwargs):
        f = concurrent.futures.Future()

        def run():
            if f.set_running_or_notify_cancel():
                try:
                    f.set_result(fn(*args, **kwargs))
                except BaseException as e:  # handed to the awaiting coroutine
                    f.set_exception(e)
        threading.Thread(target=run, daemon=True, name="fly-plan-mavsdk").start()
        return f

    def shutdown(self, wait=True, *, cancel_futures=False):
        pass


def _run_async(coro):
    """asyncio.run without waiting for blocked executor threads on the way out."""
    loop = asyncio.new_event_loop()
    loop.set_default_executor(_DaemonExecutor(max_workers=1))
    try:
        return loop.run_until_complete(coro)
    finally:
        for t in asyncio.all_tasks(loop):
            t.cancel()
        loop.run_until_complete(asyncio.sleep(0))
        loop.close()


async def _fly_px4_watched(m, url, rec, status, on_status, opts, battery_change, forward_to):
    """The PX4 flight, cut short when the recorder hears nothing (MAVSDK may block)."""
    fly = asyncio.create_task(_fly_px4(m, url, rec, status, on_status, opts,
                                       battery_change, forward_to))
    while not fly.done():
        await asyncio.wait({fly}, timeout=0.2)
        if fly.done():
            break
        if not rec.heard.is_set() and time.monotonic() - rec.started_at > 20.0:
            fly.cancel()
            raise FlightError("the flight record hears no MAVLink from the vehicle after 20 s")
        if rec.heard.is_set() and rec.silence_s > opts.link_timeout_s:
            fly.cancel()
            raise FlightError(
                f"lost the vehicle: no MAVLink for {rec.silence_s:.1f} s during "
                f"{status.phase} (sortie {status.sortie}/{status.sorties}, "
                f"{status.photos} photos recorded)")
    fly.result()


__all__ = ["FlightAborted", "FlightError", "FlightStatus", "FlyOptions", "PreflightError",
           "fly_mission", "parse_connect_url", "pymavlink_url"]
