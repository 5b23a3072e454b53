"""Ctrl-C and SIGTERM in the command line: one line, exit 130, nothing half-written.

Python runs a signal handler only between bytecodes of the main thread, so a Ctrl-C during
a long call into compiled code (HiGHS solving the tour, a numba kernel scoring a
population) took effect only when that call returned: ~16 s into ``fly-plan plan``. Here
:func:`signal.set_wakeup_fd` wakes a watcher thread the moment the signal arrives, even
while the main thread is inside such a call:

* inside :func:`computing` (planning: nothing is being written, no vehicle involved) the
  watcher ends the process at once, with one line and exit status 130;
* inside :func:`committing` (the plan's files being renamed into place) the stop waits for
  the end of the block, so the folder holds either the old set of files or the new one;
* anywhere else in the session, :class:`Interrupted` is raised in the main thread (the
  command line reports it in one line, exit 130); a flight installs its own handlers
  (it commands the vehicle first), and the watcher leaves those signals to them.

Only :func:`session` (the command line, main thread) turns this on; a library caller keeps
Python's own behaviour.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from contextlib import contextmanager

from mission.errors import MissionError

SIGNALS = (signal.SIGINT, signal.SIGTERM)
EXIT_INTERRUPTED = 130


class Interrupted(MissionError, RuntimeError):
    """Ctrl-C / SIGTERM outside a flight: the command stopped (exit 130)."""

    exit_code = EXIT_INTERRUPTED


class _State:
    """The session's mode and what the watcher needs to act on its own."""

    def __init__(self):
        self.active = False
        self.mode = "raise"  # "raise", "exit" (computing) or "defer" (committing)
        self.pending: int | None = None  # a signal held back while committing
        self.what = "planning"


_state = _State()


def _name(signum: int) -> str:
    return "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"


def _exit_now(signum: int) -> None:
    """One line on stderr and exit 130 from any thread, whatever the main thread does."""
    clear = b"\r\x1b[2K\x1b[?25h" if sys.stderr.isatty() else b""  # the progress bar
    os.write(2, clear + f"fly-plan: error: interrupted ({_name(signum)}) during "
                        f"{_state.what}: nothing was written\n".encode())
    os._exit(EXIT_INTERRUPTED)


def _handler(signum, frame) -> None:
    """The Python-level handler: raise, hold back while committing, or leave the exit to
    the watcher while computing."""
    if _state.mode == "defer":
        _state.pending = signum
    elif _state.mode == "raise":
        raise Interrupted(f"interrupted ({_name(signum)})")


def _watch(fd: int) -> None:
    """Read the signal numbers the C-level handler writes; end the process when computing."""
    while True:
        try:
            data = os.read(fd, 64)
        except OSError:
            return
        if not data:
            return
        for signum in data:
            if signum == 0:
                return  # the session is over
            if signum in SIGNALS and _state.mode == "exit" and \
                    signal.getsignal(signum) is _handler:
                _exit_now(signum)


@contextmanager
def session():
    """The command line's handling of SIGINT/SIGTERM (main thread only; else nothing)."""
    if threading.current_thread() is not threading.main_thread() or _state.active:
        yield
        return
    r, w = os.pipe()
    os.set_blocking(w, False)
    old_fd = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
    old = {sig: signal.signal(sig, _handler) for sig in SIGNALS}
    watcher = threading.Thread(target=_watch, args=(r,), name="fly-plan-interrupts",
                               daemon=True)
    _state.active, _state.mode, _state.pending = True, "raise", None
    watcher.start()
    try:
        yield
    finally:
        _state.active = False
        for sig, h in old.items():
            signal.signal(sig, h)
        signal.set_wakeup_fd(old_fd)
        os.write(w, b"\0")
        watcher.join(timeout=2)
        os.close(w)
        os.close(r)


@contextmanager
def computing(what: str = "planning"):
    """A stretch with nothing to lose: a signal ends the process at once."""
    if not _state.active:
        yield
        return
    before = _state.mode, _state.what
    _state.mode, _state.what = "exit", what
    try:
        yield
    finally:
        _state.mode, _state.what = before


@contextmanager
def committing():
    """Files being put in place: a signal waits for the end of the block, then raises."""
    if not _state.active:
        yield
        return
    before, _state.mode, _state.pending = _state.mode, "defer", None
    try:
        yield
    finally:
        _state.mode = before
        signum, _state.pending = _state.pending, None
    if signum is not None:
        raise Interrupted(f"interrupted ({_name(signum)}) while the plan was written: its "
                          "files are complete")
