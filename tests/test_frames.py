import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mission.frames import LocalFrame, alt_amsl_m, alt_rel_m, utm_crs_wkt


@pytest.fixture(scope="module")
def frame():
    f0 = LocalFrame(utm_crs_wkt(-109.53, 40.52), 0.0, 0.0)
    e, n = f0.lonlat2enu(-109.53, 40.52)
    return LocalFrame(f0.crs_wkt, float(e), float(n))


@settings(max_examples=50, deadline=None)
@given(st.floats(-2000, 2000), st.floats(-2000, 2000))
def test_enu_lonlat_round_trip(frame, e, n):
    lon, lat = frame.enu2lonlat(e, n)
    e2, n2 = frame.lonlat2enu(lon, lat)
    assert e2 == pytest.approx(e, abs=1e-6) and n2 == pytest.approx(n, abs=1e-6)


def test_origin_is_the_site_centre(frame):
    lon, lat = frame.origin_lonlat_deg
    assert lon == pytest.approx(-109.53) and lat == pytest.approx(40.52)
    e, n = frame.lonlat2enu(-109.53, 40.52 + 1e-3)  # 1/1000 degree north ~ 111 m
    assert n == pytest.approx(111.0, abs=0.5)


def test_true_north_after_grid_convergence(frame):
    e, n = frame.lonlat2enu(-109.53, 40.5201)
    grid_az = np.degrees(np.arctan2(e, n)) % 360.0
    assert abs(((frame.grid2true_azimuth_deg(grid_az) + 180) % 360) - 180) < 1e-3
    assert frame.true2grid_azimuth_deg(frame.grid2true_azimuth_deg(123.4)) == \
        pytest.approx(123.4)


def test_altitude_datums():
    assert alt_rel_m(1500.0, 1460.0) == pytest.approx(40.0)
    assert alt_amsl_m(alt_rel_m(1512.3, 1460.0), 1460.0) == pytest.approx(1512.3)
