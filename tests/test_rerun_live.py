"""Issue 19, the operator's live view: --rerun spawn streams to a real Rerun viewer
process, run headless (``rerun --port P --save FILE``: the viewer's gRPC server, writing
what it receives), read back from that file. (--rerun connect over a whole flight:
tests/test_operator.py, in the field run's second half.)"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tests.helpers import HeadlessViewer


def test_spawn_finds_the_viewer_on_its_port_and_streams_the_flight_live(tmp_path):
    """--rerun spawn: a viewer already on the port is used (none is started headless)."""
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
