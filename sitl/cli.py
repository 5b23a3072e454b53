"""The ``fly-plan`` command line: parse, call one library function, report.

Every error fly-plan raises on purpose (the roots of planner, mission and sitl) ends as
one line on stderr and exit status 2, without a traceback.
"""

from __future__ import annotations

import json
import sys

import click

EXIT_USAGE = 2
EXIT_UNSAFE = 3  # plans written, but the mission to fly is not safe


def _known_errors() -> tuple[type[BaseException], ...]:
    from mission.errors import MissionError
    from planner.errors import PlannerError
    from sitl.errors import SitlError
    return (MissionError, PlannerError, SitlError)


class FlyPlanGroup(click.Group):
    """A click group whose known errors become one-line messages, and where
    ``fly-plan SITE.yaml ...`` means ``fly-plan fly SITE.yaml ...``."""

    def resolve_command(self, ctx: click.Context, args: list[str]):
        if args and args[0] not in self.commands and args[0].endswith((".yaml", ".yml")):
            args = ["fly"] + list(args)
        return super().resolve_command(ctx, args)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except _known_errors() as exc:
            click.echo(f"fly-plan: error: {exc}", err=True)
            # An interrupted flight exits 130 (128 + SIGINT), as a shell expects.
            ctx.exit(getattr(exc, "exit_code", EXIT_USAGE))


@click.group(cls=FlyPlanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="fly-plan")
def main() -> None:
    """Plan, fly and check drone photo surveys for 3D reconstruction."""


@main.command()
@click.argument("site_file", type=click.Path(dir_okay=False))
@click.option("--plan", "plans", multiple=True,
              help="grid, noisy-grid, arc or a PLAN.json (repeatable; default: all three "
                   "baselines).")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
def score(site_file: str, plans: tuple[str, ...], as_json: bool) -> None:
    """Coverage and functional coverage of plans on a site (the paper's Table 4)."""
    from mission.report import BASELINES, score_plans, table4
    from mission.site import load_site

    bundle = load_site(site_file)
    result = score_plans(bundle, list(plans) or list(BASELINES))
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    s = result["site"]
    click.echo(f"site {s['name']}: {s['terrain_points']} terrain points at "
               f"{s['planning_resolution_m']} m, grid {s['grid_agl_m']:.1f} m AGL, max range "
               f"{s['max_range_m']:.1f} m (max GSD {s['max_gsd_m']} m), occlusion "
               f"{'on' if s['occlusion'] else 'off'}")
    click.echo(table4(result))


