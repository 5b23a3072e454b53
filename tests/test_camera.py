import math

import numpy as np
import pytest
from hypothesis import given, strategies as st

from planner.camera import PRESETS, Camera, camera_axes, preset
from planner.errors import CameraError


def test_canon_case1_altitude_matches_paper(canon):
    # Paper Case 1: Canon A4000, 1 cm GSD -> "40 m grid"; exactly 37.34 m.
    assert canon.distance_for_gsd_m(0.01) == pytest.approx(0.01 * 5.0 * 4608 / 6.17)
    assert 36 < canon.distance_for_gsd_m(0.01) < 40


def test_nikon_case2_altitude_matches_paper():
    assert preset("nikon_d7100").distance_for_gsd_m(0.01) == pytest.approx(89.36, abs=0.01)


@given(st.floats(0.001, 0.2))
def test_gsd_distance_round_trip(gsd):
    cam = preset("dji_phantom4_pro")
    assert cam.gsd_m(cam.distance_for_gsd_m(gsd)) == pytest.approx(gsd)


def test_footprint_and_fov(canon):
    w, h = canon.footprint_m(10.0)
    assert w == pytest.approx(10 * 6.17 / 5)
    assert h / w == pytest.approx(3456 / 4608)
    assert math.tan(canon.half_fov_width_rad) * 2 * 10 == pytest.approx(w)


@pytest.mark.parametrize("field,value", [("sensor_width_mm", -1.0), ("focal_length_mm", 0.0),
                                         ("image_width_px", 0), ("image_height_px", 2.5)])
def test_bad_camera_rejected(field, value):
    kw = dict(sensor_width_mm=6.0, focal_length_mm=5.0, image_width_px=100, image_height_px=80)
    kw[field] = value
    with pytest.raises(CameraError, match=field):
        Camera(**kw)


def test_unknown_preset_lists_known():
    with pytest.raises(CameraError, match="canon_a4000"):
        preset("nope")


def test_presets_valid():
    for cam in PRESETS.values():
        assert cam.sensor_height_mm > 0 and cam.focal_length_px > 0


@given(st.floats(0, 360), st.floats(-90, 90))
def test_camera_axes_orthonormal(az, el):
    f, r, u = camera_axes(np.radians(az), np.radians(el))
    m = np.stack([f, r, u])
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-9)
    assert abs(r[2]) < 1e-12  # no roll: image x stays horizontal


def test_nadir_north_axes():
    f, r, u = camera_axes(np.radians(0.0), np.radians(-90.0))
    assert np.allclose(f, [0, 0, -1], atol=1e-12)
    assert np.allclose(r, [1, 0, 0], atol=1e-12)
    assert np.allclose(u, [0, 1, 0], atol=1e-12)
    f, _, _ = camera_axes(np.radians(90.0), np.radians(0.0))
    assert np.allclose(f, [1, 0, 0], atol=1e-12)  # azimuth 90 looks east
