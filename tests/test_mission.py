"""Mission building, safety refusals, sorties, encodings and exports (golden files)."""

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from mission import encode
from mission.files import exports
from mission.frames import LocalFrame, utm_crs_wkt
from mission.build import (MissionSafetyError, VehicleConfig, build_mission, leg_time_s,
                             settle_time_s)
from tests.helpers import terrain_from_heights

GOLDEN = Path(__file__).parent / "golden"
UPDATE = os.environ.get("FLYPLAN_UPDATE_GOLDEN") == "1"


@pytest.fixture(scope="module")
def frame():
    f0 = LocalFrame(utm_crs_wkt(-111.63, 40.27), 0.0, 0.0)
    e, n = f0.lonlat2enu(-111.63, 40.27)
    return LocalFrame(f0.crs_wkt, round(float(e), 2), round(float(n), 2))


@pytest.fixture(scope="module")
def flat():
    return terrain_from_heights(np.full((161, 161), 1400.0), 1.0, 40.0, margin=40.0)


@pytest.fixture(scope="module")
def ridge():
    """Flat at 1400 m with a 30 m high ridge along x = 0."""
    x = (np.arange(161) - 80) * 1.0
    h = 1400.0 + np.tile(np.maximum(0.0, 30.0 - 3.0 * np.abs(x)), (161, 1))
    return terrain_from_heights(h, 1.0, 40.0, margin=40.0)


HOME = np.array([-30.0, -30.0, 1400.0])
VIEWS = np.array([[-20.0, -20.0, 1440.0, 0.0, -90.0],
                  [20.0, -20.0, 1440.0, 90.0, -60.0],
                  [20.0, 20.0, 1445.0, 180.0, -45.0]])


def mission(terrain, frame, views=VIEWS, **kw):
    return build_mission(views, frame, terrain, HOME, 1400.0, VehicleConfig(**kw))


def check_golden(name: str, text: str):
    path = GOLDEN / name
    if UPDATE or not path.exists():
        path.write_text(text)
    assert text == path.read_text(), f"{name} differs from its golden file"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_golden_exports(flat, frame, autopilot):
    m = mission(flat, frame, autopilot=autopilot)
    s = m.sorties[0]
    check_golden(f"{autopilot}.plan", exports.qgc_plan(m, s))
    check_golden(f"{autopilot}.waypoints", exports.waypoints_file(m, s))
    if autopilot == "px4":
        kml = exports.kml_file(m, s, "golden")
        check_golden("mission.kml", kml)
        import xml.etree.ElementTree as ET
        root = ET.fromstring(kml)
        names = [e.text for e in root.iter("{http://www.opengis.net/kml/2.2}name")]
        assert {"photo 0", "view 2", "tour", "geofence", "home"} <= set(names)
        gj = exports.geojson_file(m, s)
        check_golden("plan.geojson", gj)
        kinds = [f["properties"]["kind"] for f in json.loads(gj)["features"]]
        assert kinds.count("photo") == 3 and "tour" in kinds


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_waypoints_load_back_with_pymavlink(flat, frame, tmp_path, autopilot):
    from pymavlink import mavwp
    m = mission(flat, frame, autopilot=autopilot)
    s = m.sorties[0]
    f = tmp_path / "m.waypoints"
    f.write_text(exports.waypoints_file(m, s))
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(f))
    items = encode.raw_items(m, s)
    offset = 0 if autopilot == "ardupilot" else 1  # PX4 items get home as item 0
    assert n == len(items) + offset
    for it in items:
        wp = loader.wp(it.seq + offset)
        assert wp.command == it.command and wp.frame == it.frame
        assert wp.x == pytest.approx(it.x, abs=1e-8) and wp.y == pytest.approx(it.y, abs=1e-8)
        assert wp.z == pytest.approx(it.z, abs=1e-6)
        assert [wp.param1, wp.param2, wp.param3, wp.param4] == pytest.approx(it.params[:4],
                                                                             nan_ok=True)
    home = loader.wp(0)
    assert home.x == pytest.approx(m.home_lat_deg) and home.z == pytest.approx(1400.0)


