"""Terrain following along the photo legs (issue 28 item 1).

A steep site plans a mission whose photos are all inside [min_clearance_m, max_agl_m]
above the ground while a straight leg between two of them crosses a dip and rises above
max_agl_m. The mission follows the terrain there with pass-through waypoints, counted in
the flight time and the battery split, shown in every export, and flown by the built-in
SITL; only a leg that no such path can fly is refused, by leg, place and reason.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from flyplan.actions.plan import make_mission
from mission import encode
from mission.build import MissionSafetyError, VehicleConfig, build_mission, sortie_time_s
from mission.files.planfile import read_plans
from mission.site import load_site
from planner.legcost import terrain_following_matrix
from planner.tsp import euclidean_matrix
from tests.helpers import fly_plan, steep_gully, terrain_from_heights

LO_M, HI_M = 5.0, 120.0  # the gully site's band: default min_clearance_m, its max_agl_m


@pytest.fixture(scope="module")
def planned_gully(tmp_path_factory):
    """``fly-plan plan`` on the gully: (site file, output folder, completed process)."""
    tmp = tmp_path_factory.mktemp("gully")
    site = steep_gully(tmp)
    r = fly_plan("plan", site, "--out", tmp / "out", "--json")
    return site, tmp / "out", r


@pytest.fixture(scope="module")
def gully(planned_gully):
    """(bundle, report, optimised mission) of the planned gully."""
    site, out, r = planned_gully
    assert r.returncode == 0, r.stderr[-3000:]
    bundle = load_site(site)
    views = read_plans(out / "plan.json", bundle.frame)["optimized"]
    return bundle, json.loads(r.stdout), make_mission(bundle, views)


def _between_photos(wps):
    """The consecutive waypoint pairs from the first photo to the last."""
    ph = [k for k, w in enumerate(wps) if w.photo >= 0]
    return list(zip(wps[ph[0]:ph[-1]], wps[ph[0] + 1:ph[-1] + 1]))


def _pass_through(wps):
    return [b for _, b in _between_photos(wps) if b.photo < 0]


def test_steep_site_plans_exit_0_with_its_legs_inside_the_band(planned_gully, gully):
    _, out, r = planned_gully
    _, report, m = gully
    mission = report["plans"]["optimized"]["mission"]
    tf = mission["terrain_following"]
    assert mission["refused"] is None and (out / "mission.plan").exists()
    assert tf["straight_max_agl_m"] > HI_M  # the straight legs: the mission once refused
    assert LO_M <= tf["min_clearance_m"] and tf["max_agl_m"] <= HI_M
    assert 1 <= tf["legs_followed"] <= tf["waypoints_added"] == m.waypoints_added
    assert tf["legs"] == len(m.legs) == m.n_photos - len(m.sorties)
    md = (out / "report.md").read_text()
    assert f"{tf['waypoints_added']} pass-through waypoints follow the terrain" in md
    for leg in tf["followed"]:
        assert leg["straight_max_agl_m"] > HI_M or leg["straight_min_clearance_m"] < LO_M
        assert f"| photo {leg['from_photo']} -> {leg['to_photo']} | " \
               f"{leg['waypoints_added']} |" in md


def test_every_piece_of_every_leg_keeps_inside_the_band_sampled_densely(gully):
    bundle, _, m = gully
    t = bundle.site.terrain
    for s in m.sorties:
        for a, b in _between_photos(s.waypoints):
            clear = t.clearance_along_m(a.enu_m, b.enu_m, step_m=1.0)  # 10 samples a cell
            assert LO_M <= clear.min() and clear.max() <= HI_M, (a, b)
    assert sum(len(_pass_through(s.waypoints)) for s in m.sorties) == m.waypoints_added


def test_pass_through_waypoints_hold_nothing_and_keep_yaw_and_gimbal(gully):
    _, _, m = gully
    for s in m.sorties:
        last = None
        for w in s.waypoints:
            if w.photo >= 0:
                last = w
            elif last is not None and w in _pass_through(s.waypoints):
                assert w.loiter_time_s == 0.0
                assert (w.yaw_deg, w.gimbal_pitch_deg) == (last.yaw_deg, last.gimbal_pitch_deg)


def test_flight_time_counts_the_pass_through_waypoints(gully):
    bundle, report, m = gully
    home, v = np.asarray(m.home_enu_m), bundle.config.vehicle
    without = 0.0
    for s in m.sorties:
        assert s.flight_time_s == pytest.approx(sortie_time_s(home, list(s.waypoints), v)[0])
        skip = {id(w) for w in _pass_through(s.waypoints)}
        without += sortie_time_s(home, [w for w in s.waypoints if id(w) not in skip], v)[0]
    assert m.flight_time_s > without  # the followed legs sink and climb: slower
    assert report["plans"]["optimized"]["mission"]["flight_time_s"] == round(m.flight_time_s, 1)


def test_exports_hold_the_pass_through_waypoints(planned_gully, gully):
    _, out, _ = planned_gully
    _, _, m = gully
    (s,) = m.sorties
    n_transit = sum(1 for w in s.waypoints if w.photo < 0)
    assert n_transit >= m.waypoints_added >= 1
    plan = json.loads((out / "mission.plan").read_text())["mission"]["items"]
    nav = [it for it in plan if it["command"] == encode.NAV_WAYPOINT]
    assert len(nav) == len(s.waypoints)
    assert sum(it["command"] == encode.IMAGE_START_CAPTURE for it in plan) == m.n_photos
    for w in _pass_through(s.waypoints):
        assert any(it["params"][0] == 0 and it["params"][4] == pytest.approx(w.lat_deg)
                   and it["params"][5] == pytest.approx(w.lon_deg)
                   and it["Altitude"] == pytest.approx(w.alt_rel_m, abs=1e-3) for it in nav)
    rows = (out / "mission_px4.waypoints").read_text().splitlines()[2:]  # after home
    assert sum(r.split("\t")[3] == str(encode.NAV_WAYPOINT) for r in rows) == len(s.waypoints)
    kml = (out / "mission.kml").read_text()
    assert kml.count("pass-through (no photo)") == n_transit
    kinds = [f["properties"]["kind"] for f in
             json.loads((out / "plan.geojson").read_text())["features"]]
    assert kinds.count("waypoint") == n_transit and kinds.count("photo") == m.n_photos


def test_the_built_in_sitl_flies_every_photo_and_every_pass_through_waypoint(
        planned_gully, gully, tmp_path):
    from pymavlink import mavutil

    from flyplan.actions.fly import run_flight
    from mission.flight.px4_items import px4_upload_items
    site, out, _ = planned_gully
    _, _, m = gully
    fly_out = tmp_path / "fly"
    shutil.copytree(out, fly_out)  # the flight re-uses the plan
    result = run_flight(str(site), str(fly_out), speedup=40.0, rerun_mode="off")
    assert result["photos_taken"] == result["photos_planned"] == m.n_photos
    (s,) = m.sorties
    items = px4_upload_items(m, s)
    via_seqs = {it.seq for it in items if it.command == encode.NAV_WAYPOINT and it.photo < 0}
    assert via_seqs
    log = mavutil.mavlink_connection(str(fly_out / "flight" / "mavlink.tlog"))
    reached = set()
    while (msg := log.recv_match(type="MISSION_ITEM_REACHED")) is not None:
        reached.add(msg.seq)
    assert via_seqs <= reached


# --- a deep crossing: hand-placed photos on both sides of the gully, same real DEM -----

@pytest.fixture(scope="module")
def across(tmp_path_factory):
    """(bundle, views (4, 5)): two photos on each side of the valley, 110-115 m above
    the ground, in an order that crosses it twice (the straight legs rise ~145 m)."""
    bundle = load_site(steep_gully(tmp_path_factory.mktemp("across")))
    t = bundle.site.terrain

    def view(x, y, agl, az):
        return [x, y, float(t.raw_height_at(x, y)) + agl, az, -60.0]
    views = np.array([view(-130, 20, 110, 90), view(120, 20, 112, 270),
                      view(120, -40, 110, 270), view(-130, -40, 115, 90)])
    return bundle, views


def _build(bundle, views, **vehicle):
    s = bundle.site
    return build_mission(views, bundle.frame, s.terrain, s.home_enu_m, bundle.home_alt_amsl_m,
                         replace(bundle.config.vehicle, **vehicle), s.bounds()[:2])


def test_a_deep_crossing_is_followed_and_encoded_as_pass_through_items(across):
    bundle, views = across
    m = _build(bundle, views)
    crossing = [leg for leg in m.legs if leg.straight_max_agl_m > HI_M + 20.0]
    assert len(crossing) == 2 and all(leg.waypoints_added >= 1 for leg in crossing)
    assert all(LO_M <= leg.min_clearance_m and leg.max_agl_m <= HI_M for leg in m.legs)
    (s,) = m.sorties
    for items in (encode.px4_items(m, s), encode.ardupilot_items(m, s)):
        nav = [it for it in items if it.command == encode.NAV_WAYPOINT and it.seq > 0
               and it.frame == encode.FRAME_GLOBAL_RELATIVE_ALT]
        assert len(nav) == len(s.waypoints)
        assert all(it.param1 == 0 for it in nav if it.photo < 0)  # no hold
        assert encode.photo_item_count(items) == 4  # no photo at a pass-through waypoint


def test_the_battery_split_counts_the_followed_legs(across):
    """A battery between the straight mission's time and the followed one's: the
    followed mission needs two sorties."""
    bundle, views = across
    one = _build(bundle, views)
    (s,) = one.sorties
    home, v = np.asarray(one.home_enu_m), one.vehicle
    skip = {id(w) for w in _pass_through(s.waypoints)}
    straight_s = sortie_time_s(home, [w for w in s.waypoints if id(w) not in skip], v)[0]
    assert one.flight_time_s > straight_s + 5.0
    usable_s = 0.5 * (straight_s + one.flight_time_s)
    two = _build(bundle, views, battery_minutes=usable_s / 60.0 / (1.0 - v.reserve_fraction))
    assert len(two.sorties) == 2 and two.n_photos == 4
    assert all(x.flight_time_s <= usable_s for x in two.sorties)


def test_a_leg_no_path_can_follow_is_refused_by_leg_place_and_reason():
    """Ground that jumps up to 200 m from one 1 m cell to the next, under a 10 m band:
    no straight pieces between waypoints keep inside it."""
    from mission.frames import LocalFrame, utm_crs_wkt
    f0 = LocalFrame(utm_crs_wkt(-111.63, 40.27), 0.0, 0.0)
    e, n = f0.lonlat2enu(-111.63, 40.27)
    frame = LocalFrame(f0.crs_wkt, float(e), float(n))
    h = 1400.0 + 200.0 * np.random.default_rng(0).random((161, 161))
    t = terrain_from_heights(h, 1.0, 40.0, margin=40.0)
    a, b = (-20.0, -17.0), (20.0, 13.0)
    views = np.array([[*a, float(t.raw_height_at(*a)) + 10.0, 90.0, -90.0],
                      [*b, float(t.raw_height_at(*b)) + 10.0, 90.0, -90.0]])
    home_alt = float(t.raw_height_at(-30.0, 0.0))
    with pytest.raises(MissionSafetyError, match=(
            r"^leg photo 0 -> photo 1: no terrain-following path at 40\.\d+, -111\.\d+ "
            r"\(E -?\d+\.\d m, N -?\d+\.\d m\): .* within \d\.\d m \(less than one 1 m DEM "
            r"cell\), more than straight pieces can follow inside the band \[5, 15\] m")):
        build_mission(views, frame, t, np.array([-30.0, 0.0, home_alt]), home_alt,
                      VehicleConfig(min_clearance_m=5.0, max_agl_m=15.0, rtl_alt_m=10.0))


# --- the tour's leg cost ----------------------------------------------------------------

def test_leg_cost_is_the_straight_length_inside_the_band_and_more_across_a_valley():
    x = (np.arange(201) - 100) * 1.0
    valley = np.tile(-np.maximum(0.0, 60.0 - np.abs(x)), (201, 1))  # 60 m deep at x = 0
    pts = np.array([[-80.0, 0.0, 50.0], [80.0, 0.0, 50.0], [-80.0, 30.0, 50.0]])
    cost = terrain_following_matrix(pts, valley, -100.0, -100.0, 1.0, (5.0, 70.0))
    straight = euclidean_matrix(pts)
    assert np.allclose(cost, cost.T) and np.all(np.diag(cost) == 0.0)
    assert cost[0, 2] == pytest.approx(straight[0, 2])  # flat ground: inside the band
    # Across the valley the path keeps 70 m above the ground from where the valley's
    # 45 deg sides fall more than 20 m below the line: 40 m down over 40 m, and back up.
    assert cost[0, 1] == pytest.approx(80.0 + 2 * np.hypot(40.0, 40.0), abs=0.5)
    flat = terrain_following_matrix(pts, np.zeros((201, 201)), -100.0, -100.0, 1.0,
                                    (5.0, 70.0))
    assert np.allclose(flat, straight)


def test_the_tour_orders_the_gully_with_the_followed_leg_costs(gully):
    from flyplan.actions.plan import leg_matrix, order_by_tour
    bundle, report, m = gully
    photos = np.array([[w.east_m, w.north_m, w.alt_amsl_m] for s in m.sorties
                       for w in s.waypoints if w.photo >= 0])
    pts = np.vstack([bundle.site.home_enu_m[None], photos])
    d = leg_matrix(bundle, pts)
    tour_m = sum(d[i, i + 1] for i in range(len(pts) - 1)) + d[len(pts) - 1, 0]
    assert report["plans"]["optimized"]["tour_length_m"] == pytest.approx(tour_m, abs=1e-2)
    assert tour_m > sum(np.linalg.norm(pts[(i + 1) % len(pts)] - pts[i])
                        for i in range(len(pts)))
    views = np.hstack([photos, np.zeros((len(photos), 2))])
    _, tour = order_by_tour(bundle.site.home_enu_m, views[::-1].copy(), 5.0, bundle)
    assert tour.length_m == pytest.approx(tour_m, abs=1e-2)
