"""The steep gully's terrain-following mission flown on REAL ArduCopter SITL (issue 28
item 1): six photos near the 120 m ceiling over a real 10 m DEM, a straight leg between
two of them over a dip that would rise above max_agl_m, flown through the pass-through
waypoints the mission inserts there. Uses the harness of tests/test_real_autopilots.py
(skipped where ../shared/tools/ardupilot-sitl is absent or no namespace can be made).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from flyplan.actions.fly import plan_or_reuse
from flyplan.actions.plan import home_lla, make_mission
from mission import encode
from mission.files.planfile import read_plans
from mission.site import load_site
from tests.helpers import steep_gully
from tests.test_real_autopilots import _check_flight, _dataflash_cams, _need, fly_real

LO_M, HI_M = 5.0, 120.0


@pytest.fixture(scope="module")
def steep_flight(tmp_path_factory):
    """(completed process, bundle, mission, output folder, fly-plan's JSON or None)."""
    _need("ardupilot")
    tmp = tmp_path_factory.mktemp("steep")
    site = steep_gully(tmp, autopilot="ardupilot")
    bundle = load_site(site)
    out = tmp / "out"
    out.mkdir()
    plan_or_reuse(bundle, out)  # planned here, outside the namespace; the flight re-uses it
    mission = make_mission(bundle, read_plans(out / "plan.json", bundle.frame)["optimized"])
    h = home_lla(bundle)
    home = f"{h['lat_deg']:.8f},{h['lon_deg']:.8f},{h['alt_amsl_m']:.2f}"
    r = fly_real(tmp, "ardupilot", [], ["--home", home],
                 shell=f"FLY {site} --out {out} --json > {tmp}/flight.json")
    doc = tmp / "flight.json"
    return r, bundle, mission, out, (json.loads(doc.read_text()) if r.returncode == 0
                                     else None)


def test_ardupilot_flies_every_photo_of_the_steep_site(steep_flight):
    r, _, mission, _, result = steep_flight
    assert r.returncode == 0, r.stderr[-3000:]
    assert mission.waypoints_added >= 1  # the site still needs terrain following
    assert result["photos_planned"] == mission.n_photos
    _check_flight(result, _dataflash_cams(result["autopilot_log"]["path"]))


def test_ardupilot_reaches_every_pass_through_waypoint(steep_flight):
    from pymavlink import mavutil
    r, _, mission, out, _ = steep_flight
    assert r.returncode == 0, r.stderr[-3000:]
    (s,) = mission.sorties
    vias = {it.seq for it in encode.ardupilot_items(mission, s)
            if it.command == encode.NAV_WAYPOINT and it.seq > 0 and it.photo < 0}
    log = mavutil.mavlink_connection(str(out / "flight" / "mavlink.tlog"))
    reached = set()
    while (msg := log.recv_match(type="MISSION_ITEM_REACHED")) is not None:
        reached.add(msg.seq)
    assert vias and vias <= reached, (sorted(vias), sorted(reached))


def test_ardupilot_track_keeps_inside_the_band_between_the_photos(steep_flight):
    """What the real autopilot flew from the first photo to the last, over the raw DEM:
    inside the band, give or take its path-following error (3 m)."""
    r, bundle, mission, out, _ = steep_flight
    assert r.returncode == 0, r.stderr[-3000:]
    track = [json.loads(x) for x in (out / "flight" / "track.jsonl").read_text().splitlines()]
    xyz = np.array([[p["east_m"], p["north_m"], p["alt_amsl_m"]] for p in track])
    photos = [w.enu_m for w in mission.sorties[0].waypoints if w.photo >= 0]
    # The track from its pass nearest the first photo to its pass nearest the last one.
    i0 = int(np.argmin(np.linalg.norm(xyz - photos[0], axis=1)))
    i1 = int(np.argmin(np.linalg.norm(xyz - photos[-1], axis=1)))
    assert i1 - i0 > 20
    t = bundle.site.terrain
    clear = xyz[i0:i1 + 1, 2] - t.raw_height_at(xyz[i0:i1 + 1, 0], xyz[i0:i1 + 1, 1])
    assert LO_M - 3.0 <= clear.min() and clear.max() <= HI_M + 3.0, (clear.min(), clear.max())
