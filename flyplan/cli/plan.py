"""``fly-plan plan``."""

from __future__ import annotations

import json

import click

from flyplan.cli.exitcodes import EXIT_UNSAFE
from flyplan.cli.options import json_option, site_argument
from flyplan.cli.progress import ConsoleProgress


@click.command()
@site_argument()
@click.option("--out", "out_dir", metavar="DIR", type=click.Path(file_okay=False),
              help="Folder for plan.json, report.json, report.md, maps, terrain.tif and the "
                   "mission files (default: out/<site name>).")
@click.option("--error-model", "error_model_file", metavar="FILE",
              help="An error_model.json (written by every flight and re-score) or a "
                   "rescore.json: adds the robust optimum (expected reconstructable share "
                   "over perturbed copies), every plan scored under the model and "
                   "robustness_measured.png.")
@click.option("--natural-counts", is_flag=True,
              help="Also the tilted double grid and the 5-way oblique at their own image "
                   "counts from the survey's overlaps (two passes; five photos a station), "
                   "each beside the optimised plan at that count.")
@json_option("report.json")
def plan(site_file: str, out_dir: str | None, error_model_file: str | None,
         natural_counts: bool, as_json: bool) -> None:
    """Grid, noisy-grid, arc, tilted double grid, 5-way oblique and optimised plans with
    the same image count."""
    from flyplan.actions.plan import plan as plan_action
    from flyplan.reports.markdown import plan_markdown

    with ConsoleProgress(as_json) as bar:
        report, out = plan_action(site_file, out_dir, bar.generations(bar.task("optimising")),
                                  error_model_file, natural_counts)
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        click.echo(plan_markdown(report), nl=False)
        click.echo(f"written to {out}")
    refused = report["plans"]["optimized"]["mission"]["refused"]
    if refused:
        click.echo(f"fly-plan: error: the optimised mission is refused: {refused}", err=True)
        click.get_current_context().exit(EXIT_UNSAFE)
