"""``fly-plan sitl``."""

from __future__ import annotations

import time

import click

from flyplan.cli.options import HomeType, WindType

PX4_DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's Zurich home
LOW_BATTERY_PERCENT = 16.0  # below the return threshold of both personalities
FULL_BATTERY_PERCENT = 100.0


@click.command()
@click.option("--autopilot", type=click.Choice(["px4", "ardupilot"]), default="px4",
              show_default=True, help="Personality: PX4 SITL or ArduCopter SITL.")
@click.option("--speedup", type=click.FloatRange(min=0.1, max=200), default=1.0,
              show_default=True, help="Simulated seconds per wall-clock second.")
@click.option("--home", "home", type=HomeType(),
              help="LAT,LON,ALT of home (default: PX4's Zurich home).")
@click.option("--seed", type=int, default=0, show_default=True, help="Wind, GPS error seed.")
@click.option("--api-port", type=click.IntRange(1, 65535), default=14540, show_default=True,
              help="UDP port of the API link (MAVSDK: udpin://0.0.0.0:PORT).")
@click.option("--gcs-port", type=click.IntRange(1, 65535), default=14550, show_default=True,
              help="UDP port of the ground-station link (QGroundControl, MAVProxy).")
@click.option("--duration", type=click.FloatRange(min=0),
              help="Stop after this many wall-clock seconds (default: run until Ctrl-C).")
@click.option("--packet-loss", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Fraction of messages lost, each way.")
@click.option("--latency-s", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Added delay of every message, seconds.")
@click.option("--link-drop-at-s", type=click.FloatRange(min=0),
              help="Both links die at this simulated time (s).")
@click.option("--gps-glitch-at-s", type=click.FloatRange(min=0),
              help="The GPS position jumps at this simulated time (s).")
@click.option("--low-battery", is_flag=True, help="Start at 16 %: the vehicle returns.")
@click.option("--reject-upload", is_flag=True, help="Refuse mission uploads.")
@click.option("--signing-key-file", metavar="FILE",
              help="Sign MAVLink 2 and drop unsigned messages (the key file of fly-plan fly).")
@click.option("--wind", type=WindType(),
              help="Steady wind and gusts the airframe leans against, e.g. 9,270,3 (m/s from "
                   "270 deg, gusts 3 m/s; default 1.1 m/s, gusts 0.5).")
@click.option("--real", is_flag=True, help="Launch real PX4 SIH / ArduCopter SITL instead.")
def sitl(autopilot, speedup, home, seed, api_port, gcs_port, duration, packet_loss, latency_s,
         link_drop_at_s, gps_glitch_at_s, low_battery, reject_upload, signing_key_file,
         wind, real) -> None:
    """Run a simulated vehicle that MAVSDK, MAVProxy and QGroundControl can fly."""
    if real:
        _run_real(autopilot, home or PX4_DEFAULT_HOME, speedup, duration)
        return
    from sitl import Faults, SimConfig, run_sitl

    key = None
    if signing_key_file:
        from mission.flight.signing import read_signing_key
        key = read_signing_key(signing_key_file)
    cfg = SimConfig(signing_key=key, autopilot=autopilot, speedup=speedup, seed=seed,
                    api_port=api_port, gcs_port=gcs_port, faults=Faults(
                        packet_loss=packet_loss, latency_s=latency_s,
                        link_drop_at_s=link_drop_at_s, gps_glitch_at_s=gps_glitch_at_s,
                        battery_start_percent=LOW_BATTERY_PERCENT if low_battery
                        else FULL_BATTERY_PERCENT,
                        reject_mission_upload=reject_upload))
    if home:
        cfg.home_lat_deg, cfg.home_lon_deg, cfg.home_alt_amsl_m = home
    if wind:
        from mission.frames import wind_components_m_s
        cfg.wind_e_m_s, cfg.wind_n_m_s = wind_components_m_s(wind[0], wind[1])
        cfg.gust_m_s = wind[2]
    click.echo(f"built-in {autopilot} SITL: sysid 1, sending to udp 127.0.0.1:{api_port} "
               f"(MAVSDK: udpin://0.0.0.0:{api_port}) and 127.0.0.1:{gcs_port} (ground "
               f"station), speed-up {speedup:g}{', signed' if key else ''}; Ctrl-C stops it")
    t0 = time.monotonic()
    v = run_sitl(cfg, duration)
    click.echo(f"stopped after {time.monotonic() - t0:.1f} s: {v.stats['sent']} messages sent, "
               f"{v.stats['received']} received, {v.stats['rejected_unsigned']} rejected "
               f"(unsigned or wrongly signed), {len(v.captures)} photos")


def _run_real(autopilot: str, home: tuple[float, float, float], speedup: float,
              duration: float | None) -> None:
    """Launch the real autopilot and wait for it (or ``duration``, or Ctrl-C)."""
    import subprocess

    from sitl.launchers import launch
    proc, spec = launch(autopilot, home, speedup)
    click.echo(f"{autopilot} SITL running (pid {proc.pid}); connect with {spec.connect_url}")
    try:
        proc.wait(timeout=duration)
    except (KeyboardInterrupt, subprocess.TimeoutExpired):
        pass  # the user or --duration ends the run; either way the autopilot is stopped
    finally:
        proc.terminate()
