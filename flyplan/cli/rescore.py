"""``fly-plan rescore``."""

from __future__ import annotations

import json

import click

from flyplan.cli.options import json_option, plan_name_option

CLOCK_OFFSET_HELP = ("Seconds added to photo times that are not UTC (camera clock to UTC), "
                     "to pair photos with the log.")


@click.command()
@click.argument("source", type=click.Path())
@click.option("--site", "site_file", metavar="SITE.yaml", required=True, type=click.Path(dir_okay=False),
              help="The site file the flight was planned for (terrain, frame, home).")
@click.option("--photos", "photos_dir", metavar="DIR", type=click.Path(),
              help="Folder of photos to pair with the log SOURCE (by capture time).")
@click.option("--clock-offset-s", type=float, default=0.0, show_default=True,
              help=CLOCK_OFFSET_HELP)
@click.option("--plan", "plan_file", metavar="PLAN.json", type=click.Path(dir_okay=False),
              help="plan.json to match the executed photos to (default for a flight "
                   "record: plan.json beside its flight folder).")
@plan_name_option("Which plan of the plan file to match to")
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Where rescore.json, rescore.md and coverage.png go "
                   "(default out/rescore/<source name>).")
@json_option("the re-score")
def rescore(source, site_file, photos_dir, clock_offset_s, plan_file, plan_name, out_dir,
            as_json) -> None:
    """Re-score executed poses from SOURCE: a flight record (captures.jsonl), a PX4 ULog,
    a tlog, an ArduPilot .bin, or a folder of geotagged photos."""
    from flyplan.actions.rescore import rescore_command
    from flyplan.reports.markdown import rescore_markdown

    result, out = rescore_command(source, site_file, photos_dir, clock_offset_s, plan_file,
                                  plan_name, out_dir)
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    click.echo(rescore_markdown(result))
    click.echo(f"written to {out}")
