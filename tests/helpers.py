"""Helpers shared by the tests (fixtures stay in conftest.py): paths, tiny synthetic
terrains and sites, small site files, and the built-in SITL over real UDP on 127.0.0.1."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from flyplan.actions.fly import free_udp_port
from mission.build import VehicleConfig, build_mission
from mission.frames import LocalFrame, utm_crs_wkt
from planner.camera import Camera, preset
from planner.site import Site, Survey
from planner.synthetic import fractal_noise
from planner.terrain import dem_from_array, make_terrain
from reconstruction.truth import Truth, add_detail
from sitl import SimConfig, SimVehicle

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
CASE1 = REPO / "configs" / "case1_spillway.yaml"
DEMO = REPO / "configs" / "demo.yaml"


def fly_plan(*args, cwd=None, timeout_s: float = 300) -> subprocess.CompletedProcess:
    """Run ``python -m flyplan ARGS`` (the ``fly-plan`` command) in ``cwd`` (default: the
    repository), capturing its text output."""
    return subprocess.run([sys.executable, "-m", "flyplan", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd or REPO, timeout=timeout_s)


def shared(*parts: str) -> Path:
    """Path under ../shared/data, skipping the test when it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"{p} is absent (the shared data folder is not beside the repo)")
    return p


def terrain_from_heights(heights: np.ndarray, res: float, roi_half: float, margin: float = 5.0):
    """Terrain of a south-to-north height grid centred on the origin, square ROI."""
    ny, nx = heights.shape
    dem = dem_from_array(heights, -nx * res / 2, -ny * res / 2, res, "", "test")
    roi = np.array([[-roi_half, -roi_half], [roi_half, -roi_half], [roi_half, roi_half],
                    [-roi_half, roi_half]])
    return make_terrain(dem, roi, (0.0, 0.0), res, margin)


def make_site(terrain, camera, gsd_m=0.01, **kw) -> Site:
    survey = Survey(gsd_m=gsd_m, max_gsd_m=kw.pop("max_gsd_m", 1.5 * gsd_m), **kw)
    return Site("test", terrain, camera, survey, np.array([0.0, 0.0, 0.0]))


def rough_site(n: int, roi_half: float, margin: float) -> Site:
    """A site on n x n cells (0.5 m) of rough fractal ground (3 m relief, seed 2), Canon
    A4000 at 5 mm GSD: the optimiser tests' small site."""
    h = 3.0 * fractal_noise((n, n), 0.5, np.random.default_rng(2), beta=3.0)
    t = terrain_from_heights(h, 0.5, roi_half, margin=margin)
    return make_site(t, preset("canon_a4000"), gsd_m=0.005)



def small_site(tmp_path: Path, **changes) -> Path:
    """Case 1 shrunk to 120 m at 1 m; ``changes``: dotted keys (None removes a key)."""
    doc = yaml.safe_load(CASE1.read_text())
    doc["terrain"]["synthetic"]["size_m"] = 120
    doc["terrain"]["planning_resolution_m"] = 1.0
    for dotted, value in changes.items():
        node = doc
        keys = dotted.split(".")
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path



def small_demo(tmp_path, **changes):
    """The demo site with a small, quick optimiser; ``changes``: top-level sections."""
    doc = yaml.safe_load(DEMO.read_text())
    doc["optimizer"].update({"population": 10, "max_generations": 8, "tsp_time_limit_s": 3})
    for k, v in changes.items():
        doc[k] = v
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


GULLY = REPO / "configs" / "mt_st_helens_gully.yaml"


def steep_gully(tmp_path: Path, **vehicle) -> Path:
    """The steep Mt St Helens gully site (configs/mt_st_helens_gully.yaml: 6 photos near
    the 120 m ceiling over a real 10 m DEM), written into ``tmp_path`` with its DEM's path
    made absolute; ``vehicle``: changed vehicle settings."""
    doc = yaml.safe_load(GULLY.read_text())
    doc["terrain"]["dem"] = str((GULLY.parent / doc["terrain"]["dem"]).resolve())
    doc["vehicle"].update(vehicle)
    path = tmp_path / "gully.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def copy_plan(src: Path, dst: Path, names=("plan.json", "report.json")) -> Path:
    """``dst`` (made if need be) with the plan files of the output folder ``src``: a flight
    that re-uses a plan, so that only the flight differs."""
    dst.mkdir(parents=True, exist_ok=True)
    for name in names:
        (dst / name).write_bytes((src / name).read_bytes())
    return dst


def planned_demo(tmp: Path, **changes) -> tuple[Path, Path]:
    """(site file, output folder) of the small demo planned once in ``tmp``: module
    fixtures fly copies of it (:func:`copy_plan`), so only the flights differ."""
    from flyplan.actions.fly import plan_or_reuse
    from mission.site import load_site
    site = small_demo(tmp, **changes)
    out = tmp / "planned"
    out.mkdir()
    plan_or_reuse(load_site(site), out)
    return site, out


