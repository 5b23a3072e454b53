"""``fly-plan export``: one plan of a plan.json as a mission file, after the safety check."""

from __future__ import annotations

from pathlib import Path

from flyplan.actions.score import plan_name as canonical_plan_name
from mission.errors import InputFileError
from mission.files.exports import export_plan_file


def export(plan_file: str | Path, fmt: str, out: str | Path, site_file: str | Path | None = None,
           plan_name: str = "optimized") -> list[Path]:
    """Write plan ``plan_name`` of ``plan_file`` as ``fmt`` to ``out`` (one file a sortie);
    returns the paths. The plan file and the output's folder must exist."""
    plan_path, out_path = Path(plan_file), Path(out)
    if not plan_path.is_file():
        raise InputFileError(f"{plan_path}: plan file not found")
    if not out_path.parent.is_dir():
        raise InputFileError(f"-o {out_path}: folder {out_path.parent} does not exist")
    return export_plan_file(plan_path, fmt, out_path, site_file, canonical_plan_name(plan_name))
