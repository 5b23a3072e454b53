"""The ``fly-plan`` command line: one module a command, each a thin call of one action."""

from flyplan.cli.main import main

__all__ = ["main"]
