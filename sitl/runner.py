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
from dataclasses import replace
from pathlib import Path
from typing import Callable

import numpy as np

from mission.errors import MissionError
from mission.mqtt import MqttPublisher, mqtt_from_url
from mission.planfile import read_plans, write_json_atomic, write_text_atomic
from sitl.errors import SitlError

CODE_VERSION = "0.1.0"


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def site_fingerprint(site_path: Path) -> str:
    """Hash of the site file and the code version: a plan is re-used while it is equal."""
    h = hashlib.sha256(Path(site_path).read_bytes())
    h.update(CODE_VERSION.encode())
    return h.hexdigest()


def plan_or_reuse(bundle, out_dir: Path, progress=None) -> tuple[np.ndarray, dict, bool]:
    """The optimised views (tour order) and report, re-using ``out_dir`` when it is current."""
    from mission.planning import plan_site
    fp = site_fingerprint(bundle.config.path)
    report_path, plan_path = out_dir / "report.json", out_dir / "plan.json"
    if report_path.is_file() and plan_path.is_file():
        try:
            report = json.loads(report_path.read_text())
            if report.get("fingerprint") == fp:
                return read_plans(plan_path, bundle.frame)["optimized"], report, True
        except (ValueError, KeyError, MissionError):
            pass  # an unreadable old plan is planned again
    report = plan_site(bundle, out_dir, progress)
    report["fingerprint"] = fp
    write_json_atomic(report_path, report)
    return read_plans(plan_path, bundle.frame)["optimized"], report, False


