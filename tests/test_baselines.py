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
