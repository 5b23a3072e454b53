"""``fly-plan score``."""

from __future__ import annotations

import json

import click

from flyplan.cli.options import json_option, site_argument


@click.command()
@site_argument()
@click.option("--plan", "plans", multiple=True, metavar="NAME|PLAN.json",
              help="grid, noisy_grid (or noisy-grid), arc, double_grid, five_way or a "
                   "PLAN.json (repeatable; default: every baseline).")
@json_option("the scores")
def score(site_file: str, plans: tuple[str, ...], as_json: bool) -> None:
    """Coverage and functional coverage of plans on a site (the paper's Table 4)."""
    from flyplan.actions.score import score as score_action
    from flyplan.reports.markdown import table4

    result = score_action(site_file, list(plans))
    if as_json:
        click.echo(json.dumps(result, indent=2))
        return
    s = result["site"]
    click.echo(f"site {s['name']}: {s['terrain_points']} terrain points at "
               f"{s['planning_resolution_m']} m, grid {s['grid_agl_m']:.1f} m AGL, max range "
               f"{s['max_range_m']:.1f} m (max GSD {s['max_gsd_m']} m), occlusion "
               f"{'on' if s['occlusion'] else 'off'}")
    click.echo(table4(result))
