"""A second dense judge: OpenMVS's PatchMatch depth maps and fusion (what OpenDroneMap runs).

The SGBM step of :mod:`reconstruction.dense` rectifies photo pairs for a scan-line
matcher, which may punish converging oblique pairs for the matcher's sake rather than the
geometry's. OpenMVS matches patches in 3D (PatchMatch MVS, planes per pixel) across
several views, as photogrammetrists densify. It is an external program (AGPL, called as
separate processes that exchange files; ``../shared/tools/openmvs``, or ``FLYPLAN_TOOLS``):
``InterfaceCOLMAP`` reads the sparse model (PINHOLE cameras, which the simulation's are),
``DensifyPointCloud`` writes the dense ``.ply``. ``min_resolution`` 320 with resolution
level 1 works at half size on the simulation's 1152 px photos (enough to rank plans: its
README measured ~11 min a 50-photo plan on 2 cores; full size ~3.4x that).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reconstruction.errors import EngineError

REPO = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class OpenMvsOptions:
    """DensifyPointCloud's settings (its option names): half size by default."""

    resolution_level: int = 1
    min_resolution: int = 320
    number_views: int = 5
    number_views_fuse: int = 3
    threads: int = 2
    timeout_s: float = 7200.0


def openmvs_bin() -> Path | None:
    """The folder of OpenMVS's programs (``FLYPLAN_TOOLS``/openmvs/bin or
    ../shared/tools/openmvs/bin), or None."""
    env = os.environ.get("FLYPLAN_TOOLS")
    tools = Path(env) if env else REPO.parent / "shared" / "tools"
    b = tools / "openmvs" / "bin"
    return b.resolve() if (b / "DensifyPointCloud").is_file() else None


def missing_libraries(bin_dir: Path) -> list[str]:
    """Shared libraries DensifyPointCloud cannot find (``ldd``), [] when it can run."""
    try:
        out = subprocess.run(["ldd", str(bin_dir / "DensifyPointCloud")], capture_output=True,
                             text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        return []
    return [ln.split()[0] for ln in out.splitlines() if "not found" in ln]


def available() -> str | None:
    """None when OpenMVS can run here, else why not (one line)."""
    b = openmvs_bin()
    if b is None:
        return "OpenMVS not found (../shared/tools/openmvs/bin or FLYPLAN_TOOLS)"
    miss = missing_libraries(b)
    if miss:
        return (f"OpenMVS cannot load {', '.join(miss[:3])} (install the runtime packages "
                f"of {b.parent / 'README.md'})")
    return None


def _run(argv: list[str], cwd: Path, timeout_s: float, log: Path) -> None:
    try:
        p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise EngineError(f"{Path(argv[0]).name} ran past {timeout_s:.0f} s in {cwd}") from None
    log.write_text(p.stdout + p.stderr)
    if p.returncode != 0:
        tail = (p.stdout + p.stderr).strip().splitlines()[-1:] or ["no output"]
        raise EngineError(f"{Path(argv[0]).name} exit {p.returncode} in {cwd}: {tail[0]}")


def read_ply_points(path: Path) -> np.ndarray:
    """The vertices (k, 3) float64 of a .ply (OpenMVS's dense cloud)."""
    from plyfile import PlyData
    v = PlyData.read(str(path))["vertex"]
    return np.stack([v["x"], v["y"], v["z"]], axis=1).astype(np.float64)


def openmvs_cloud(sparse_dir: Path, photo_dir: Path, work_dir: Path,
                  options: OpenMvsOptions = OpenMvsOptions()) -> np.ndarray:
    """OpenMVS's dense cloud (k, 3) of a COLMAP model (``sparse_dir``: cameras, images,
    points3D .bin of PINHOLE cameras; ``photo_dir``: its photos), in the model's frame.
    ``work_dir`` gets the scene, the logs and the .ply (depth maps are removed)."""
    why = available()
    if why:
        raise EngineError(why)
    b = openmvs_bin()
    ws = Path(work_dir)
    if ws.exists():
        shutil.rmtree(ws)  # DensifyPointCloud reuses depth maps it finds: start clean
    (ws / "sparse").mkdir(parents=True)
    for f in ("cameras.bin", "images.bin", "points3D.bin"):
        shutil.copyfile(Path(sparse_dir) / f, ws / "sparse" / f)
    (ws / "images").symlink_to(Path(photo_dir).resolve(), target_is_directory=True)
    o = options
    _run([str(b / "InterfaceCOLMAP"), "-i", ".", "-o", "scene.mvs", "--image-folder",
          "images"], ws, 600, ws / "interface.log")
    _run([str(b / "DensifyPointCloud"), "scene.mvs", "-o", "scene_dense.mvs",
          "--resolution-level", str(o.resolution_level), "--min-resolution",
          str(o.min_resolution), "--number-views", str(o.number_views),
          "--number-views-fuse", str(o.number_views_fuse), "--max-threads", str(o.threads),
          "--remove-dmaps", "1", "--process-priority", "0"], ws, o.timeout_s,
         ws / "densify.log")
    ply = ws / "scene_dense.ply"
    if not ply.is_file():
        raise EngineError(f"DensifyPointCloud wrote no {ply}")
    return read_ply_points(ply)
