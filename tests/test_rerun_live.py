"""Issue 19, the operator's live view: --rerun connect and --rerun spawn stream to a real
Rerun viewer process, run headless (``rerun --port P --save FILE``: the viewer's gRPC
server, writing what it receives), and the stream is read back from that file."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import time

import numpy as np
import pytest

from tests.helpers import small_demo, wait_for

RERUN = shutil.which("rerun")
pytestmark = pytest.mark.skipif(RERUN is None, reason="the rerun viewer (rerun-sdk) is absent")


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class HeadlessViewer:
    """``rerun --port P --save FILE``: takes SDK connections, writes them to FILE."""

    def __init__(self, tmp_path):
        self.port = _free_tcp_port()
        self.path = tmp_path / "received.rrd"
        self.proc = subprocess.Popen([RERUN, "--port", str(self.port), "--save",
                                      str(self.path)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        wait_for(self._listening, 20, "the rerun server")
        self.url = f"rerun+http://127.0.0.1:{self.port}/proxy"

    def _listening(self) -> bool:
        try:
            socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
            return True
        except OSError:
            return False

    def received(self) -> set[str]:
        """Stop the viewer; the entity paths of everything it received."""
        time.sleep(0.5)
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=10)
        r = subprocess.run([RERUN, "rrd", "print", str(self.path)], capture_output=True,
                           text=True, timeout=60)
        import re
        return set(re.findall(r"world/[a-z_/0-9]+", r.stdout))

    def stop(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5)


def test_spawn_finds_the_viewer_on_its_port_and_streams_the_flight_live(tmp_path):
    """--rerun spawn: a viewer already on the port is used (none is started headless)."""
    from types import SimpleNamespace
    from mission.flight.rerun_log import LiveView
    site = SimpleNamespace(name="live-test", home_enu_m=np.zeros(3))  # what LiveView reads
    views = np.array([[0.0, 0.0, 1480.0, 0.0, -90.0], [5.0, 5.0, 1482.0, 90.0, -60.0]])
    viewer = HeadlessViewer(tmp_path)
    try:
        live = LiveView("spawn", viewer.url, site, views)
        live.listener("track", {"east_m": 1.0, "north_m": 2.0, "alt_amsl_m": 1470.0})
        live.listener("captures", {"east_m": 0.1, "north_m": 0.0, "up_m": 1480.0,
                                   "azimuth_deg": 0.0, "elevation_deg": -89.0})
        live.rec.flush()
        live.rec.disconnect()
        got = viewer.received()
    finally:
        viewer.stop()
    assert {"world/plan/camera_0", "world/plan/camera_1", "world/plan/tour",
            "world/flight/vehicle", "world/flight/live_camera_0"} <= got, got


@pytest.mark.slow
def test_connect_streams_a_whole_flight_to_the_viewer(tmp_path):
    from flyplan.actions.fly import run_flight
    viewer = HeadlessViewer(tmp_path)
    try:
        result = run_flight(str(small_demo(tmp_path)), str(tmp_path / "out"), speedup=40.0,
                            rerun_mode="connect", rerun_url=viewer.url)
        got = viewer.received()
    finally:
        viewer.stop()
    n = result["photos_taken"]
    assert n == result["photos_planned"] > 0
    assert {f"world/flight/live_camera_{k}" for k in range(n)} <= got  # live, every photo
    assert {"world/terrain", "world/terrain_executed", "world/flight/track",
            "world/flight/vehicle"} <= got  # and the whole flight after landing
    assert (tmp_path / "out" / "flight" / "flight.rrd").stat().st_size > 0
