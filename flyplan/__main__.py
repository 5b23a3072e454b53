"""``python -m flyplan``: the same as the ``fly-plan`` command."""

import sys

from flyplan.cli import main

if __name__ == "__main__":  # pragma: no cover
    sys.exit(main(prog_name="fly-plan"))
