"""The main job, ``fly-plan SITE.yaml``: plan, fly (built-in SITL unless told otherwise),
record every executed camera pose, and re-score the flight against the plan."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable

import numpy as np

from flyplan import __version__
from flyplan.actions.plan import default_out_dir, home_lla, make_mission, plan_site
from flyplan.actions.sorties import home_path_terrain_max_amsl_m, resume_state
from flyplan.reports.markdown import rescore_markdown
from mission.build import Mission
from mission.errors import MissionError
from mission.files.atomic import write_json_atomic, write_text_atomic
from mission.files.planfile import read_plans
from mission.frames import angle_between_deg
from mission.flight.errors import FlightAborted, FlightError, TakenOver
from mission.flight.fly import (FlightStatus, FlyOptions, fly_mission, parse_connect_url,
                                pymavlink_url)
from mission.flight.gaps import recover_lost_photos
from mission.flight.mqtt import MqttConfig, MqttPublisher, check_broker, mqtt_from_url
from mission.flight.record import FlightRecord, LinkRecorder
from mission.flight.signing import (SigningRelay, mismatch_hint, read_signing_key, sign_link,
                                    signing_counts)
from mission.rescore import captures_to_views, rescore
from mission.site import SiteBundle, load_site
from sitl import Faults, SimConfig, SimVehicle
from sitl.errors import SitlError

SITL_SEED = 1
LAST_MESSAGES_S = 0.5  # after the mission: the last capture and track lines arrive
FULL_BATTERY_PERCENT = 100.0
REPORT_MARKER = "\n## Flight re-score"


@dataclass(frozen=True)
class FlightOptions:
    """How to fly. ``connect``: a vehicle URL (MAVSDK syntax) instead of the built-in SITL;
    MAVSDK then forwards the vehicle's stream to the flight recorder (ArduPilot, flown
    over pymavlink: the record listens on ``record_url``, default udpin:127.0.0.1:14550).
    ``render_photos``: render the photo of every capture into ``flight/photos/`` (the
    simulated camera: true pose, recorded pose in the tags). ``sitl_faults``: faults the
    built-in vehicle injects. ``on_interrupt``: what a Ctrl-C / SIGTERM during the flight
    commands (rtl, hold, land, none); the record is kept, what was flown re-scored, and
    :class:`~mission.flight.fly.FlightAborted` raised. ``set_params``: let the
    pre-flight check set the camera/gimbal parameters it finds wrong. ``download_log``:
    fetch the autopilot's own log after landing (a --connect vehicle) and re-score it.
    ``mqtt_*_file``: the broker's CA and a client certificate and key (TLS).
    ``signing_key_file``: MAVLink 2 signing (:mod:`mission.flight.signing`).
    ``overrides``: pre-flight checks (:mod:`mission.flight.checklist`) that may fail;
    ``resume``: go on with the run in the output folder (its plan and record) from the
    first photo not taken; ``rerun_url``: the viewer of ``rerun_mode`` spawn/connect."""

    connect: str | None = None
    autopilot: str | None = None
    speedup: float = 25.0
    mqtt_url: str | None = None
    rerun_mode: str = "save"
    record_url: str | None = None
    sitl_faults: Faults | None = None
    sitl_wind: tuple[float, float, float] | None = None  # m/s, from deg, gust m/s
    render_photos: bool = False
    on_interrupt: str = "rtl"
    set_params: bool = False
    download_log: bool = True
    mqtt_ca_file: str | None = None
    mqtt_cert_file: str | None = None
    mqtt_key_file: str | None = None
    signing_key_file: str | None = None
    overrides: tuple[str, ...] = ()
    resume: bool = False
    rerun_url: str | None = None


@dataclass
class FlightHooks:
    """Callbacks: ``on_status(FlightStatus)`` while flying, ``progress(gen, best, mean)``
    while optimising, ``listeners`` of the flight record, and ``vehicle_hook(vehicle)``,
    which sees the built-in vehicle once started (tests use it to inject faults).
    ``operator``: the pilot at the console (:class:`flyplan.cli.operator.Operator`:
    checklist shown, confirmation before arming, battery swaps, keys in flight); None
    flies unattended."""

    on_status: Callable = lambda s: None
    progress: Callable[[int, float, float], None] | None = None
    listeners: list = field(default_factory=list)
    vehicle_hook: Callable | None = None
    operator: object | None = None


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def check_connect_url(url: str) -> str:
    """``url`` when it is a vehicle URL fly-plan can fly (MAVSDK syntax), else one line."""
    try:
        parse_connect_url(url)
    except FlightError as e:
        raise SitlError(str(e)) from None
    return url


def site_fingerprint(site_path: Path) -> str:
    """Hash of the site file and the code version: a plan is re-used while it is equal."""
    h = hashlib.sha256(Path(site_path).read_bytes())
    h.update(__version__.encode())
    return h.hexdigest()


def plan_or_reuse(bundle: SiteBundle, out_dir: Path, progress=None,
                  timings: dict[str, float] | None = None) -> tuple[np.ndarray, dict, bool]:
    """The optimised views (tour order) and report, re-using ``out_dir`` when it is current
    (``timings``: stages already timed, such as loading the site, for ``timings_s``)."""
    fp = site_fingerprint(bundle.config.path)
    report_path, plan_path = out_dir / "report.json", out_dir / "plan.json"
    if report_path.is_file() and plan_path.is_file():
        try:
            report = json.loads(report_path.read_text())
            if report.get("fingerprint") == fp:
                return read_plans(plan_path, bundle.frame)["optimized"], report, True
        except (ValueError, KeyError, MissionError):
            pass  # an unreadable old plan is planned again
    report = plan_site(bundle, out_dir, progress, timings)
    report["fingerprint"] = fp
    write_json_atomic(report_path, report)
    return read_plans(plan_path, bundle.frame)["optimized"], report, False


@dataclass
class _FlightLink:
    """Where the flight goes: the MAVSDK/pymavlink URL, the recorder's URL (pymavlink) and
    baud, where MAVSDK forwards the vehicle's stream, and the built-in vehicle (None with
    --connect). ArduPilot is commanded over the recorder's own link (one reader)."""

    url: str
    record_url: str
    forward_to: str | None = None
    vehicle: SimVehicle | None = None
    record_baud: int = 57600
    signing_key: bytes | None = None   # the recorder's link is signed with it
    relay: SigningRelay | None = None  # MAVSDK's way to a signing vehicle