@main.command()
@click.argument("site_file", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for plan.json, report.json, report.md, maps and terrain.tif.")
@click.option("--json", "as_json", is_flag=True, help="Print report.json instead of a table.")
def plan(site_file: str, out_dir: str, as_json: bool) -> None:
    """Grid, noisy-grid, arc and optimised plans with the same image count."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from mission.planning import plan_site, report_markdown
    from mission.site import load_site

    bundle = load_site(site_file)
    generations = bundle.config.optimizer.max_generations
    with Progress(TextColumn("optimising"), BarColumn(), TextColumn("gen {task.completed}/"
                  "{task.total}"), TextColumn("{task.fields[fit]}"), TimeElapsedColumn(),
                  transient=True, disable=as_json or not sys.stderr.isatty()) as bar:
        task = bar.add_task("ga", total=generations, fit="")

        def progress(g: int, best: float, mean: float) -> None:
            bar.update(task, completed=g, fit=f"best {best:.4f} mean {mean:.4f}")

        report = plan_site(bundle, out_dir, progress)
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(report_markdown(bundle, report), nl=False)
        click.echo(f"written to {out_dir}")
    refused = report["plans"]["optimized"]["mission"]["refused"]
    if refused:
        click.echo(f"fly-plan: error: the optimised mission is refused: {refused}", err=True)
        sys.exit(EXIT_UNSAFE)


@main.command()
@click.argument("tsp_file", type=click.Path(dir_okay=False))
@click.option("--time-limit", "time_limit_s", default=300.0, show_default=True,
              help="Seconds for the exact solver before it returns its best tour and gap.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
def tsp(tsp_file: str, time_limit_s: float, as_json: bool) -> None:
    """Solve a TSPLIB instance (EUC_2D, ATT, GEO) and say whether the tour is optimal."""
    from mission.tsplib import solve_tsplib

    result = solve_tsplib(tsp_file, time_limit_s)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(f"{result['name']}: n = {result['n']}, length = {result['length']:g}, "
                   f"{'optimal' if result['optimal'] else 'not proven optimal'}, lower bound "
                   f"{result['lower_bound']:g}, {result['seconds']:.2f} s")


@main.command()
@click.argument("plan_file", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", required=True,
              type=click.Choice(["plan", "waypoints", "kml", "geojson"]),
              help="QGroundControl .plan, QGC WPL 110 .waypoints, KML or GeoJSON.")
@click.option("-o", "--output", "out", required=True, type=click.Path(dir_okay=False),
              help="File to write (FILE_1, FILE_2, ... for several sorties).")
@click.option("--plan-name", default="optimized", show_default=True,
              help="Which plan of the file: grid, noisy_grid, arc, optimized.")
@click.option("--site", "site_file", type=click.Path(dir_okay=False),
              help="Site file (default: the one the plan file names).")
def export(plan_file: str, fmt: str, out: str, plan_name: str, site_file: str | None) -> None:
    """Re-export a plan of a plan.json as a mission file, after the safety check."""
    from mission.exports import export_plan_file

    for path in export_plan_file(plan_file, fmt, out, site_file, plan_name):
        click.echo(f"written {path}")


def _home_option(value: str | None) -> tuple[float, float, float] | None:
    if value is None:
        return None
    try:
        lat, lon, alt = (float(x) for x in value.split(","))
    except ValueError:
        raise click.BadParameter(f"{value!r}: expected LAT,LON,ALT (degrees, degrees, "
                                 f"metres AMSL)") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise click.BadParameter(f"{value!r}: latitude in [-90, 90], longitude in [-180, 180]")
    return lat, lon, alt


@main.command()
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]), default="px4",
              show_default=True, help="Personality: PX4 SITL or ArduCopter SITL.")
@click.option("--speedup", type=click.FloatRange(min=0.1, max=200), default=1.0,
              show_default=True, help="Simulated seconds per wall-clock second.")
@click.option("--home", "home", help="LAT,LON,ALT of home (default: PX4's Zurich home).")
@click.option("--seed", type=int, default=0, show_default=True, help="Wind, GPS error seed.")
@click.option("--api-port", type=click.IntRange(1, 65535), default=14540, show_default=True)
@click.option("--gcs-port", type=click.IntRange(1, 65535), default=14550, show_default=True)
@click.option("--duration", type=click.FloatRange(min=0), help="Stop after S wall seconds.")
@click.option("--packet-loss", type=click.FloatRange(0, 1), default=0.0, help="Fraction lost.")
@click.option("--latency-s", type=click.FloatRange(min=0), default=0.0, help="Added delay.")
@click.option("--link-drop-at-s", type=click.FloatRange(min=0), help="Links die then (sim s).")
@click.option("--gps-glitch-at-s", type=click.FloatRange(min=0), help="GPS jumps then.")
@click.option("--low-battery", is_flag=True, help="Start at 16 %: the vehicle returns.")
@click.option("--reject-upload", is_flag=True, help="Refuse mission uploads.")
@click.option("--real", is_flag=True, help="Launch real PX4 SIH / ArduCopter SITL instead.")
def sitl(autopilot, speedup, home, seed, api_port, gcs_port, duration, packet_loss, latency_s,
         link_drop_at_s, gps_glitch_at_s, low_battery, reject_upload, real) -> None:
    """Run a simulated vehicle that MAVSDK, MAVProxy and QGroundControl can fly."""
    import time

    from sitl.vehicle import Faults, SimConfig, run_sitl

    home_t = _home_option(home)
    if real:
        from sitl.launchers import launch
        proc, spec = launch(autopilot, home_t or (47.397742, 8.545594, 488.0), speedup)
        click.echo(f"{autopilot} SITL running (pid {proc.pid}); connect with {spec.connect_url}")
        try:
            proc.wait(timeout=duration)
        except KeyboardInterrupt:
            pass
        except Exception:
            pass
        finally:
            proc.terminate()
        return
    cfg = SimConfig(autopilot=autopilot, speedup=speedup, seed=seed, api_port=api_port,
                    gcs_port=gcs_port, faults=Faults(
                        packet_loss=packet_loss, latency_s=latency_s,
                        link_drop_at_s=link_drop_at_s, gps_glitch_at_s=gps_glitch_at_s,
                        battery_start_percent=16.0 if low_battery else 100.0,
                        reject_mission_upload=reject_upload))
    if home_t:
        cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_amsl_m = home_t
    click.echo(f"built-in {autopilot} SITL: sysid 1, sending to udp 127.0.0.1:{api_port} "
               f"(MAVSDK: udpin://0.0.0.0:{api_port}) and 127.0.0.1:{gcs_port} (ground "
               f"station), speed-up {speedup:g}; Ctrl-C stops it")
    t0 = time.monotonic()
    v = run_sitl(cfg, duration)
    click.echo(f"stopped after {time.monotonic() - t0:.1f} s: {v.stats['sent']} messages sent, "
               f"{v.stats['received']} received, {len(v.captures)} photos")


@main.command()
@click.argument("site_file", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", type=click.Path(file_okay=False),
              help="Output folder (default: out/<site name>).")
@click.option("--connect", help="Fly a vehicle at this URL (udpin://0.0.0.0:14540 for PX4 "
              "SITL, serial:///dev/ttyACM0:57600) instead of the built-in SITL.")
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]),
              help="Override the site file's vehicle.autopilot.")
@click.option("--speedup", type=click.FloatRange(min=0.1, max=200), default=25.0,
              show_default=True, help="Built-in SITL speed-up.")
@click.option("--mqtt", "mqtt_url", help="Publish telemetry to mqtt://host:port[/prefix].")
@click.option("--rerun", "rerun_mode", type=click.Choice(["save", "spawn", "connect", "off"]),
              default="save", show_default=True,
              help="Write DIR/flight/flight.rrd (and spawn or connect a viewer).")
@click.option("--sitl-link-drop-at-s", type=click.FloatRange(min=0),
              help="Fault drill: the built-in vehicle goes silent at this simulated time.")
@click.option("--render-photos", is_flag=True,
              help="Render every capture's photo (flight/photos/, GPS EXIF + DJI XMP) with "
                   "the simulated camera, for rescore and simulate --flight.")
@click.option("--on-interrupt", type=click.Choice(["rtl", "hold", "land", "none"]),
              default="rtl", show_default=True,
              help="What Ctrl-C / SIGTERM during the flight commands (a second Ctrl-C "
                   "leaves at once).")
@click.option("--set-params", is_flag=True,
              help="Let the pre-flight check set the camera/gimbal parameters it finds "
                   "wrong (otherwise it only refuses, naming them).")
@click.option("--no-log-download", is_flag=True,
              help="Do not download the autopilot's own log after landing (--connect).")
@click.option("--json", "as_json", is_flag=True, help="Print rescore.json.")
def fly(site_file, out_dir, connect, autopilot, speedup, mqtt_url, rerun_mode,
        sitl_link_drop_at_s, render_photos, on_interrupt, set_params, no_log_download,
        as_json) -> None:
    """Plan, fly in the built-in SITL (or --connect), record, re-score."""
    from pathlib import Path
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from sitl.runner import check_connect_url, run_flight

    if connect:
        check_connect_url(connect)
    console = Console(stderr=True)
    show = not as_json and sys.stderr.isatty()
    with Progress(TextColumn("{task.description}"), BarColumn(),
                  TextColumn("{task.fields[info]}"), TimeElapsedColumn(), console=console,
                  transient=True, disable=not show) as bar:
        plan_task = bar.add_task("optimising", total=None, info="")
        fly_task = bar.add_task("flying", total=None, info="", visible=False)

        def progress(g, best, mean):
            bar.update(plan_task, completed=g, info=f"gen {g} best {best:.4f}")

        def on_status(s):
            bar.update(plan_task, visible=False)
            bar.update(fly_task, visible=True, total=max(s.total, 1), completed=s.current,
                       info=f"sortie {s.sortie}/{s.sorties} {s.phase}, {s.photos} photos, "
                            f"battery {s.battery_percent if s.battery_percent is not None else '?'} %")

        faults = None
        if sitl_link_drop_at_s is not None:
            from sitl.vehicle import Faults
            faults = Faults(link_drop_at_s=sitl_link_drop_at_s)
        result = run_flight(site_file, out_dir, connect, autopilot, speedup, on_status,
                            progress, mqtt_url=mqtt_url, rerun_mode=rerun_mode,
                            sitl_faults=faults, render_photos=render_photos,
                            on_interrupt=on_interrupt, set_params=set_params,
                            download_log=not no_log_download)
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    p, e = result["planned"], result["executed"]
    pe = result["pose_errors"]
    click.echo(f"flown in {result['flight_seconds']:.1f} s: {result['photos_taken']} of "
               f"{result['photos_planned']} photos")
    click.echo(f"planned : coverage {100 * p['coverage']:.2f} %, reconstructable "
               f"{100 * p['functional_coverage']:.2f} %")
    click.echo(f"executed: coverage {100 * e['coverage']:.2f} %, reconstructable "
               f"{100 * e['functional_coverage']:.2f} %  (flight record)")
    log = result.get("autopilot_log")
    if log and "executed" in log:
        a = log["executed"]
        click.echo(f"executed: coverage {100 * a['coverage']:.2f} %, reconstructable "
                   f"{100 * a['functional_coverage']:.2f} %  (autopilot log "
                   f"{Path(log['path']).name}: {log['photos_taken']} photos)")
        d = log.get("record_vs_log")
        if d:
            click.echo(f"record vs autopilot log: {d['matched']} photos, position "
                       f"<= {d['position_m_max']:.2f} m, azimuth <= {d['azimuth_deg_max']:.2f} "
                       f"deg, elevation <= {d['elevation_deg_max']:.2f} deg")
    elif log:
        click.echo(f"autopilot log {log['path']}: {log['error']}")
    if pe["matched"]:
        click.echo(f"pose error: position median {pe['position_m']['median']:.2f} m "
                   f"(p95 {pe['position_m']['p95']:.2f}), azimuth median "
                   f"{pe['azimuth_deg']['median']:.2f} deg, elevation median "
                   f"{pe['elevation_deg']['median']:.2f} deg")
    if result["photos_taken"] < result["photos_planned"]:
        click.echo(f"fly-plan: error: {result['photos_planned'] - result['photos_taken']} of "
                   f"{result['photos_planned']} planned photos were not taken", err=True)
        sys.exit(1)


@main.command()
@click.argument("source", type=click.Path())
@click.option("--site", "site_file", required=True, type=click.Path(dir_okay=False))
@click.option("--photos", "photos_dir", type=click.Path(),
              help="Folder of photos to pair with the log SOURCE (by capture time).")
@click.option("--clock-offset-s", type=float, default=0.0, show_default=True,
              help="Added to photo times that are not UTC (camera clock to UTC).")
@click.option("--plan", "plan_file", type=click.Path(dir_okay=False),
              help="plan.json to match the executed photos to (default for a flight "
                   "record: plan.json beside its flight folder).")
@click.option("--plan-name", default="optimized", show_default=True)
@click.option("--out", "out_dir", type=click.Path(file_okay=False),
              help="Where rescore.json, rescore.md and coverage.png go "
                   "(default out/rescore/<source name>).")
@click.option("--json", "as_json", is_flag=True, help="Print the re-score as JSON.")
def rescore(source, site_file, photos_dir, clock_offset_s, plan_file, plan_name, out_dir,
            as_json) -> None:
    """Re-score executed poses from SOURCE: a flight record (captures.jsonl), a PX4 ULog,
    a tlog, an ArduPilot .bin, or a folder of geotagged photos."""
    from pathlib import Path

    from mission.postflight import rescore_source

    src, bundle, log, planned = _executed(source, site_file, photos_dir, clock_offset_s,
                                          plan_file, plan_name, "")
    out = Path(out_dir) if out_dir else Path("out") / "rescore" / src.stem
    result = rescore_source(bundle, log, planned, out)
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    from mission.rescore import rescore_markdown
    click.echo(rescore_markdown(result))
    click.echo(f"written to {out}")


def _executed(source, site_file, photos_dir, clock_offset_s, plan_file, plan_name, label):
    """(source path, site bundle, its PoseLog, the planned views or None)."""
    from pathlib import Path

    from mission.errors import InputFileError
    from mission.postflight import load_poses
    from mission.site import load_site
    src = Path(source)
    if not src.exists():
        raise InputFileError(f"{label}{src}: not found (give a log file or a folder of "
                             f"photos)")
    bundle = load_site(site_file)
    log = load_poses(src, photos_dir, clock_offset_s)
    return src, bundle, log, _planned_views(bundle, src, plan_file, plan_name)


def _planned_views(bundle, src, plan_file, plan_name):
    """The plan's views: --plan, or plan.json beside a flight record's folder, or None."""
    from pathlib import Path

    from mission.errors import ConfigError
    from mission.planfile import read_plans
    if plan_file is None:
        guess = src.resolve().parent.parent / "plan.json"
        if src.suffix != ".jsonl" or not guess.is_file():
            return None
        plan_file = guess
    plans = read_plans(Path(plan_file), bundle.frame)
    if plan_name not in plans:
        raise ConfigError(f"{plan_file}: no plan {plan_name!r}; it has {', '.join(plans)}")
    return plans[plan_name]


@main.command()
@click.argument("site_file", type=click.Path(dir_okay=False))
@click.option("--executed", "source", required=True, type=click.Path(),
              help="What was flown: any source that rescore accepts.")
@click.option("--photos", "photos_dir", type=click.Path(),
              help="Folder of photos to pair with the log given as --executed.")
@click.option("--clock-offset-s", type=float, default=0.0, show_default=True)
@click.option("--plan", "plan_file", type=click.Path(dir_okay=False),
              help="The original plan.json: its photos not taken seed the optimiser.")
@click.option("--plan-name", default="optimized", show_default=True)
@click.option("--images", "n_images", type=click.IntRange(min=1),
              help="Photos in the re-fly (default: the planned photos not taken, else "
                   "the grid's count times the share not reconstructable).")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print report.json.")
def refly(site_file, source, photos_dir, clock_offset_s, plan_file, plan_name, n_images,
          out_dir, as_json) -> None:
    """Plan a supplementary mission for the points the executed photos leave
    unreconstructable; exports it like any plan."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from mission.postflight import refly as do_refly

    _, bundle, log, planned = _executed(source, site_file, photos_dir, clock_offset_s,
                                        plan_file, plan_name, "--executed ")
    show = not as_json and sys.stderr.isatty()
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                  TimeElapsedColumn(), console=Console(stderr=True), transient=True,
                  disable=not show) as bar:
        task = bar.add_task("optimising the re-fly", total=None, info="")
        report = do_refly(bundle, log, out_dir, planned, n_images,
                          lambda g, best, mean: bar.update(task, completed=g,
                                                           info=f"gen {g} best {best:.4f}"))
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        from mission.postflight import refly_markdown
        click.echo(refly_markdown(report))
        click.echo(f"written to {out_dir}")
    if "refused" in report:
        click.echo(f"fly-plan: the re-fly mission is unsafe: {report['refused']}", err=True)
        sys.exit(3)


