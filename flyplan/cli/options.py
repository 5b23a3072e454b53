"""Options and argument types that several commands share."""

from __future__ import annotations

import math

import click

PLAN_NAMES_HELP = "grid, noisy_grid, arc or optimized (noisy-grid is accepted too)"


class HomeType(click.ParamType):
    """``LAT,LON,ALT``: degrees, degrees, metres AMSL, all finite, on the globe."""

    name = "LAT,LON,ALT"

    def convert(self, value, param, ctx) -> tuple[float, float, float]:
        if isinstance(value, tuple):
            return value
        try:
            lat, lon, alt = (float(x) for x in str(value).split(","))
        except ValueError:
            self.fail(f"{value!r}: expected LAT,LON,ALT (degrees, degrees, metres AMSL)",
                      param, ctx)
        if not all(math.isfinite(x) for x in (lat, lon, alt)):
            self.fail(f"{value!r}: latitude, longitude and altitude must be finite numbers",
                      param, ctx)
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            self.fail(f"{value!r}: latitude in [-90, 90], longitude in [-180, 180]", param, ctx)
        return lat, lon, alt


def json_option(what: str):
    """``--json``: print ``what`` as JSON instead of the table."""
    return click.option("--json", "as_json", is_flag=True,
                        help=f"Print {what} (JSON) instead of the text report.")


def plan_name_option(help_text: str):
    """``--plan-name``: which plan of a plan.json (one spelling: noisy_grid)."""
    return click.option("--plan-name", metavar="NAME", default="optimized", show_default=True,
                        help=f"{help_text}: {PLAN_NAMES_HELP}.")


def site_argument():
    return click.argument("site_file", metavar="SITE.yaml", type=click.Path(dir_okay=False))
