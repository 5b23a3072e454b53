"""The ``fly-plan`` command line: parse, call one action, report.

``fly-plan SITE.yaml [OPTIONS]`` is the main job (``fly-plan fly``); the other commands
each do one step. Known errors and command-line errors end as one line on stderr with
the exit status of :mod:`flyplan.cli.exitcodes`, without a traceback or a usage dump.
"""

from __future__ import annotations

import sys

import click

from flyplan import interrupts
from flyplan.cli.exitcodes import (EXIT_INTERRUPTED, EXIT_OK, error_line, exit_code_for,
                                   known_errors)
from flyplan.cli.export import export
from flyplan.cli.fly import fly
from flyplan.cli.plan import plan
from flyplan.cli.refly import refly
from flyplan.cli.rescore import rescore
from flyplan.cli.score import score
from flyplan.cli.simulate import simulate
from flyplan.cli.sitl import sitl
from flyplan.cli.tsp import tsp

SITE_SUFFIXES = (".yaml", ".yml")


class FlyPlanGroup(click.Group):
    """A click group where ``fly-plan SITE.yaml ...`` means ``fly-plan fly SITE.yaml ...``
    and every known error becomes one line and its exit status."""

    def resolve_command(self, ctx: click.Context, args: list[str]):
        if args and args[0] not in self.commands and args[0].endswith(SITE_SUFFIXES):
            args = ["fly"] + list(args)
        return super().resolve_command(ctx, args)

    def format_usage(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        formatter.write_usage(ctx.command_path, "SITE.yaml [FLY OPTIONS]")
        formatter.write_usage(ctx.command_path, "COMMAND [ARGS]...", prefix="   or: ")

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        try:
            with interrupts.session():  # Ctrl-C / SIGTERM: one line, exit 130
                status = super().main(args, prog_name, complete_var, standalone_mode=False,
                                      **extra)
        except click.Abort:  # a KeyboardInterrupt outside the session's handling
            click.echo("fly-plan: interrupted", err=True)
            status = EXIT_INTERRUPTED
        except tuple(cls for cls, _ in known_errors()) as exc:
            click.echo(error_line(exc), err=True)
            status = exit_code_for(exc)
        status = status if isinstance(status, int) else EXIT_OK
        if standalone_mode:
            sys.exit(status)
        return status


@click.group(cls=FlyPlanGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="fly-plan")
def main() -> None:
    """Plan, fly and check drone photo surveys for 3D reconstruction.

    \b
    The main job:  fly-plan SITE.yaml [--out DIR] [--connect URL] ...
    plans the survey of SITE.yaml, flies it (built-in SITL unless --connect), records
    every photo's pose and re-scores the flight (the options of `fly-plan fly --help`).
    """


for _command in (fly, plan, score, export, tsp, sitl, rescore, refly, simulate):
    main.add_command(_command)