HOME_LAT, HOME_LON, HOME_ALT = 40.27, -111.63, 1400.0


def start_vehicle(**kw) -> SimVehicle:
    faults = kw.pop("faults", None)
    args = dict(home_lat_deg=HOME_LAT, home_lon_deg=HOME_LON, home_alt_amsl_m=HOME_ALT,
                api_port=free_udp_port(), gcs_port=free_udp_port(), speedup=10.0, seed=3)
    args.update(kw)
    cfg = SimConfig(**args)
    if faults is not None:
        cfg.faults = faults
    return SimVehicle(cfg).start()


def small_mission(autopilot: str = "px4", n: int = 4):
    """A mission of n photos over flat ground around home, with mixed angles."""
    f0 = LocalFrame(utm_crs_wkt(HOME_LON, HOME_LAT), 0.0, 0.0)
    e, nn = f0.lonlat2enu(HOME_LON, HOME_LAT)
    frame = LocalFrame(f0.crs_wkt, float(e), float(nn))  # origin at home
    terrain = terrain_from_heights(np.full((121, 121), HOME_ALT), 1.0, 30.0, margin=30.0)
    az = [0.0, 90.0, 180.0, 270.0, 45.0, 135.0]
    el = [-90.0, -60.0, -45.0, -70.0, -80.0, -50.0]
    views = np.array([[10.0 * np.cos(k), 10.0 * np.sin(k) + 5.0, HOME_ALT + 20.0 + k,
                       az[k % 6], el[k % 6]] for k in range(n)])
    m = build_mission(views, frame, terrain, np.array([0.0, 0.0, HOME_ALT]), HOME_ALT,
                      VehicleConfig(autopilot=autopilot, settle_time_s=0.5))
    return m, views, frame


def wait_for(pred, timeout_s: float, what: str):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def pymavlink_gcs(port: int):
    from pymavlink import mavutil
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                      source_component=190, dialect="ardupilotmega")
    hb = conn.wait_heartbeat(timeout=10)
    assert hb is not None
    return conn


# --- reconstruction: a tiny rendered scene ---------------------------------------------
CAM = Camera(6.17, 5.0, 4608, 3456, name="test camera")  # a small compact camera


def tiny_truth(seed: int = 2) -> Truth:
    """A 40 m x 40 m rough mound at 0.2 m with a 12 m square ROI in the middle."""
    res = 0.2
    n = 201
    x = (np.arange(n) - n // 2) * res
    gx, gy = np.meshgrid(x, x)
    h = 100.0 + 3.0 * np.exp(-(gx ** 2 + gy ** 2) / 150.0) + \
        0.4 * fractal_noise((n, n), res, np.random.default_rng(seed), beta=3.0)
    h = add_detail(h, res, 0.02, seed)
    roi = np.array([[-6.0, -6.0], [6.0, -6.0], [6.0, 6.0], [-6.0, 6.0]])
    return Truth(h, float(x[0]), float(x[0]), res, roi, texture_seed=seed)


def ring_views(n: int = 8, radius_m: float = 9.0, height_m: float = 118.0,
               elevation_deg: float = -62.0) -> np.ndarray:
    """Cameras on a circle looking at the centre (convergent, good geometry)."""
    a = np.radians(np.arange(n) * 360.0 / n)
    x, y = radius_m * np.sin(a), radius_m * np.cos(a)
    az = (np.degrees(a) + 180.0) % 360.0
    return np.column_stack([x, y, np.full(n, height_m), az, np.full(n, elevation_deg)])



# --- a Rerun viewer, headless ----------------------------------------------------------
class HeadlessViewer:
    """``rerun --port P --save FILE`` (the viewer of rerun-sdk without a window): takes SDK
    connections as a viewer does and writes what it receives to FILE."""

    def __init__(self, tmp_path: Path):
        import shutil
        import socket
        self.rerun = shutil.which("rerun")
        if self.rerun is None:
            pytest.skip("the rerun viewer (rerun-sdk) is not installed")
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self.path = Path(tmp_path) / "received.rrd"
        self.proc = subprocess.Popen([self.rerun, "--port", str(self.port), "--save",
                                      str(self.path)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        wait_for(self._listening, 20, "the rerun server")
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"

    def _listening(self) -> bool:
        import socket
        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
            return True
        except OSError:
            return False

    def received(self) -> set[str]:
        """Stop the viewer; the entity paths of everything it received."""
        import re
        import signal
        time.sleep(0.5)
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=10)
        r = subprocess.run([self.rerun, "rrd", "print", str(self.path)], capture_output=True,
                           text=True, timeout=60)
        return set(re.findall(r"world/[a-z_/0-9]+", r.stdout))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)
