"""``fly-plan fly`` (and its short form ``fly-plan SITE.yaml``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import click

from flyplan.cli.options import WindType, json_option, site_argument
from flyplan.cli.operator import Operator
from flyplan.cli.progress import ConsoleProgress
from mission.flight.checklist import CHECKS


def _status_text(s) -> str:
    battery = s.battery_percent if s.battery_percent is not None else "?"
    return (f"sortie {s.sortie}/{s.sorties} {s.phase}, {s.photos} photos, battery "
            f"{battery} %")


def _print_result(result: dict) -> None:
    p, e, pe = result["planned"], result["executed"], result["pose_errors"]
    click.echo(f"flown in {result['flight_seconds']:.1f} s: {result['photos_taken']} of "
               f"{result['photos_planned']} photos")
    click.echo(f"planned : coverage {100 * p['coverage']:.2f} %, reconstructable "
               f"{100 * p['functional_coverage']:.2f} %")
    click.echo(f"executed: coverage {100 * e['coverage']:.2f} %, reconstructable "
               f"{100 * e['functional_coverage']:.2f} %  (flight record)")
    _print_autopilot_log(result.get("autopilot_log"))
    if pe["matched"]:
        click.echo(f"pose error: position median {pe['position_m']['median']:.2f} m "
                   f"(p95 {pe['position_m']['p95']:.2f}), azimuth median "
                   f"{pe['azimuth_deg']['median']:.2f} deg, elevation median "
                   f"{pe['elevation_deg']['median']:.2f} deg")
        _print_misses(result["photos"], pe.get("direction_miss_deg"))
    if "refly_command" in result:
        click.echo(f"executed reconstructable is {result['refly_needed_points']:.2f} points "
                   f"below the plan: {result['refly_command']}")


def _print_misses(photos: list[dict], stats: dict | None) -> None:
    """The camera's direction against the plan: median, worst, and why photos missed."""
    if not stats:
        return
    off = [p for p in photos if p.get("miss_reasons")]
    click.echo(f"camera direction off the plan: median {stats['median']:.1f} deg, max "
               f"{stats['max']:.1f} deg" + (f"; {len(off)} photo(s) off by 3 deg or more"
                                            if off else ""))
    for p in off[:10]:
        click.echo(f"  photo {p['image_index']}: {p['direction_miss_deg']:.1f} deg - "
                   f"{'; '.join(p['miss_reasons'])}")


def _print_autopilot_log(log: dict | None) -> None:
    """The autopilot's own log beside the record: its re-score and the largest gaps."""
    if not log:
        return
    if "executed" not in log:
        click.echo(f"autopilot log {log['path']}: {log['error']}")
        return
    a = log["executed"]
    click.echo(f"executed: coverage {100 * a['coverage']:.2f} %, reconstructable "
               f"{100 * a['functional_coverage']:.2f} %  (autopilot log "
               f"{Path(log['path']).name}: {log['photos_taken']} photos)")
    d = log.get("record_vs_log")
    if d:
        click.echo(f"record vs autopilot log: {d['matched']} photos, position <= "
                   f"{d['position_m_max']:.2f} m, direction <= "
                   f"{d.get('direction_deg_max', d['azimuth_deg_max']):.2f} deg, "
                   f"elevation <= {d['elevation_deg_max']:.2f} deg")


@click.command()
@site_argument()
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Output folder (default: out/<site name>).")
@click.option("--connect", metavar="URL", help="Fly a vehicle at this URL (udpin://0.0.0.0:14540 for PX4 "
              "SITL, serial:///dev/ttyACM0:57600) instead of the built-in SITL.")
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]),
              help="Override the site file's vehicle.autopilot.")
@click.option("--speedup", type=click.FloatRange(min=0.1, max=200), default=25.0,
              show_default=True, help="Built-in SITL speed-up.")
@click.option("--mqtt", "mqtt_url", metavar="URL",
              help="Publish telemetry to mqtt://[user:password@]host:port[/prefix] "
                   "(mqtts:// for TLS, port 8883).")
@click.option("--mqtt-ca", "mqtt_ca_file", metavar="FILE", type=click.Path(dir_okay=False),
              help="The MQTT broker's CA certificate (PEM; TLS on). Default: the system's.")
@click.option("--mqtt-cert", "mqtt_cert_file", metavar="FILE", type=click.Path(dir_okay=False),
              help="A client certificate for the MQTT broker (PEM, with --mqtt-key).")
@click.option("--mqtt-key", "mqtt_key_file", metavar="FILE", type=click.Path(dir_okay=False),
              help="The client certificate's private key (PEM).")
@click.option("--rerun", "rerun_mode", type=click.Choice(["save", "spawn", "connect", "off"]),
              default="save", show_default=True,
              help="Write DIR/flight/flight.rrd (and spawn or connect a viewer).")
@click.option("--sitl-pilot-at-photo", type=click.IntRange(min=1), metavar="N",
              help="Fault drill: at photo N a pilot on the built-in vehicle's transmitter "
                   "switches to LOITER (PX4: Position), then to LAND.")