@main.command()
@click.argument("site_file", type=click.Path(dir_okay=False))
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="The site's output folder: plan.json is read from (or planned into) it; "
                   "results go to DIR/sim/.")
@click.option("--plans", default="grid,noisy_grid,arc,optimized", show_default=True,
              help="Comma-separated plans of DIR/plan.json to simulate.")
@click.option("--flight", "flight_dir", type=click.Path(file_okay=False),
              help="Simulate a flight's executed poses (DIR/flight) instead of plans; its "
                   "rendered photos (--render-photos) are used when present.")
@click.option("--fast", is_flag=True, help="Triangulate from the true poses instead of "
                                           "incremental mapping.")
@click.option("--scale", type=click.FloatRange(0.02, 1.0), default=0.25, show_default=True,
              help="Rendered pixels per side, as a fraction of the camera's.")
@click.option("--detail-m", type=click.FloatRange(min=0), default=None,
              help="Std of the fractal relief added to the truth (default: one rendered GSD).")
@click.option("--tolerance-m", type=click.FloatRange(min=0, min_open=True), default=None,
              help="Completeness radius (default: five rendered GSDs).")
@click.option("--gps-noise-m", type=click.FloatRange(min=0), default=0.5, show_default=True,
              help="Horizontal GPS error of the plans' photo tags (vertical 1.5x).")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--json", "as_json", is_flag=True, help="Print report.json.")