def _signed(link: _FlightLink, autopilot: str, key: bytes | None) -> _FlightLink:
    """With a signing key: the recorder's own link to the vehicle is signed (ArduPilot is
    commanded on it); MAVSDK, which cannot sign, reaches the vehicle through a
    :class:`SigningRelay` on 127.0.0.1, which also feeds the recorder where MAVSDK's
    forwarding did."""
    if key is None:
        return link
    if autopilot == "ardupilot":
        return replace(link, signing_key=key)
    dev, baud = pymavlink_url(link.url)
    mavsdk_port = free_udp_port()
    peers, record_url, record_key = [mavsdk_port], link.record_url, key
    if link.forward_to is not None:
        rec_port = free_udp_port()
        peers.append(rec_port)
        record_url, record_key = f"udpin:127.0.0.1:{rec_port}", None
    return replace(link, url=f"udpin://127.0.0.1:{mavsdk_port}", record_url=record_url,
                   forward_to=None, signing_key=record_key,
                   relay=SigningRelay(dev, baud, key, peers))


def _builtin_vehicle(home: dict, autopilot: str, opts: FlightOptions, battery_minutes: float,
                     flight_dir: Path, key: bytes | None = None) -> _FlightLink:
    api, gcs = free_udp_port(), free_udp_port()
    log_name = "onboard.ulg" if autopilot == "px4" else "onboard.bin"
    k = 2
    while opts.resume and (flight_dir / log_name).exists():  # each run its own log
        log_name = f"onboard_{k}{log_name[-4:]}" if k == 2 else \
            log_name.replace(f"_{k - 1}.", f"_{k}.")
        k += 1
    cfg = SimConfig(autopilot=autopilot, home_lat_deg=home["lat_deg"],
                    home_lon_deg=home["lon_deg"], home_alt_amsl_m=home["alt_amsl_m"],
                    speedup=opts.speedup, seed=SITL_SEED, api_port=api, gcs_port=gcs,
                    battery_minutes=battery_minutes, onboard_log=str(flight_dir / log_name),
                    signing_key=key)
    if opts.sitl_faults is not None:
        cfg.faults = opts.sitl_faults
    if opts.sitl_wind is not None:
        from mission.frames import wind_components_m_s
        speed, from_deg, cfg.gust_m_s = opts.sitl_wind
        cfg.wind_e_m_s, cfg.wind_n_m_s = wind_components_m_s(speed, from_deg)
    record = api if autopilot == "ardupilot" else gcs
    return _FlightLink(f"udpin://0.0.0.0:{api}", f"udpin:127.0.0.1:{record}", None,
                       SimVehicle(cfg))