def test_plan_parses_back_to_the_items(flat, frame):
    for autopilot in ("px4", "ardupilot"):
        m = mission(flat, frame, autopilot=autopilot)
        s = m.sorties[0]
        doc = json.loads(exports.qgc_plan(m, s))
        assert doc["fileType"] == "Plan" and doc["groundStation"] == "QGroundControl"
        assert doc["mission"]["plannedHomePosition"][2] == pytest.approx(1400.0)
        items = encode.raw_items(m, s)[1 if autopilot == "ardupilot" else 0:]
        assert len(doc["mission"]["items"]) == len(items)
        for it, si in zip(items, doc["mission"]["items"]):
            assert si["type"] == "SimpleItem" and si["command"] == it.command
            assert si["frame"] == it.frame
            # NaN ("not used") is null in a .plan, as QGC writes it.
            assert [math.nan if p is None else p for p in si["params"]] == \
                pytest.approx(it.params, nan_ok=True)
        assert len(doc["geoFence"]["polygons"][0]["polygon"]) >= 3


def test_waypoint_contents(flat, frame):
    m = mission(flat, frame)
    w = m.sorties[0].waypoints
    assert [x.photo for x in w] == [0, 1, 2]
    assert w[1].alt_rel_m == pytest.approx(40.0) and w[2].alt_amsl_m == pytest.approx(1445.0)
    assert w[1].gimbal_pitch_deg == -60.0 and w[1].gimbal_yaw_deg == 0.0
    # Yaw is true azimuth: grid azimuth corrected by the meridian convergence.
    conv = float(frame.meridian_convergence_deg(20.0, -20.0))
    assert w[1].yaw_deg == pytest.approx((90.0 + conv) % 360, abs=1e-3)
    # Hold: a 90 deg turn at 45 deg/s (2 s) + 1 s settle.
    assert w[1].loiter_time_s == pytest.approx(3.0, abs=0.05)
    lon, lat = frame.enu2lonlat(20.0, 20.0)
    assert w[2].lat_deg == pytest.approx(float(lat)) and w[2].lon_deg == pytest.approx(float(lon))
    px4 = encode.px4_items(m, m.sorties[0])
    assert encode.photo_item_count(px4) == 3
    assert [it.command for it in px4[:4]] == [
        encode.NAV_TAKEOFF, encode.DO_GIMBAL_MANAGER_CONFIGURE,
        encode.DO_GIMBAL_MANAGER_PITCHYAW, encode.NAV_WAYPOINT]
    ap = encode.ardupilot_items(m, m.sorties[0])
    assert ap[0].frame == encode.FRAME_GLOBAL and ap[1].command == encode.NAV_TAKEOFF
    assert not any(math.isnan(p) for it in ap for p in it.params)
    assert ap[-1].command == encode.NAV_RETURN_TO_LAUNCH


def test_three_axis_gimbal_points_absolutely(flat, frame):
    m = mission(flat, frame, gimbal="three_axis")
    w = m.sorties[0].waypoints
    conv = float(frame.meridian_convergence_deg(20.0, -20.0))
    assert w[1].gimbal_yaw_deg == pytest.approx((90.0 + conv) % 360, abs=1e-3)
    assert len({x.yaw_deg for x in w}) == 1  # the vehicle keeps its heading
    items = encode.px4_items(m, m.sorties[0])
    pitchyaw = [it for it in items if it.command == encode.DO_GIMBAL_MANAGER_PITCHYAW]
    assert all(int(it.x) & encode.GIMBAL_FLAG_YAW_LOCK for it in pitchyaw)


def test_leg_through_a_ridge_is_draped_over_it(ridge, frame):
    """The straight leg would pass 15 m under the ridge top: pass-through waypoints take
    it over, inside the band; ``lift_legs`` still lifts it above both ends instead."""
    views = np.array([[-20.0, 0.0, 1415.0, 90.0, -90.0], [20.0, 0.0, 1415.0, 90.0, -90.0]])
    m = mission(ridge, frame, views)
    (leg,) = m.legs
    assert leg.straight_min_clearance_m < 0.0  # the straight line is under the ridge
    assert leg.waypoints_added >= 1 and leg.min_clearance_m >= 5.0 - 1e-6
    wps = m.sorties[0].waypoints
    i0, i1 = [k for k, w in enumerate(wps) if w.photo >= 0]
    between = wps[i0 + 1:i1]
    assert len(between) == leg.waypoints_added
    assert all(w.photo == -1 and w.loiter_time_s == 0.0 and w.yaw_deg == wps[i0].yaw_deg
               for w in between)
    m = mission(ridge, frame, views, lift_legs=True, rtl_alt_m=40.0)  # RTL clears it too
    wps = m.sorties[0].waypoints
    assert [w.photo for w in wps] == [0, -1, -1, 1]
    assert min(w.alt_amsl_m for w in wps if w.photo < 0) >= 1430.0 + 5.0 - 1e-6
    assert m.min_clearance_found_m >= 5.0 - 1e-6 and m.notes


