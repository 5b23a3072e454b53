import math

import numpy as np
import pytest

from planner import baselines
from planner.camera import preset
from tests.helpers import make_site, terrain_from_heights


@pytest.fixture(scope="module")
def site():
    t = terrain_from_heights(np.zeros((241, 241)), 0.5, 30.0, margin=20.0)
    return make_site(t, preset("canon_a4000"))


def test_grid_altitude_spacing_and_serpentine(site):
    g = baselines.grid(site)
    h = site.grid_agl_m
    assert np.allclose(g[:, 2], h) and np.allclose(g[:, 4], -90.0)
    fp_w, fp_h = site.camera.footprint_m(h)
    # Lines along the ROI's long axis (a square: the first hull edge, east-west here).
    lines = np.unique(np.round(g[:, 1], 6))
    assert np.all(np.diff(lines) <= 0.4 * fp_w + 1e-9)
    assert lines.min() == pytest.approx(-30) and lines.max() == pytest.approx(30)
    first = g[g[:, 1] == lines[0]]
    assert np.all(np.diff(np.sort(first[:, 0])) <= 0.25 * fp_h + 1e-9)
    # Serpentine: consecutive lines fly opposite headings, heading along travel.
    headings = [g[np.isclose(g[:, 1], y), 3][0] for y in lines]
    assert all(abs(((a - b) % 360) - 180) < 1e-9 for a, b in zip(headings, headings[1:]))
    step = g[1, :2] - g[0, :2]
    assert math.degrees(math.atan2(step[0], step[1])) % 360 == pytest.approx(g[0, 3])


def test_grid_covers_roi_and_is_reconstructable_on_flat_ground(site):
    s = site.scorer().score(baselines.grid(site))
    assert s.coverage == 1.0 and s.functional_coverage > 0.9


def test_grid_azimuth_override(site):
    from dataclasses import replace
    s2 = replace(site, survey=replace(site.survey, grid_azimuth_deg=0.0))
    g = baselines.grid(s2)
    assert set(np.round(g[:, 3], 6)) == {0.0, 180.0}


def test_noisy_grid_is_seeded_and_bounded(site):
    g = baselines.grid(site)
    a, b = baselines.noisy_grid(site, 3), baselines.noisy_grid(site, 3)
    assert np.array_equal(a, b) and not np.array_equal(a, baselines.noisy_grid(site, 4))
    assert np.all(np.abs(a[:, :3] - g[:, :3]) <= 5.0 + 1e-9)
    # Elevation noise folds over nadir: tilt from nadir <= 5 degrees, never below -90.
    assert np.all(a[:, 4] >= -90.0) and np.all(a[:, 4] <= -85.0 + 1e-9)


def test_arc_plan_same_count_with_tilted_arcs(site):
    g, a = baselines.grid(site), baselines.arc(site)
    assert len(a) == len(g)
    tilted = a[a[:, 4] > -89.0]
    assert len(tilted) >= 4 and np.allclose(tilted[:, 4], -70.0)
    # Tilted cameras look towards the ROI centroid.
    to_centre = np.degrees(np.arctan2(-tilted[:, 0], -tilted[:, 1])) % 360
    assert np.allclose((to_centre - tilted[:, 3] + 180) % 360 - 180, 0.0, atol=1e-6)
    assert site.scorer().score(a).coverage > 0.95


def _line_headings_follow_travel(views, tol_deg=1e-6):
    """Within a run of equal headings, every step goes the way the camera faces."""
    ok = 0
    for a, b in zip(views, views[1:]):
        if abs(a[3] - b[3]) < 1e-9 and np.hypot(*(b[:2] - a[:2])) > 1e-6:
            step = math.degrees(math.atan2(b[0] - a[0], b[1] - a[1])) % 360
            assert abs((step - a[3] + 180) % 360 - 180) < tol_deg
            ok += 1
    return ok


def test_double_grid_is_two_perpendicular_tilted_passes_at_the_grids_count(site):
    g, d = baselines.grid(site), baselines.double_grid(site)
    assert len(d) == len(g)
    assert np.allclose(d[:, 4], -90.0 + baselines.DOUBLE_GRID_TILT_DEG)
    az = baselines.line_azimuth_deg(site)
    dirs = set(np.round(d[:, 3] % 180.0, 6))
    assert dirs == {round(az % 180.0, 6), round((az + 90.0) % 180.0, 6)}
    # The camera looks along track: forward on each line, so alternate lines look
    # opposite ways.
    assert _line_headings_follow_travel(d) > len(d) / 2
    assert len(set(np.round(d[:, 3], 6))) == 4
    assert site.scorer().score(d).coverage > 0.95
    # Other budgets are met exactly; the natural count is the two passes at the overlaps.
    for n in (7, len(g) + 11):
        assert len(baselines.double_grid(site, n_images=n)) == n
    nat = baselines.double_grid(site, natural=True)
    assert len(nat) > 1.5 * len(g) and baselines.natural_count(site, "double_grid") == len(nat)


def test_five_way_cycles_five_directions_over_the_grids_stations(site):
    g, f = baselines.grid(site), baselines.five_way(site)
    assert len(f) == len(g)
    assert np.allclose(f[:, :3], g[:, :3])  # at the grid's count, the grid's stations
    nadir = np.isclose(f[:, 4], -90.0)
    assert np.allclose(f[~nadir, 4], baselines.FIVE_WAY_ELEVATION_DEG)
    assert abs(nadir.sum() - len(f) / 5) <= 1
    # The obliques look forward, right, back and left of the line, in turn.
    turns = (f[~nadir, 3] - g[~nadir, 3]) % 360.0
    assert set(np.round(turns, 6)) == {0.0, 90.0, 180.0, 270.0}
    nat = baselines.five_way(site, natural=True)
    assert len(nat) == 5 * len(g) and np.allclose(nat[::5, :3], g[:, :3])
    for k in range(5):  # all five at every station
        assert np.allclose(nat[k::5, :3], g[:, :3])
    assert site.scorer().score(nat).functional_coverage >= site.scorer().score(f).functional_coverage
    assert len(baselines.five_way(site, n_images=13)) == 13