def _link(home: dict, autopilot: str, opts: FlightOptions, battery_minutes: float,
          flight_dir: Path, key: bytes | None = None) -> _FlightLink:
    """The built-in vehicle, or the links to the vehicle at ``opts.connect`` (signed
    with ``key`` when there is one)."""
    return _signed(_unsigned_link(home, autopilot, opts, battery_minutes, flight_dir, key),
                   autopilot, key)


def _unsigned_link(home: dict, autopilot: str, opts: FlightOptions, battery_minutes: float,
                   flight_dir: Path, key: bytes | None) -> _FlightLink:
    if opts.connect is None:
        return _builtin_vehicle(home, autopilot, opts, battery_minutes, flight_dir, key)
    if autopilot == "ardupilot":
        dev, baud = pymavlink_url(opts.connect)
        return _FlightLink(opts.connect, dev, record_baud=baud)
    if opts.record_url is not None:
        return _FlightLink(opts.connect, opts.record_url)
    # MAVSDK forwards everything it hears from the vehicle to the recorder's port.
    port = free_udp_port()
    return _FlightLink(opts.connect, f"udpin:127.0.0.1:{port}", f"udpout://127.0.0.1:{port}")


def mqtt_config(bundle: SiteBundle, opts: FlightOptions) -> MqttConfig | None:
    """The broker to publish to (``--mqtt`` over the site file's), with its TLS files,
    checked once: a broker that refuses the credentials or the certificate is a one-line
    error before anything flies; one that cannot be reached only warns later."""
    cfg = mqtt_from_url(opts.mqtt_url) if opts.mqtt_url else bundle.config.mqtt
    if cfg is None:
        return None
    cfg = cfg.with_files(opts.mqtt_ca_file, opts.mqtt_cert_file, opts.mqtt_key_file)
    check_broker(cfg)
    return cfg


def _publisher(bundle: SiteBundle, mqtt_cfg: MqttConfig | None, record: FlightRecord,
               hooks: FlightHooks) -> tuple[MqttPublisher | None, Callable]:
    """The MQTT publisher (or None) and the status callback that also publishes."""
    if mqtt_cfg is None:
        return None, hooks.on_status
    publisher = MqttPublisher(mqtt_cfg, bundle.site.name,
                              warn=lambda text: record.event("mqtt", text)).start()
    record.listeners.append(publisher.listener)

    def on_status(s):
        publisher.put("progress", {"sortie": s.sortie, "sorties": s.sorties,
                                   "current": s.current, "total": s.total, "photos": s.photos,
                                   "battery_percent": s.battery_percent, "phase": s.phase})
        hooks.on_status(s)
    return publisher, on_status