def test_waypoint_too_high_and_too_low(flat, frame):
    high = VIEWS.copy()
    high[1, 2] = 1400.0 + 130.0
    with pytest.raises(MissionSafetyError, match=r"photo waypoint 1: 130.0 m above the terrain, "
                                                 r"above max_agl_m = 120 m"):
        mission(flat, frame, high)
    low = VIEWS.copy()
    low[0, 2] = 1402.0
    with pytest.raises(MissionSafetyError, match=r"photo waypoint 0: 2.0 m .* min_clearance_m"):
        mission(flat, frame, low)


def test_geofence(flat, frame):
    far = VIEWS.copy()
    far[2, :2] = [70.0, 20.0]
    with pytest.raises(MissionSafetyError, match="photo waypoint 2 lies outside the geofence"):
        mission(flat, frame, far, geofence_buffer_m=10.0)


def test_long_mission_splits_into_sorties(flat, frame):
    rng = np.random.default_rng(0)
    views = np.column_stack([rng.uniform(-35, 35, (40, 2)), np.full(40, 1440.0),
                             rng.uniform(0, 360, 40), np.full(40, -70.0)])
    one = mission(flat, frame, views)
    assert len(one.sorties) == 1
    m = mission(flat, frame, views, battery_minutes=3.0, reserve_fraction=0.2)
    assert len(m.sorties) > 1
    assert sum(s.n_photos for s in m.sorties) == 40
    assert all(s.flight_time_s <= 3.0 * 60 * 0.8 + 1e-6 for s in m.sorties)
    for s in m.sorties:  # every sortie takes off and lands at home
        items = encode.px4_items(m, s)
        assert items[0].command == encode.NAV_TAKEOFF
        assert items[-1].command == encode.NAV_RETURN_TO_LAUNCH
    with pytest.raises(MissionSafetyError, match="more than the battery allows"):
        mission(flat, frame, views, battery_minutes=0.3)


def test_timing_model():
    v = VehicleConfig(cruise_speed_m_s=5.0, climb_rate_m_s=2.0, descent_rate_m_s=1.0)
    assert leg_time_s(np.zeros(3), np.array([50.0, 0, 0]), v) == pytest.approx(10.0)
    assert leg_time_s(np.zeros(3), np.array([0.0, 0, 40]), v) == pytest.approx(20.0)
    assert leg_time_s(np.array([0, 0, 40.0]), np.zeros(3), v) == pytest.approx(40.0)
    assert settle_time_s(350.0, -90.0, 10.0, -90.0, v) == pytest.approx(20 / 45 + 1.0, abs=0.01)


def test_mavsdk_plan_sets_both_gimbal_angles(flat, frame):
    m = mission(flat, frame)
    plan = encode.mavsdk_mission_plan(m, m.sorties[0])
    assert len(plan.mission_items) == 4  # take-off, then the photos
    assert plan.mission_items[0].vehicle_action == 1  # TAKEOFF
    for it, w in zip(plan.mission_items[1:], m.sorties[0].waypoints):
        assert it.gimbal_pitch_deg == w.gimbal_pitch_deg and it.gimbal_yaw_deg == 0.0
        assert not math.isnan(it.yaw_deg) and it.loiter_time_s == w.loiter_time_s
        assert it.relative_altitude_m == pytest.approx(w.alt_rel_m)


