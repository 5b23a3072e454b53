"""``fly-plan export``."""

from __future__ import annotations

import click

from flyplan.cli.options import plan_name_option


@click.command()
@click.argument("plan_file", metavar="PLAN.json", type=click.Path(dir_okay=False))
@click.option("--format", "fmt", required=True,
              type=click.Choice(["plan", "waypoints", "kml", "geojson"]),
              help="QGroundControl .plan, QGC WPL 110 .waypoints, KML or GeoJSON.")
@click.option("-o", "--output", "out", required=True, type=click.Path(dir_okay=False),
              help="File to write, in an existing folder (FILE_1, FILE_2, ... for several "
                   "sorties).")
@plan_name_option("Which plan of the file")
@click.option("--site", "site_file", metavar="SITE.yaml", type=click.Path(dir_okay=False),
              help="Site file (default: the one the plan file names).")
def export(plan_file: str, fmt: str, out: str, plan_name: str, site_file: str | None) -> None:
    """Re-export a plan of a plan.json as a mission file, after the safety check."""
    from flyplan.actions.export import export as export_action

    for path in export_action(plan_file, fmt, out, site_file, plan_name):
        click.echo(f"written {path}")
