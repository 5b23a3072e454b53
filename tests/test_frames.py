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


def test_local_offsets_round_trip_and_agree_with_utm():
    from mission.frames import local_offset_to_lonlat_deg, lonlat_to_local_offset_m
    lat0, lon0 = 47.397742, 8.545594
    e, n = lonlat_to_local_offset_m(lon0, lat0, lon0 - 0.013, lat0 + 0.009)
    lon, lat = local_offset_to_lonlat_deg(lon0, lat0, e, n)
    assert abs(lat - (lat0 + 0.009)) < 1e-9 and abs(lon - (lon0 - 0.013)) < 1e-9
    # distances from the reference agree with a projected frame to centimetres
    f = LocalFrame(utm_crs_wkt(lon0, lat0), 0.0, 0.0)
    e0, n0 = f.lonlat2enu(lon0, lat0)
    e1, n1 = f.lonlat2enu(lon0 - 0.013, lat0 + 0.009)
    assert abs(np.hypot(e1 - e0, n1 - n0) - np.hypot(e, n)) < 0.002 * np.hypot(e, n) + 0.05


def test_gps_epoch_and_leap_seconds():
    from mission.frames import GPS_UTC_LEAP_S, gps_to_unix_s
    assert gps_to_unix_s(0, 0.0) == 315964800 - GPS_UTC_LEAP_S  # 1980-01-06 in Unix time
    assert gps_to_unix_s(1, 1500.0) - gps_to_unix_s(0, 0.0) == 7 * 86400 + 1.5