def test_export_cli_and_vehicle_errors(tmp_path):
    import subprocess
    import sys
    from tests.helpers import REPO
    from tests.helpers import small_site
    site = small_site(tmp_path, **{"optimizer.population": 6, "optimizer.max_generations": 2,
                                   "optimizer.tsp_time_limit_s": 2,
                                   "vehicle.autopilot": "ardupilot"})
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "flyplan", "plan", str(site), "--out", str(out)],
                       capture_output=True, text=True, cwd=REPO, timeout=600)
    assert r.returncode == 0, r.stderr
    for f in ("mission.plan", "mission_ardupilot.waypoints", "mission.kml", "plan.geojson"):
        assert (out / f).stat().st_size > 100
    report = json.loads((out / "report.json").read_text())
    m = report["plans"]["optimized"]["mission"]
    assert m["refused"] is None and m["sorties"] == 1 and m["min_clearance_m"] >= 5.0
    target = tmp_path / "grid.waypoints"
    r = subprocess.run([sys.executable, "-m", "flyplan", "export", str(out / "plan.json"),
                        "--format", "waypoints", "-o", str(target), "--plan-name", "grid"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert target.read_text().startswith("QGC WPL 110\n0\t1\t0\t16")
    r = subprocess.run([sys.executable, "-m", "flyplan", "export", str(out / "plan.json"),
                        "--format", "waypoints", "-o", str(target), "--plan-name", "nope"],
                       capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 2 and "no plan 'nope'" in r.stderr
    for key, value, needle in [("vehicle.autopilot", "inav", "vehicle.autopilot = 'inav'"),
                               ("vehicle.reserve_fraction", 1.0, "vehicle.reserve_fraction"),
                               ("vehicle.max_agl_m", -1, "vehicle.max_agl_m = -1"),
                               ("vehicle.gimbal", "two_axis", "vehicle.gimbal")]:
        bad = small_site(tmp_path, **{key: value})
        r = subprocess.run([sys.executable, "-m", "flyplan", "score", str(bad)],
                           capture_output=True, text=True, cwd=REPO)
        assert r.returncode == 2 and needle in r.stderr, r.stderr


# --- steep ground: raw-DEM checks, draped transit legs, refusals by severity --------

from mission.build import refusal_reason  # noqa: E402
from planner.terrain import dem_from_array, make_terrain  # noqa: E402


@pytest.fixture(scope="module")
def slope():
    """A 2:1 slope rising east: 160 m of relief over 80 m, more than max_agl_m."""
    x = (np.arange(201) - 100) * 1.0
    return terrain_from_heights(1400.0 + np.tile(2.0 * x, (201, 1)), 1.0, 40.0, margin=40.0)


def test_take_off_and_return_are_draped_over_a_steep_slope(slope, frame):
    home = np.array([-35.0, 0.0, 1330.0])
    views = np.array([[30.0, -5.0, 1500.0, 0.0, -90.0], [35.0, 5.0, 1510.0, 90.0, -90.0]])
    m = build_mission(views, frame, slope, home, 1330.0, VehicleConfig())
    wps = m.sorties[0].waypoints
    assert [w.photo for w in wps if w.photo >= 0] == [0, 1]
    assert wps[0].photo == -1 and wps[-1].photo == -1  # transit out and back
    assert (wps[0].east_m, wps[0].north_m) == (-35.0, 0.0)  # straight up above home first
    assert wps[-1].alt_amsl_m == pytest.approx(1330.0 + 30.0)  # back at rtl_alt_m
    assert 5.0 - 1e-6 <= m.min_clearance_found_m and m.max_agl_found_m <= 120.0 + 1e-6
    assert m.notes
    # The straight mission (no draping) would climb 170 m above home.
    assert views[0, 2] - home[2] > 120.0


def test_refusal_names_every_violation_of_the_most_severe_kind(flat, frame):
    bad = VIEWS.copy()
    bad[0, 2] = 1390.0  # under the ground
    bad[1, 2] = 1403.0  # below min_clearance_m
    bad[2, 2] = 1600.0  # above max_agl_m
    with pytest.raises(MissionSafetyError) as err:
        mission(flat, frame, bad, battery_minutes=0.3)  # and no sortie fits the battery
    kinds = {v.kind for v in err.value.violations}
    assert kinds == {"clearance"}
    text = str(err.value)
    assert "photo waypoint 0: -10.0 m above the terrain, under the ground" in text
    assert "photo waypoint 1: 3.0 m" in text
    assert "max_agl_m" not in text and "battery" not in text
    high = VIEWS.copy()
    high[2, 2] = 1600.0
    assert "photo waypoint 2: 200.0 m above the terrain, above max_agl_m" in refusal_reason(
        high, frame, flat, HOME, 1400.0, VehicleConfig(battery_minutes=0.3))
    assert refusal_reason(VIEWS, frame, flat, HOME, 1400.0, VehicleConfig()) is None


def test_clearance_is_checked_over_the_raw_dem_not_the_planning_grid(frame):
    h = np.full((161, 161), 1400.0)
    h[100, 100] = 1425.0  # a 1 m mast the 4 m planning grid averages away
    dem = dem_from_array(h, -80.5, -80.5, 1.0, "", "mast")
    roi = np.array([[-40.0, -40.0], [40.0, -40.0], [40.0, 40.0], [-40.0, 40.0]])
    t = make_terrain(dem, roi, (0.0, 0.0), 4.0, 40.0)
    assert t.height_at(20.0, 20.0) < 1410.0 and t.raw_height_at(20.0, 20.0) == 1425.0
    views = np.array([[20.0, 20.0, 1428.0, 0.0, -90.0]])
    with pytest.raises(MissionSafetyError, match=r"photo waypoint 0: 3.0 m above the terrain"):
        build_mission(views, frame, t, HOME, 1400.0, VehicleConfig())