@click.option("--sitl-wind", type=WindType(),
              help="The built-in vehicle's wind: SPEED,FROM_DEG[,GUST] in m/s, e.g. 9,270,3.")
@click.option("--sitl-link-drop-at-s", type=click.FloatRange(min=0),
              help="Fault drill: the built-in vehicle goes silent at this simulated time.")
@click.option("--render-photos", is_flag=True,
              help="Render every capture's photo (flight/photos/, GPS EXIF + DJI XMP) with "
                   "the simulated camera, for rescore and simulate --flight.")
@click.option("--on-interrupt", type=click.Choice(["rtl", "hold", "land", "none"]),
              default="rtl", show_default=True,
              help="What Ctrl-C / SIGTERM during the flight commands (a second Ctrl-C "
                   "leaves at once); exit 130.")
@click.option("--set-params", is_flag=True,
              help="Let the pre-flight check set the camera/gimbal parameters it finds "
                   "wrong (otherwise it refuses, naming them).")
@click.option("--signing-key-file", metavar="FILE",
              help="Sign MAVLink 2 with this key and refuse unsigned messages: a passphrase "
                   "line (SHA-256, as QGC/MAVProxy) or hex: and 64 hex digits.")
@click.option("--no-log-download", is_flag=True,
              help="Do not download the autopilot's own log after landing (--connect).")
@click.option("--override", "overrides", multiple=True, type=click.Choice(CHECKS),
              metavar="CHECK", help="Fly although this pre-flight check failed "
              f"(repeatable): {', '.join(CHECKS)}.")
@click.option("--yes", "assume_yes", is_flag=True,
              help="Scripted run: no confirmation before arming, no wait at a battery swap.")
@click.option("--resume", "resume_dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Go on with the run in DIR (its --out): its plan and record are reused; "
                   "the photos not taken yet are flown and appended.")
@click.option("--rerun-url", metavar="URL",
              help="The viewer --rerun connect streams to, or whose port --rerun spawn "
                   "starts one on (default rerun+http://127.0.0.1:9876/proxy).")
@json_option("rescore.json")
def fly(site_file, out_dir, connect, autopilot, speedup, mqtt_url, mqtt_ca_file,
        mqtt_cert_file, mqtt_key_file, rerun_mode,
        sitl_pilot_at_photo, sitl_wind, sitl_link_drop_at_s, render_photos, on_interrupt, set_params, signing_key_file,
        no_log_download, overrides, assume_yes, resume_dir, rerun_url, as_json) -> None:
    """Plan, fly in the built-in SITL (or --connect), record, re-score."""
    from flyplan.actions.fly import FlightHooks, check_connect_url, run_flight

    if connect:
        check_connect_url(connect)
    interactive = sys.stdin.isatty()
    if connect and not interactive and not assume_yes:
        raise click.UsageError("--connect flies a real vehicle and the pilot confirms "
                               "before arming, but stdin is not a terminal: pass --yes "
                               "for a scripted run")
    if resume_dir and out_dir and Path(out_dir).resolve() != Path(resume_dir).resolve():
        raise click.UsageError(f"--resume {resume_dir} goes on in that folder; drop --out "
                               f"{out_dir}")
    faults = None
    if sitl_link_drop_at_s is not None or sitl_pilot_at_photo is not None:
        from sitl import Faults
        faults = Faults(link_drop_at_s=sitl_link_drop_at_s,
                        pilot_takeover_at_photo=sitl_pilot_at_photo)
    with ConsoleProgress(as_json) as bar:
        plan_task = bar.task("optimising")
        fly_task = bar.task("flying", visible=False)
        operator = Operator(interactive, confirm=bool(connect) and not assume_yes,
                            swap_prompt=interactive and not assume_yes,
                            console=bar.bar.console if bar.shown else None,
                            photo_lines=not bar.shown and not as_json)

        def on_status(s):
            operator.on_status(s)
            bar.update(plan_task, visible=False)
            bar.update(fly_task, visible=True, total=max(s.total, 1), completed=s.current,
                       info=_status_text(s))
        hooks = FlightHooks(on_status=on_status, progress=bar.generations(plan_task),
                            operator=operator)
        result = run_flight(site_file, resume_dir or out_dir, hooks, connect=connect,
                            autopilot=autopilot, overrides=overrides,
                            resume=bool(resume_dir), rerun_url=rerun_url, speedup=speedup,
                            mqtt_url=mqtt_url, rerun_mode=rerun_mode,
                            mqtt_ca_file=mqtt_ca_file, mqtt_cert_file=mqtt_cert_file,
                            mqtt_key_file=mqtt_key_file,
                            sitl_faults=faults, sitl_wind=sitl_wind,
                            render_photos=render_photos,
                            on_interrupt=on_interrupt, set_params=set_params,
                            download_log=not no_log_download,
                            signing_key_file=signing_key_file)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        _print_result(result)
    missing = result["photos_planned"] - result["photos_taken"]
    if missing > 0:
        click.echo(f"fly-plan: error: {missing} of {result['photos_planned']} planned photos "
                   f"were not taken", err=True)
        sys.exit(1)