def _fly(mission: Mission, link: _FlightLink, record: FlightRecord, on_status: Callable,
         hooks: FlightHooks, start_text: str, reused: bool, opts: FlightOptions,
         flight_dir: Path, terrain_max_m: float | None = None
         ) -> tuple[FlightStatus | None, FlightAborted | None]:
    """Start the recorder (and the built-in vehicle), fly every sortie, stop them all;
    (the last status, the interrupt when there was one)."""
    try:
        recorder = LinkRecorder(link.record_url, record, baud=link.record_baud).start()
    except OSError as e:  # refused TCP, missing serial device, port in use
        if link.relay is not None:
            link.relay.stop()
        record.event("error", f"cannot open {link.url}: {e}")
        raise FlightError(f"cannot open {link.url}: {e.strerror or e}") from None
    sign_link(recorder.conn, link.signing_key)
    if link.relay is not None:
        link.relay.start()
    vehicle = link.vehicle
    operator = hooks.operator
    fly_opts = FlyOptions(on_interrupt=opts.on_interrupt, set_params=opts.set_params,
                          download_log=opts.download_log and opts.connect is not None,
                          log_dir=flight_dir, overrides=tuple(opts.overrides),
                          home_path_terrain_max_amsl_m=terrain_max_m,
                          on_checklist=lambda checks: _show_checklist(checks, flight_dir,
                                                                      operator),
                          before_arm=getattr(operator, "confirm_arming", None),
                          on_wind_aloft=getattr(operator, "wind_question", None))
    restore = _catch_interrupts(recorder)
    status = aborted = None
    try:
        if vehicle is not None:
            vehicle.start()
            if hooks.vehicle_hook is not None:
                hooks.vehicle_hook(vehicle)
        record.event("start", start_text, plan_reused=reused)
        if operator is not None:
            operator.attach(recorder, mission, autopilot=mission.vehicle.autopilot)

        def battery_change(k: int) -> None:
            record.event("battery", f"battery change before sortie {k}")
            if operator is not None:
                operator.battery_swap(k)  # the pilot swaps the pack and says so
            if vehicle is not None:
                vehicle.battery = FULL_BATTERY_PERCENT  # the simulated swap
        try:
            status = fly_mission(mission, link.url, recorder, on_status,
                                 battery_change=battery_change, forward_to=link.forward_to,
                                 options=fly_opts)
        except FlightAborted as e:  # or TakenOver: the vehicle is down, its log fetched
            aborted, status = e, getattr(e, "status", None)
            record.event("aborted", str(e), action=e.action)
        except FlightError as e:
            hint = mismatch_hint([recorder.conn if link.signing_key else None,
                                  link.relay.conn if link.relay else None])
            if hint is None:
                raise
            raise FlightError(f"{e}; {hint}") from None
        time.sleep(LAST_MESSAGES_S)
    finally:
        if operator is not None:
            operator.detach()
        restore()
        _link_events(record, recorder, link)
        recorder.stop()
        if link.relay is not None:
            link.relay.stop()
        if vehicle is not None:
            vehicle.stop()
    return status, aborted


def _show_checklist(checks, flight_dir: Path, operator) -> None:
    """Save the checklist as printed (flight/checklist.txt) and show it to the pilot."""
    from mission.flight.checklist import table_text
    write_text_atomic(flight_dir / "checklist.txt", table_text(checks))
    if operator is not None:
        operator.show_checklist(checks)


def _link_events(record: FlightRecord, recorder: LinkRecorder, link: _FlightLink) -> None:
    """What our pymavlink links to the vehicle carried (bytes a second each way, e.g. to
    see a stream fits a radio) and, when signed, what they accepted and rejected."""
    wall_s = max(time.monotonic() - recorder.started_at, 1e-3)
    for name, conn, sent in (("record link", recorder.conn, None),
                             ("relay", link.relay.conn if link.relay else None,
                              link.relay.counts["bytes_to_vehicle"] if link.relay else 0)):
        if conn is None:
            continue
        got = conn.mav.total_bytes_received
        sent = conn.mav.total_bytes_sent if sent is None else sent
        record.event("link", f"{name}: {got / wall_s:.0f} B/s received, {sent / wall_s:.0f} "
                     f"B/s sent over {wall_s:.0f} s", bytes_received=got, bytes_sent=sent)
        if conn.mav.signing.secret_key is not None:
            record.event("signing", f"{name}: {signing_counts(conn.mav)}")


