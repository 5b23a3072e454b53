"""The pilot at the console: the checklist shown, a confirmation before arming a real
vehicle, battery swaps between sorties, keys in flight, and a line per photo on a plain
terminal.

Keys (stdin a terminal, read one at a time in cbreak mode; Ctrl-C stays a signal):
``p`` pause (hold), ``r`` resume, ``h`` RTL, ``l`` land, ``q`` RTL and leave (as Ctrl-C).
Each key's effect is printed with the mode the vehicle then reports.
"""

from __future__ import annotations

import os
import queue
import select
import sys
import threading
from mission.flight.errors import Interrupted

QUIT_KEYS = ("q", "\x04")  # q, Ctrl-D


class Operator:
    """``interactive``: stdin is a terminal (keys and prompts); ``confirm``: ask before
    arming (a real vehicle without --yes); ``swap_prompt``: wait for the pilot at a
    battery swap (a terminal without --yes); ``console``: rich console (None: plain
    lines on stderr)."""

    def __init__(self, interactive: bool, confirm: bool, swap_prompt: bool, console=None,
                 photo_lines: bool = False):
        self.interactive, self.confirm, self.swap_prompt = interactive, confirm, swap_prompt
        self.console = console
        self.photo_lines = photo_lines
        self.rec = self.mission = None
        self.px4 = True
        self.keys: queue.Queue[str] = queue.Queue()
        self.answers: queue.Queue[str] = queue.Queue()
        self.prompting = False
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._tty = None
        self.status = None

    # --- output -------------------------------------------------------------------------
    def say(self, text: str) -> None:
        if self.console is not None:
            self.console.print(text, markup=False, highlight=False)
        else:
            sys.stderr.write(text + "\n")
            sys.stderr.flush()

    def show_checklist(self, checks) -> None:
        """The checklist as a table (rich) or as the plain text saved beside the flight."""
        from mission.flight.checklist import table_text
        if self.console is None:
            self.say("pre-flight checklist:\n" + table_text(checks).rstrip())
            return
        from rich.table import Table
        t = Table(title="pre-flight checklist", title_justify="left")
        for col in ("", "check", "value", "needs"):
            t.add_column(col)
        for c in checks:
            style = "green" if c.ok else ("yellow" if c.overridden else "bold red")
            t.add_row(c.status, c.name, c.value, "" if c.ok else c.need, style=style)
        self.console.print(t)

    # --- the flight's life ----------------------------------------------------------------
    def attach(self, rec, mission, autopilot: str) -> None:
        """The flight has begun: keys go to the vehicle that ``rec`` hears."""
        self.rec, self.mission, self.px4 = rec, mission, autopilot != "ardupilot"
        self._base = len(rec.record.captures)  # a resumed run's earlier photos
        if self.photo_lines:
            rec.record.listeners.append(self._photo_line)
        rec.record.listeners.append(self._takeover_line)
        if not self.interactive:
            return
        self._cbreak()
        for target in (self._read, self._dispatch):
            t = threading.Thread(target=target, daemon=True, name=f"fly-plan-{target.__name__}")
            t.start()
            self._threads.append(t)
        self.say("keys: p pause (hold), r resume, h return (RTL), l land, q RTL and leave")

    def detach(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=2)
        self._threads.clear()
        if self._tty is not None:
            import termios
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._tty)
            self._tty = None

    def _cbreak(self) -> None:
        try:
            import termios
            import tty
            fd = sys.stdin.fileno()
            self._tty = termios.tcgetattr(fd)
            tty.setcbreak(fd)
        except (ImportError, OSError, ValueError):
            self._tty = None  # keys still come, a line at a time

    def _read(self) -> None:
        fd = sys.stdin.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                continue
            data = os.read(fd, 64)
            if not data:  # end of input: no pilot any more
                self.keys.put("\x04")
                return
            for ch in data.decode(errors="replace"):
                self.keys.put(ch)

    def _dispatch(self) -> None:
        """The one consumer of the keys: answers while a question is asked, else commands."""
        while not self._stop.is_set():
            try:
                key = self.keys.get(timeout=0.1)
            except queue.Empty:
                continue
            if self.prompting:
                self.answers.put(key)
            else:
                self._key(key.lower())

    def _key(self, key: str) -> None:
        from mission.flight.errors import FlightError
        from mission.flight.link import _Link
        from mission.flight.operator import KEYS, command_action
        if key in QUIT_KEYS:
            self.say("q: returning to launch and leaving (as Ctrl-C)")
            self.rec.abort.set()
            return
        action = KEYS.get(key)
        if action is None:
            return
        phase = getattr(self.status, "phase", None)
        if phase != "mission":
            self.say(f"{key}: {action} only while the mission flies (now: {phase})")
            return
        st = self.rec.state
        if st.custom_mode != st.commanded_mode:  # someone else has the vehicle
            from mission.flight.takeover import vehicle_mode_name
            self.say(f"{key}: {action} NOT sent - the vehicle is in "
                     f"{vehicle_mode_name(self.px4, st.custom_mode)}, which fly-plan did "
                     f"not command")
            return
        try:
            name = command_action(_Link(self.rec, 3.0), self.px4, action)
        except (FlightError, Interrupted) as e:
            self.say(f"{key}: {action} NOT confirmed: {e}")
            return
        self.rec.record.event("key", f"{key}: {action}, the vehicle reports {name}",
                              action=action, mode=name)
        self.say(f"{key}: {action} - the vehicle reports mode {name}")

    def on_status(self, status) -> None:
        self.status = status

    # --- questions ------------------------------------------------------------------------
    def _ask(self, question: str) -> bool:
        """Wait for Enter/y (True) or n/q (False); a Ctrl-C (recorder.abort) or the end of
        input interrupts."""
        self.prompting = True
        try:
            self.say(question)
            while True:
                if self.rec is not None and self.rec.abort.is_set():
                    raise Interrupted("the pilot's answer")
                try:
                    key = self.answers.get(timeout=0.1).lower()
                except queue.Empty:
                    continue
                if key in ("\n", "\r", "y"):
                    return True
                if key in ("n",) + QUIT_KEYS:
                    return False
        finally:
            self.prompting = False

    def confirm_arming(self, k: int, s, status) -> None:
        """Before arming sortie ``k`` (``s``): the plan, the sortie, its time, the battery;
        the pilot's yes, or :class:`Interrupted` (nothing armed)."""
        if not self.confirm:
            return
        m = self.mission
        battery = self.rec.battery_percent if self.rec is not None else None
        text = (f"ready to arm: sortie {k}/{status.sorties}, {s.n_photos} photos (the plan: "
                f"{m.n_photos} in {len(m.sorties)} sortie(s)), about "
                f"{s.flight_time_s / 60:.1f} min "
                f"({s.distance_m:.0f} m), battery {battery if battery is not None else '?'} %"
                f", {m.vehicle.autopilot}. Arm and fly? [Enter/y: yes, n: no]")
        if not self._ask(text):
            self.rec.record.event("declined", f"the pilot declined sortie {k}")
            raise Interrupted("the pilot declined to arm")

    @property
    def wind_question(self):
        """What asks the pilot about the wind aloft (None with --yes: a warning only)."""
        return self.confirm_wind if self.confirm else None

    def confirm_wind(self, check) -> bool:
        """The vehicle holds in too much wind: go on (True) or return (False)."""
        return self._ask(f"wind aloft {check.value}, above the limit ({check.need}): the "
                         f"vehicle holds. Go on? [Enter/y: go on, n: return to launch]")

    def battery_swap(self, k: int) -> None:
        """Between sorties: wait for the pilot to swap the pack (or stop here)."""
        if not self.swap_prompt:
            return
        if not self._ask(f"sortie {k - 1} landed: battery swapped? press Enter to fly "
                         f"sortie {k} (q: stop here; the rest can be flown with --resume)"):
            raise Interrupted("the pilot stopped at the battery swap")

    def _takeover_line(self, kind: str, rec: dict) -> None:
        """Who took the vehicle, the moment it is seen, and how the following ended."""
        if kind == "events" and rec.get("kind") in ("takeover", "takeover_end"):
            self.say(("TAKEN OVER: " if rec["kind"] == "takeover" else "") + rec["text"])
        elif kind == "events" and rec.get("kind") == "wind_aloft" and not rec.get("ok"):
            self.say("WARNING: " + rec["text"])

    # --- a plain terminal: one line per photo ---------------------------------------------
    def _photo_line(self, kind: str, rec: dict) -> None:
        if kind != "captures" or self.rec is None:
            return
        n = len(self.rec.record.captures)
        photos = [w for s in self.mission.sorties for w in s.waypoints if w.photo >= 0]
        k = n - self._base  # this run's photos (a resumed run flies the rest)
        nxt = photos[k] if k < len(photos) else None
        dist = "last photo" if nxt is None else \
            f"{_dist_m(rec, nxt):.0f} m to the next"
        rx, hz = self.rec.received_fraction, self.rec.heartbeat_hz
        link = (f"{100 * rx:.0f} % packets" if rx is not None else "?") + \
            (f", heartbeat {hz:.1f} Hz" if hz else "")
        self.say(f"photo {k} of {len(photos)}: {dist}, battery "
                 f"{self.rec.battery_percent if self.rec.battery_percent is not None else '?'}"
                 f" %, link {link}")


def _dist_m(capture: dict, wp) -> float:
    import math
    return math.dist((capture["east_m"], capture["north_m"], capture["up_m"]),
                     (wp.east_m, wp.north_m, wp.alt_amsl_m))