def run_flight(site_file: str, out_dir: str | None = None, connect: str | None = None,
               autopilot: str | None = None, speedup: float = 25.0,
               on_status: Callable = lambda s: None, progress=None,
               listeners: list | None = None, vehicle_hook: Callable | None = None,
               mqtt_url: str | None = None, rerun_mode: str = "save",
               record_url: str | None = None, sitl_faults=None,
               render_photos: bool = False, on_interrupt: str = "rtl",
               set_params: bool = False, download_log: bool = True) -> dict:
    """Plan (or re-use the plan), fly it, record, re-score; returns the re-score dict.

    ``render_photos``: render the photo of every capture into ``flight/photos/`` (the
    simulated camera: true pose, recorded pose in the tags). ``connect``: a vehicle URL (MAVSDK syntax) instead of the built-in SITL; MAVSDK then
    forwards the vehicle's stream to the flight recorder (ArduPilot, flown over pymavlink:
    the record listens on ``record_url``, default udpin:127.0.0.1:14550). ``vehicle_hook(vehicle)`` sees the built-in vehicle once started (tests use it
    to inject faults). ``on_interrupt``: what a Ctrl-C / SIGTERM during the flight commands
    (rtl, hold, land, none); the record is kept, what was flown re-scored, and
    :class:`mission.fly.FlightAborted` raised. ``set_params``: let the pre-flight check
    set the camera/gimbal parameters it finds wrong. ``download_log``: fetch the
    autopilot's own log after landing (a --connect vehicle) and re-score it too.
    """
    from mission.fly import (FlightAborted, FlightError, FlyOptions, fly_mission,
                             pymavlink_url)
    from mission.planning import make_mission
    from mission.record import FlightRecord, LinkRecorder
    from mission.rescore import rescore, rescore_markdown
    from mission.site import load_site
    from sitl.vehicle import SimConfig, SimVehicle

    bundle = load_site(site_file)
    if autopilot is not None:
        bundle = replace(bundle, config=replace(
            bundle.config, vehicle=replace(bundle.config.vehicle, autopilot=autopilot)))
    out = Path(out_dir or Path("out") / bundle.site.name)
    out.mkdir(parents=True, exist_ok=True)
    views, report, reused = plan_or_reuse(bundle, out, progress)
    mission = make_mission(bundle, views)
    if isinstance(mission, Exception):
        raise mission
    lon, lat = bundle.frame.enu2lonlat(*bundle.site.home_enu_m[:2])
    home = (float(lat), float(lon), float(bundle.home_alt_amsl_m))
    report["home"] = {"lat_deg": home[0], "lon_deg": home[1], "alt_amsl_m": home[2]}
    write_json_atomic(out / "report.json", report)
    record = FlightRecord(out / "flight", bundle.frame, bundle.home_alt_amsl_m)
    record.listeners.extend(listeners or [])
    publisher = None
    mqtt_cfg = mqtt_from_url(mqtt_url) if mqtt_url else bundle.config.mqtt
    if mqtt_cfg is not None:
        publisher = MqttPublisher(mqtt_cfg, bundle.site.name,
                                  warn=lambda text: record.event("mqtt", text)).start()
        record.listeners.append(publisher.listener)
        user_status = on_status

        def on_status(s):  # noqa: F811 - wraps the caller's
            publisher.put("progress", {"sortie": s.sortie, "sorties": s.sorties,
                                       "current": s.current, "total": s.total,
                                       "photos": s.photos, "battery_percent":
                                       s.battery_percent, "phase": s.phase})
            user_status(s)
    vehicle = None
    ap = bundle.config.vehicle.autopilot
    if connect is None:
        api, gcs = free_udp_port(), free_udp_port()
        vehicle = SimVehicle(SimConfig(autopilot=ap, home_lat_deg=home[0], home_lon_deg=home[1],
                                       home_alt_amsl_m=home[2], speedup=speedup, seed=1,
                                       api_port=api, gcs_port=gcs,
                                       battery_minutes=bundle.config.vehicle.battery_minutes,
                                       onboard_log=str(out / "flight" / (
                                           "onboard.ulg" if ap == "px4" else "onboard.bin"))))
        if sitl_faults is not None:
            vehicle.cfg.faults = sitl_faults
        url = f"udpin://0.0.0.0:{api}"
        # ArduPilot: the flyer commands over the link the recorder reads (one reader).
        rec_url = (f"udpin:127.0.0.1:{api}", 57600) if ap == "ardupilot" else \
            (f"udpin:127.0.0.1:{gcs}", 57600)
        forward_to = None
    elif ap == "ardupilot":
        url, rec_url, forward_to = connect, pymavlink_url(connect), None
    elif record_url is not None:
        url, rec_url, forward_to = connect, (record_url, 57600), None
    else:
        # MAVSDK forwards everything it hears from the vehicle to the recorder's port.
        port = free_udp_port()
        url, rec_url = connect, (f"udpin:127.0.0.1:{port}", 57600)
        forward_to = f"udpout://127.0.0.1:{port}"
    opts = FlyOptions(on_interrupt=on_interrupt, set_params=set_params,
                      download_log=download_log and connect is not None,
                      log_dir=out / "flight")
    try:
        recorder = LinkRecorder(rec_url[0], record, baud=rec_url[1]).start()
    except OSError as e:  # refused TCP, missing serial device, port in use
        record.event("error", f"cannot open {connect or rec_url[0]}: {e}")
        record.close()
        if publisher is not None:
            publisher.stop()
        raise FlightError(f"cannot open {connect or rec_url[0]}: "
                          f"{e.strerror or e}") from None
    t0 = time.monotonic()
    aborted = None
    status = None
    restore = _catch_interrupts(recorder)
    try:
        if vehicle is not None:
            vehicle.start()
            if vehicle_hook is not None:
                vehicle_hook(vehicle)
        record.event("start", f"flying {bundle.site.name}: {mission.n_photos} photos in "
                     f"{len(mission.sorties)} sortie(s), autopilot {ap}",
                     plan_reused=reused)

        def battery_change(k: int) -> None:
            record.event("battery", f"battery change before sortie {k}")
            if vehicle is not None:
                vehicle.battery = 100.0  # the pilot swaps the pack
        try:
            status = fly_mission(mission, url, recorder, on_status,
                                 battery_change=battery_change, forward_to=forward_to,
                                 options=opts)
        except FlightAborted as e:
            aborted = e
            record.event("aborted", str(e), action=e.action)
        time.sleep(0.5)  # the last capture and track lines
    finally:
        restore()
        recorder.stop()
        if vehicle is not None:
            vehicle.stop()
        if publisher is not None:
            publisher.stop()
        record.close()
    if vehicle is not None:
        write_text_atomic(out / "flight" / "sitl_truth.jsonl", "".join(
            json.dumps({"image_index": c["image_index"], "true_lat_deg": c["true_lat_deg"],
                        "true_lon_deg": c["true_lon_deg"],
                        "true_alt_amsl_m": c["true_alt_amsl_m"]}) + "\n"
            for c in vehicle.captures))
    if render_photos and record.captures:
        from mission.simulate import render_flight_photos
        render_flight_photos(bundle, out / "flight")
    result = rescore(bundle, views, record.captures)
    if rerun_mode != "off":
        _rerun(bundle, views, record, out, rerun_mode)
    result["flight_seconds"] = round(time.monotonic() - t0, 2)
    result["home"] = report["home"]
    if status is not None and status.logs:
        result["autopilot_log"] = rescore_autopilot_log(bundle, views, status.logs[-1],
                                                        record.captures)
    if aborted is not None:
        result["aborted"] = str(aborted)
    write_json_atomic(out / "flight" / "rescore.json", result)
    md = (out / "report.md").read_text() if (out / "report.md").exists() else ""
    marker = "\n## Flight re-score"
    md = md.split(marker)[0] + rescore_markdown(result)
    write_text_atomic(out / "report.md", md)
    if aborted is not None:
        raise aborted
    return result