def _catch_interrupts(recorder: LinkRecorder) -> Callable[[], None]:
    """SIGINT/SIGTERM during the flight ask the flyer to stop (it commands the interrupt
    action and waits for the vehicle's answer); a second one leaves at once: every record
    file is flushed line by line, so nothing is lost. Returns the undo."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    hits = []

    def handler(signum, frame):
        hits.append(signum)
        if len(hits) > 1:
            os.write(2, b"fly-plan: interrupted twice: leaving now, the record is kept\n")
            os._exit(130)
        os.write(2, b"fly-plan: interrupt: commanding the vehicle (Ctrl-C again to leave "
                    b"at once)\n")
        recorder.abort.set()
    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore():
        for sig, h in old.items():
            signal.signal(sig, h)
    return restore


def rescore_autopilot_log(bundle: SiteBundle, views: np.ndarray, path: Path,
                          captures: list[dict]) -> dict:
    """Re-score the autopilot's own log (matched in flight order) and compare it, photo by
    photo, with the flight record."""
    from flyplan.actions.rescore import load_poses, usable_poses
    try:
        poses = usable_poses(load_poses(path), bundle)
    except MissionError as e:
        return {"path": str(path), "error": str(e)}
    recs = []
    for k, p in enumerate(poses):
        rec = p.to_json()
        rec["image_index"] = k
        recs.append(rec)
    res = rescore(bundle, views, recs, match="order")
    out = {"path": str(path), "photos_taken": res["photos_taken"],
           "executed": res["executed"], "pose_errors": res.get("pose_errors")}
    pairs = list(zip(captures, recs))
    if pairs:
        d_pos, d_az, d_el, d_dir = [], [], [], []
        for c, r in pairs:
            e1, n1 = bundle.frame.lonlat2enu(c["lon_deg"], c["lat_deg"])
            e2, n2 = bundle.frame.lonlat2enu(r["lon_deg"], r["lat_deg"])
            dz = (c["alt_amsl_m"] or 0.0) - (r["alt_amsl_m"] or 0.0)
            d_pos.append(float(np.sqrt((e1 - e2) ** 2 + (n1 - n2) ** 2 + dz ** 2)))
            d_az.append(abs((c["azimuth_deg"] - r["azimuth_deg"] + 180.0) % 360.0 - 180.0))
            d_el.append(abs(c["elevation_deg"] - r["elevation_deg"]))
            d_dir.append(angle_between_deg(c["azimuth_deg"], c["elevation_deg"],
                                           r["azimuth_deg"], r["elevation_deg"]))
        out["record_vs_log"] = {"matched": len(pairs), "position_m_max": round(max(d_pos), 3),
                                "azimuth_deg_max": round(max(d_az), 3),
                                "elevation_deg_max": round(max(d_el), 3),
                                # near nadir the axis's azimuth turns with any lean: the
                                # direction is what agrees or not
                                "direction_deg_max": round(max(d_dir), 3)}
    return out


def _vehicle_logs(link: _FlightLink, status: FlightStatus | None) -> list[Path]:
    """The vehicle's own logs of this flight: downloaded, or the built-in vehicle's."""
    logs = list(status.logs) if status is not None else []
    if link.vehicle is not None and link.vehicle.cfg.onboard_log:
        logs.append(Path(link.vehicle.cfg.onboard_log))
    return logs


def _write_sitl_truth(vehicle: SimVehicle, flight_dir: Path, offset: int = 0,
                      append: bool = False) -> None:
    """Where the built-in vehicle really was at each photo (for simulate --flight); a
    resumed run adds its photos, numbered as the record numbers them."""
    path = flight_dir / "sitl_truth.jsonl"
    old = path.read_text() if append and path.is_file() else ""
    write_text_atomic(path, old + "".join(
        json.dumps({"image_index": c["image_index"] + offset,
                    "true_lat_deg": c["true_lat_deg"],
                    "true_lon_deg": c["true_lon_deg"],
                    "true_alt_amsl_m": c["true_alt_amsl_m"],
                    # the camera's true direction (a servo mount's, composed)
                    "true_azimuth_deg": round(c["azimuth_deg"] % 360.0, 3),
                    "true_elevation_deg": round(c["elevation_deg"], 3)}) + "\n"
        for c in vehicle.captures))


def _rerun(bundle: SiteBundle, views: np.ndarray, record: FlightRecord, flight_dir: Path,
           live=None) -> None:
    """flight.rrd, and the whole flight to the live viewer (``live``) when there is one."""
    from mission.flight.rerun_log import log_flight
    sc = bundle.site.scorer()
    ev = captures_to_views(record.captures, bundle)
    track = [json.loads(line) for line in (flight_dir / "track.jsonl").read_text()
             .splitlines() if line.strip()]
    args = (views, sc.score(views), ev if len(ev) else None,
            sc.score(ev) if len(ev) else None, track)
    log_flight(flight_dir / "flight.rrd", bundle.site, *args)
    if live is not None:
        live.finish(*args)


def _live_view(bundle: SiteBundle, views: np.ndarray, opts: FlightOptions, record):
    """The live viewer for --rerun spawn|connect, fed by the flight record; None else."""
    if opts.rerun_mode not in ("spawn", "connect"):
        return None
    from mission.flight.rerun_log import LiveView
    live = LiveView(opts.rerun_mode, opts.rerun_url, bundle.site, views)
    record.listeners.append(live.listener)
    record.event("rerun", f"live view: {opts.rerun_mode} {live.url}")
    return live


def _load(site_file: str, autopilot: str | None) -> SiteBundle:
    bundle = load_site(site_file)
    if autopilot is None:
        return bundle
    return replace(bundle, config=replace(
        bundle.config, vehicle=replace(bundle.config.vehicle, autopilot=autopilot)))


def _finish(bundle: SiteBundle, views: np.ndarray, record: FlightRecord, out: Path,
            opts: FlightOptions, report: dict, t0: float, status: FlightStatus | None = None,
            aborted: FlightAborted | None = None, live=None, site_file: str = "SITE",
            done: int = 0) -> dict:
    """Render the photos (when asked), re-score, log to Rerun, write rescore.json and
    the report's flight section. ``done``: the photos earlier runs took (--resume)."""
    flight_dir = out / "flight"
    if opts.render_photos and record.captures:
        from reconstruction.photos import render_flight_photos
        render_flight_photos(bundle, flight_dir)
    result = rescore(bundle, views, record.captures)
    if opts.rerun_mode != "off":
        _rerun(bundle, views, record, flight_dir, live)
    result["flight_seconds"] = round(time.monotonic() - t0, 2)
    result["home"] = report["home"]
    if status is not None and status.logs:
        # the vehicle's log holds this run's photos only (a new log each arming): they
        # are the plan's and the record's from photo ``done`` on
        result["autopilot_log"] = rescore_autopilot_log(bundle, views[done:],
                                                        status.logs[-1],
                                                        record.captures[done:])
    if "refly_needed_points" in result:  # the command that recovers what was missed
        result["refly_command"] = (f"fly-plan refly {site_file} --executed "
                                   f"{flight_dir / 'captures.jsonl'} --out {out / 'refly'}")
    if aborted is not None:
        result["aborted"] = str(aborted)
        result["interruption"] = _interruption(aborted, site_file, out, result)
        result["resume_command"] = result["interruption"]["resume_command"]
    from flyplan.actions.rescore import write_error_model
    write_error_model(result, flight_dir, bundle.config.vehicle.autopilot)  # labels it too
    write_json_atomic(flight_dir / "rescore.json", result)
    md = (out / "report.md").read_text() if (out / "report.md").exists() else ""
    write_text_atomic(out / "report.md", md.split(REPORT_MARKER)[0] + rescore_markdown(result))
    return result


