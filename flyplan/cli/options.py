"""Options and argument types that several commands share."""

from __future__ import annotations

import math

import click

PLAN_NAMES_HELP = ("grid, noisy_grid, arc, double_grid, five_way or optimized (noisy-grid is "
                   "accepted too)")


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


class WindType(click.ParamType):
    """``SPEED,FROM_DEG[,GUST]``: the built-in vehicle's steady wind (m/s, the compass
    direction it blows from) and its gusts (m/s, standard deviation)."""

    name = "SPEED,FROM_DEG[,GUST]"

    def convert(self, value, param, ctx) -> tuple[float, float, float]:
        if isinstance(value, tuple):
            return value
        parts = str(value).split(",")
        try:
            nums = [float(x) for x in parts]
        except ValueError:
            nums = []
        if len(nums) not in (2, 3) or not all(math.isfinite(x) for x in nums):
            self.fail(f"{value!r}: expected SPEED,FROM_DEG[,GUST] (m/s, compass degrees, "
                      f"m/s), e.g. 9,270,3", param, ctx)
        speed, frm, gust = (*nums, 0.5)[:3]
        if not (0 <= speed <= 30 and 0 <= gust <= 15):
            self.fail(f"{value!r}: wind speed 0 to 30 m/s, gusts 0 to 15 m/s", param, ctx)
        return speed, frm % 360.0, gust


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