def _catch_interrupts(recorder) -> Callable[[], None]:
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


def rescore_autopilot_log(bundle, views, path: Path, captures: list[dict]) -> dict:
    """Re-score the autopilot's own log (matched in flight order) and compare it, photo by
    photo, with the flight record."""
    from mission.postflight import _records, load_poses, usable_poses
    from mission.rescore import rescore
    try:
        recs = _records(usable_poses(load_poses(path), bundle))
    except MissionError as e:
        return {"path": str(path), "error": str(e)}
    res = rescore(bundle, views, recs, match="order")
    out = {"path": str(path), "photos_taken": res["photos_taken"],
           "executed": res["executed"], "pose_errors": res.get("pose_errors")}
    pairs = list(zip(captures, recs))
    if pairs:
        d_pos, d_az, d_el = [], [], []
        for c, r in pairs:
            e1, n1 = bundle.frame.lonlat2enu(c["lon_deg"], c["lat_deg"])
            e2, n2 = bundle.frame.lonlat2enu(r["lon_deg"], r["lat_deg"])
            dz = (c["alt_amsl_m"] or 0.0) - (r["alt_amsl_m"] or 0.0)
            d_pos.append(float(np.sqrt((e1 - e2) ** 2 + (n1 - n2) ** 2 + dz ** 2)))
            d_az.append(abs((c["azimuth_deg"] - r["azimuth_deg"] + 180.0) % 360.0 - 180.0))
            d_el.append(abs(c["elevation_deg"] - r["elevation_deg"]))
        out["record_vs_log"] = {"matched": len(pairs), "position_m_max": round(max(d_pos), 3),
                                "azimuth_deg_max": round(max(d_az), 3),
                                "elevation_deg_max": round(max(d_el), 3)}
    return out


def _rerun(bundle, views, record, out: Path, mode: str) -> None:
    import json as _json

    from mission.rerun_log import log_flight
    from mission.rescore import captures_to_views
    sc = bundle.site.scorer()
    ev = captures_to_views(record.captures, bundle)
    track = [_json.loads(line) for line in (out / "flight" / "track.jsonl").read_text()
             .splitlines() if line.strip()]
    log_flight(out / "flight" / "flight.rrd", bundle, views, sc.score(views),
               ev if len(ev) else None, sc.score(ev) if len(ev) else None, track)
    if mode in ("spawn", "connect"):
        import rerun as rr
        if mode == "spawn":
            rr.spawn(connect=False)
        rec = rr.RecordingStream("fly-plan")
        rec.connect_grpc()
        rec.log_file_from_path(out / "flight" / "flight.rrd")


def check_connect_url(url: str) -> str:
    """``url`` when it is a MAVSDK connection URL fly-plan can use, else a one-line error."""
    from mission.fly import FlightError, parse_connect_url
    try:
        parse_connect_url(url)
    except FlightError as e:
        raise SitlError(str(e)) from None
    return url
