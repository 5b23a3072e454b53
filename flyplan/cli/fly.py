"""``fly-plan fly`` (and its short form ``fly-plan SITE.yaml``)."""

from __future__ import annotations

import json

import click

from flyplan.cli.options import json_option, site_argument
from flyplan.cli.progress import ConsoleProgress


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
               f"{100 * e['functional_coverage']:.2f} %")
    if pe["matched"]:
        click.echo(f"pose error: position median {pe['position_m']['median']:.2f} m "
                   f"(p95 {pe['position_m']['p95']:.2f}), azimuth median "
                   f"{pe['azimuth_deg']['median']:.2f} deg, elevation median "
                   f"{pe['elevation_deg']['median']:.2f} deg")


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
@click.option("--mqtt", "mqtt_url", metavar="URL", help="Publish telemetry to mqtt://host:port[/prefix].")
@click.option("--rerun", "rerun_mode", type=click.Choice(["save", "spawn", "connect", "off"]),
              default="save", show_default=True,
              help="Write DIR/flight/flight.rrd (and spawn or connect a viewer).")
@click.option("--sitl-link-drop-at-s", type=click.FloatRange(min=0),
              help="Fault drill: the built-in vehicle goes silent at this simulated time.")
@click.option("--render-photos", is_flag=True,
              help="Render every capture's photo (flight/photos/, GPS EXIF + DJI XMP) with "
                   "the simulated camera, for rescore and simulate --flight.")
@json_option("rescore.json")
def fly(site_file, out_dir, connect, autopilot, speedup, mqtt_url, rerun_mode,
        sitl_link_drop_at_s, render_photos, as_json) -> None:
    """Plan, fly in the built-in SITL (or --connect), record, re-score."""
    from flyplan.actions.fly import FlightHooks, check_connect_url, run_flight

    if connect:
        check_connect_url(connect)
    faults = None
    if sitl_link_drop_at_s is not None:
        from sitl import Faults
        faults = Faults(link_drop_at_s=sitl_link_drop_at_s)
    with ConsoleProgress(as_json) as bar:
        plan_task = bar.task("optimising")
        fly_task = bar.task("flying", visible=False)

        def on_status(s):
            bar.update(plan_task, visible=False)
            bar.update(fly_task, visible=True, total=max(s.total, 1), completed=s.current,
                       info=_status_text(s))
        hooks = FlightHooks(on_status=on_status, progress=bar.generations(plan_task))
        result = run_flight(site_file, out_dir, hooks, connect=connect, autopilot=autopilot,
                            speedup=speedup, mqtt_url=mqtt_url, rerun_mode=rerun_mode,
                            sitl_faults=faults, render_photos=render_photos)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        _print_result(result)