def test_unknown_baseline_is_refused(site):
    with pytest.raises(PlanError, match="crosshatch"):
        baselines.baseline(site, "crosshatch")


# --- terrain following ---------------------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from planner.errors import PlanError  # noqa: E402
from planner.site import Survey  # noqa: E402


_SLOPE = {}


def _slope_site(**kw):
    """A 3:4 slope rising east (60 m over the ROI) with a 15 m cliff on it, 1 m cells
    planned at 2 m: relief far above the grid height."""
    from planner.terrain import dem_from_array, make_terrain

    if "t" not in _SLOPE:
        x = (np.arange(161) - 80) * 1.0
        h = np.tile(0.75 * x + 15.0 * (x > 10), (161, 1))
        roi = np.array([[-40.0, -40.0], [40.0, -40.0], [40.0, 40.0], [-40.0, 40.0]])
        _SLOPE["t"] = make_terrain(dem_from_array(h, -80.5, -80.5, 1.0, "", "slope"), roi,
                                   (0.0, 0.0), 2.0, 30.0)
    return make_site(_SLOPE["t"], preset("dji_phantom4_pro"), gsd_m=0.005, agl_m=(12.0, 40.0),
                     min_clearance_m=5.0, max_agl_m=60.0, **kw)


def test_steep_site_follows_the_terrain_and_flat_sites_stay_constant(site):
    steep = _slope_site()
    assert steep.altitude_mode == "terrain" and site.altitude_mode == "constant"
    assert _slope_site(altitude_mode="constant").altitude_mode == "constant"
    with pytest.raises(PlanError, match="altitude_mode"):
        Survey(0.01, 0.02, altitude_mode="sideways")


def test_baselines_are_draped_over_the_raw_dem():
    s = _slope_site()
    t = s.terrain
    g = baselines.grid(s)
    agl = g[:, 2] - t.raw_height_at(g[:, 0], g[:, 1])
    assert np.allclose(agl, s.grid_agl_m)  # the grid height above the ground under it
    assert np.ptp(g[:, 2]) > 50.0
    for views in (baselines.noisy_grid(s, 3), baselines.arc(s), baselines.double_grid(s),
                  baselines.five_way(s), baselines.five_way(s, natural=True)):
        agl = views[:, 2] - t.raw_height_at(views[:, 0], views[:, 1])
        assert agl.min() >= 12.0 - 1e-9 and agl.max() <= 40.0 + 1e-9
        assert np.all(views[:, 2] >= t.ground_max_at(views[:, 0], views[:, 1]) + 5.0 - 1e-9)


_SITES = {}
VIEW = st.tuples(st.floats(-300, 300), st.floats(-300, 300), st.floats(-500, 500),
                 st.floats(-720, 720), st.floats(-120, 60))


@settings(max_examples=80, deadline=None)
@given(st.lists(VIEW, min_size=1, max_size=20), st.sampled_from(["terrain", "constant"]))
def test_clip_views_keeps_every_photo_in_the_band_over_the_raw_dem(rows, mode):
    s = _SITES.setdefault(mode, _slope_site(altitude_mode=mode))
    t = s.terrain
    out = s.clip_views(np.array(rows, float))
    b = s.bounds()
    assert np.all((out[:, 0] >= b[0, 0]) & (out[:, 0] <= b[0, 1]))
    assert np.all((out[:, 3] >= 0) & (out[:, 3] < 360))
    assert np.all((out[:, 4] >= -90) & (out[:, 4] <= -30))
    ground = t.raw_height_at(out[:, 0], out[:, 1])
    # Never closer than min_clearance_m to the highest raw cell around the camera ...
    assert np.all(out[:, 2] - t.ground_max_at(out[:, 0], out[:, 1]) >= 5.0 - 1e-9)
    # ... nor above max_agl_m over the ground, unless a cliff leaves no room.
    cliff = t.ground_max_at(out[:, 0], out[:, 1]) + 5.0 > ground + 60.0
    assert np.all((out[:, 2] - ground <= 60.0 + 1e-9) | cliff)
    if mode == "terrain":
        agl = out[:, 2] - ground
        assert np.all((agl >= 12.0 - 1e-9) & ((agl <= 40.0 + 1e-9) | cliff))
    again = s.clip_views(out)
    assert np.allclose(again, out)  # clipping is idempotent


def test_random_views_fill_the_band():
    s = _slope_site()
    v = s.random_views(500, np.random.default_rng(0))
    assert np.allclose(s.clip_views(v), v)
    agl = v[:, 2] - s.terrain.raw_height_at(v[:, 0], v[:, 1])
    assert agl.min() < 15.0 and agl.max() > 37.0


@settings(max_examples=40, deadline=None)
@given(st.lists(VIEW, min_size=1, max_size=10), st.sampled_from(["terrain", "constant"]))
def test_relative_heights_round_trip_and_measure_from_the_ground(rows, mode):
    s = _SITES.setdefault(mode, _slope_site(altitude_mode=mode))
    v = s.clip_views(np.array(rows, float))
    rel = s.to_relative(v)
    assert np.allclose(s.from_relative(rel), v)
    if mode == "terrain":
        assert np.allclose(rel[:, 2], v[:, 2] - s.terrain.raw_height_at(v[:, 0], v[:, 1]))
    else:
        assert np.allclose(rel[:, 2], v[:, 2] - s.ground_ref_m)
