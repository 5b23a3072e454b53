"""Issue 18: one seed, one flight. The demo flown twice gives the same captures.jsonl,
byte for byte apart from the wall-clock field (time_utc), and the same scores."""

from __future__ import annotations

import json
import subprocess
import sys

import yaml

from tests.conftest import REPO

WALL_CLOCK_FIELDS = ("time_utc",)


def _cli() -> list[str]:
    """The fly-plan command line of this checkout (the app package once it has moved)."""
    module = "flyplan" if (REPO / "flyplan" / "__main__.py").is_file() else "sitl.cli"
    return [sys.executable, "-m", module]


def _site(tmp_path):
    doc = yaml.safe_load((REPO / "configs" / "demo.yaml").read_text())
    doc["optimizer"].update({"population": 10, "max_generations": 8, "tsp_time_limit_s": 3})
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _fly(site, out, speedup: str) -> list[bytes]:
    r = subprocess.run([*_cli(), str(site), "--out", str(out), "--speedup", speedup,
                        "--rerun", "off"], capture_output=True, text=True, cwd=REPO,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    lines = (out / "flight" / "captures.jsonl").read_bytes().splitlines()
    assert lines
    out_lines = []
    for line in lines:
        rec = json.loads(line)
        for key in WALL_CLOCK_FIELDS:
            rec.pop(key)
        out_lines.append(json.dumps(rec, sort_keys=True).encode())
    return out_lines


def test_one_seed_gives_identical_captures_and_scores(tmp_path):
    site = _site(tmp_path)
    # Different speed-ups: the wall clock paces the two flights differently on purpose.
    first = _fly(site, tmp_path / "a", "40")
    second = _fly(site, tmp_path / "b", "25")
    assert first == second
    scores = [json.loads((tmp_path / d / "flight" / "rescore.json").read_text())["executed"]
              for d in ("a", "b")]
    assert scores[0] == scores[1]
