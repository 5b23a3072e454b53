"""``fly-plan tsp``."""

from __future__ import annotations

import json

import click

from flyplan.cli.options import json_option


@click.command()
@click.argument("tsp_file", metavar="FILE.tsp", type=click.Path(dir_okay=False))
@click.option("--time-limit", "time_limit_s", metavar="S", default=300.0, show_default=True,
              type=click.FloatRange(min=0, min_open=True),
              help="Seconds (> 0) for the exact solver before it returns its best tour and "
                   "gap.")
@json_option("the result (tour 1-based)")
def tsp(tsp_file: str, time_limit_s: float, as_json: bool) -> None:
    """Solve a TSPLIB instance (EUC_2D, CEIL_2D, ATT, GEO) and say whether the tour is
    optimal."""
    from flyplan.actions.tsp import solve_tsplib

    result = solve_tsplib(tsp_file, time_limit_s)
    if as_json:
        click.echo(json.dumps(result, indent=2))
    else:
        click.echo(f"{result['name']}: n = {result['n']}, length = {result['length']:g}, "
                   f"{'optimal' if result['optimal'] else 'not proven optimal'}, lower bound "
                   f"{result['lower_bound']:g}, {result['seconds']:.2f} s")