def simulate(site_file, out_dir, plans, flight_dir, fast, scale, detail_m, tolerance_m,
             gps_noise_m, seed, as_json) -> None:
    """Render every photo of each plan (or of a flight), rebuild the site with COLMAP and
    measure accuracy and completeness against the truth (the paper's Table 11)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from mission.simulate import SIM_PLANS, SimOptions, simulate_site
    from mission.site import load_site
    from mission.errors import ConfigError

    names = [p.strip().replace("-", "_") for p in plans.split(",") if p.strip()]
    bad = [p for p in names if p not in SIM_PLANS]
    if bad:
        raise ConfigError(f"--plans {plans!r}: unknown {', '.join(bad)}; use "
                          f"{', '.join(SIM_PLANS)}")
    bundle = load_site(site_file)
    opts = SimOptions(scale=scale, detail_m=detail_m, tolerance_m=tolerance_m,
                      gps_noise_m=gps_noise_m, fast=fast, seed=seed)
    show = not as_json and sys.stderr.isatty()
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
                  TimeElapsedColumn(), console=Console(stderr=True), disable=not show) as bar:
        tasks = {}

        def stage(plan, name, k, n):
            key = (plan, name)
            if key not in tasks:
                for t in tasks.values():  # the previous stage is done
                    bar.update(t, completed=bar.tasks[t].total or 1, total=bar.tasks[t].total or 1)
                tasks[key] = bar.add_task(f"{plan}: {name}", total=n or None, info="")
            bar.update(tasks[key], completed=k, total=n or None, info=f"{k}/{n}" if n else "")
        report = simulate_site(bundle, out_dir, None if flight_dir else names, flight_dir,
                               opts, stage)
    if as_json:
        from mission.simulate import _clean
        click.echo(json.dumps(_clean(report), indent=2))
        return
    from pathlib import Path
    click.echo((Path(out_dir) / "sim" / "report.md").read_text())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
