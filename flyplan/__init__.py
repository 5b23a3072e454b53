"""fly-plan, the application: the only package that knows the others.

``flyplan.cli`` parses the command line and calls one function of ``flyplan.actions``
per command; ``flyplan.reports`` turns results into Markdown and figures. The layers
below (``mission``, ``reconstruction``, ``sitl``, ``planner``) never import this package.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fly-plan")
except PackageNotFoundError:  # pragma: no cover - running from a tree that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