def run_flight(site_file: str, out_dir: str | None = None, hooks: FlightHooks | None = None,
               **options) -> dict:
    """Plan (or re-use the plan), fly it, record, re-score; returns the re-score dict.

    ``options`` are the fields of :class:`FlightOptions`; ``hooks`` the callbacks of
    :class:`FlightHooks` (the hooks' fields are also accepted as keywords)."""
    hook_fields = {k: options.pop(k) for k in list(options) if k in FlightHooks.__annotations__}
    hooks = hooks or FlightHooks(**hook_fields)
    opts = FlightOptions(**options)
    key = read_signing_key(opts.signing_key_file) if opts.signing_key_file else None
    t_load = time.perf_counter()
    bundle = _load(site_file, opts.autopilot)
    timings = {"load": round(time.perf_counter() - t_load, 3)}
    mqtt_cfg = mqtt_config(bundle, opts)
    out = Path(out_dir) if out_dir else default_out_dir(bundle)
    out.mkdir(parents=True, exist_ok=True)
    done = 0
    if opts.resume:  # the earlier run's plan; only the photos not yet taken are flown
        views, report, done = resume_state(out, bundle.frame)
        reused = True
        mission = make_mission(bundle, views[done:])
    else:
        views, report, reused = plan_or_reuse(bundle, out, hooks.progress, timings)
        mission = make_mission(bundle, views)
    report["home"] = home_lla(bundle)
    write_json_atomic(out / "report.json", report)
    record = FlightRecord(out / "flight", bundle.frame, bundle.home_alt_amsl_m,
                          append=opts.resume)
    record.listeners.extend(hooks.listeners)
    if opts.resume:
        record.event("resume", f"resuming at photo {len(record.captures) + 1} of "
                     f"{len(views)}", photos_taken=len(record.captures))
    ap = bundle.config.vehicle.autopilot
    link = _link(report["home"], ap, opts, bundle.config.vehicle.battery_minutes, out / "flight",
                 key)
    t0 = time.monotonic()
    live = _live_view(bundle, views, opts, record)
    publisher, on_status = _publisher(bundle, mqtt_cfg, record, hooks)
    try:
        status, aborted = _fly(mission, link, record, on_status, hooks,
                               f"flying {bundle.site.name}: {mission.n_photos} photos in "
                               f"{len(mission.sorties)} sortie(s), autopilot {ap}", reused,
                               opts, out / "flight",
                               home_path_terrain_max_amsl_m(bundle, mission))
        recover_lost_photos(record, _vehicle_logs(link, status), mission.n_photos)
    finally:
        if publisher is not None:
            publisher.stop()
        record.close()
    if link.vehicle is not None:
        _write_sitl_truth(link.vehicle, out / "flight", record.index_offset, opts.resume)
    result = _finish(bundle, views, record, out, opts, report, t0, status, aborted, live,
                     site_file, done)
    if aborted is not None:  # after the re-score of what was flown: exit 130 (4)
        raise _with_resume_hint(aborted, result)
    return result


def _with_resume_hint(aborted: FlightAborted, result: dict) -> FlightAborted:
    """The error that ends the run, with the photos left and the command that flies them."""
    left = result["photos_planned"] - result["photos_taken"]
    if left <= 0:
        return aborted
    aborted.args = (f"{aborted}; {left} photo(s) left: {result['resume_command']}",)
    return aborted


def _interruption(aborted: FlightAborted, site_file: str, out: Path, result: dict) -> dict:
    """What ended the flight early, for rescore.json and the report."""
    out_d = {"text": str(aborted), "action": aborted.action,
             "photos_taken": result["photos_taken"],
             "photos_left": result["photos_planned"] - result["photos_taken"],
             "resume_command": f"fly-plan fly {site_file} --resume {out}"}
    if isinstance(aborted, TakenOver):
        out_d.update(by=aborted.by, reason=aborted.reason, mode=aborted.mode,
                     sortie=aborted.sortie)
    return out_d
