"""``fly-plan refly``."""

from __future__ import annotations

import json

import click

from flyplan.cli.exitcodes import EXIT_UNSAFE
from flyplan.cli.options import json_option, plan_name_option, site_argument
from flyplan.cli.progress import ConsoleProgress
from flyplan.cli.rescore import CLOCK_OFFSET_HELP


@click.command()
@site_argument()
@click.option("--executed", "source", metavar="SOURCE", required=True, type=click.Path(),
              help="What was flown: any source that rescore accepts.")
@click.option("--photos", "photos_dir", metavar="DIR", type=click.Path(),
              help="Folder of photos to pair with the log given as --executed.")
@click.option("--clock-offset-s", type=float, default=0.0, show_default=True,
              help=CLOCK_OFFSET_HELP)
@click.option("--plan", "plan_file", metavar="PLAN.json", type=click.Path(dir_okay=False),
              help="The original plan.json: its photos not taken seed the optimiser.")
@plan_name_option("Which plan of the original plan file")
@click.option("--images", "n_images", type=click.IntRange(min=1),
              help="Photos in the re-fly (default: the planned photos not taken, else "
                   "the grid's count times the share not reconstructable).")
@click.option("--out", "out_dir", metavar="DIR", required=True, type=click.Path(file_okay=False),
              help="Folder for the re-fly's plan.json, report.json, report.md, "
                   "coverage.png and mission files.")
@json_option("report.json")
def refly(site_file, source, photos_dir, clock_offset_s, plan_file, plan_name, n_images,
          out_dir, as_json) -> None:
    """Plan a supplementary mission for the points the executed photos leave
    unreconstructable; exports it like any plan."""
    from flyplan.actions.refly import refly_command
    from flyplan.reports.markdown import refly_markdown

    with ConsoleProgress(as_json) as bar:
        report = refly_command(site_file, source, out_dir, photos_dir, clock_offset_s,
                               plan_file, plan_name, n_images,
                               bar.generations(bar.task("optimising the re-fly")))
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(refly_markdown(report))
        click.echo(f"written to {out_dir}")
    if "refused" in report:
        click.echo(f"fly-plan: error: the re-fly mission is unsafe: {report['refused']}",
                   err=True)
        click.get_current_context().exit(EXIT_UNSAFE)
