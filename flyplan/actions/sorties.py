"""Field runs of the main job: the ground on the way home (for the checklist's RTL line),
and resuming a run (``fly-plan fly SITE --resume DIR``) from the first photo not taken.

A run's folder holds everything a field run needs offline: the plan, the report, the
DEM (``terrain.tif``), the mission files and the flight record. Resuming reuses its plan
and report as they are (the site file may have moved on since: the photos are those of
the plan that was flown) and appends to its record, so the photos of both runs are
matched, in order, to the plan's tour: each photo is taken once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mission.build import Mission
from mission.errors import MissionError
from mission.files.planfile import read_plans
from mission.flight.record import read_captures
from mission.site import SiteBundle


class ResumeError(MissionError, ValueError):
    """``--resume DIR`` names no run that can be resumed."""

    exit_code = 2


def home_path_terrain_max_amsl_m(bundle: SiteBundle, m: Mission) -> float:
    """The highest ground (raw DEM, AMSL) under the straight lines from each sortie's last
    photo home: what an RTL from there flies over."""
    t = bundle.site.terrain
    home = np.asarray(bundle.site.home_enu_m, float)
    step = 0.5 * t.raw_resolution_m
    best = -np.inf
    for s in m.sorties:
        photos = [w for w in s.waypoints if w.photo >= 0]
        if not photos:
            continue
        a = photos[-1].enu_m
        n = max(2, int(np.ceil(np.hypot(*(home[:2] - a[:2])) / step)) + 1)
        f = np.linspace(0.0, 1.0, n)
        x, y = a[0] + f * (home[0] - a[0]), a[1] + f * (home[1] - a[1])
        best = max(best, float(np.max(t.ground_max_at(x, y))))
    return best if np.isfinite(best) else float(bundle.home_alt_amsl_m)


def resume_state(out: Path, frame) -> tuple[np.ndarray, dict, int]:
    """(the plan's optimised views in tour order, its report, photos already taken) of the
    run in ``out``; one line when there is nothing to resume."""
    plan, report = out / "plan.json", out / "report.json"
    caps = out / "flight" / "captures.jsonl"
    for p in (plan, report, caps):
        if not p.is_file():
            raise ResumeError(f"--resume {out}: {p.name} is missing; resume a folder that "
                              f"an earlier fly-plan run wrote (its --out)")
    try:
        views = read_plans(plan, frame)["optimized"]
        doc = json.loads(report.read_text())
    except (KeyError, ValueError) as e:
        raise ResumeError(f"--resume {out}: cannot read its plan ({e})") from None
    done = len(read_captures(caps))
    if done >= len(views):
        raise ResumeError(f"--resume {out}: every photo of its plan is taken ({done} of "
                          f"{len(views)}); nothing is left to fly")
    return views, doc, done
