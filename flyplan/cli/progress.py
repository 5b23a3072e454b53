"""The one progress display of the CLI: a rich progress bar on stderr, shown only on a
terminal and never with ``--json``."""

from __future__ import annotations

import sys
from typing import Callable


class ConsoleProgress:
    """Tasks with a description, a bar, an info text and the elapsed time."""

    def __init__(self, as_json: bool = False, transient: bool = True):
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
        show = not as_json and sys.stderr.isatty()
        self.shown = show  # False: a plain terminal (or --json) gets plain lines instead
        self.bar = Progress(TextColumn("{task.description}"), BarColumn(),
                            TextColumn("{task.fields[info]}"), TimeElapsedColumn(),
                            console=Console(stderr=True), transient=transient,
                            disable=not show)

    def __enter__(self) -> "ConsoleProgress":
        self.bar.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.__exit__(*exc)

    def task(self, description: str, total: float | None = None, visible: bool = True) -> int:
        return self.bar.add_task(description, total=total, info="", visible=visible)

    def update(self, task: int, **fields) -> None:
        self.bar.update(task, **fields)

    def finish(self, task: int) -> None:
        """Show ``task`` as complete."""
        total = self.bar.tasks[task].total or 1
        self.bar.update(task, completed=total, total=total)

    def generations(self, task: int) -> Callable[[int, float, float, str], None]:
        """The optimiser's ``progress(generation, best, mean, stop_reason)`` callback for
        ``task``; the last generation's carries why the run stopped."""
        def progress(g: int, best: float, mean: float, stop_reason: str = "") -> None:
            why = f", {stop_reason}" if stop_reason else ""
            self.bar.update(task, completed=g,
                            info=f"gen {g} best {best:.4f} mean {mean:.4f}{why}")
        return progress
