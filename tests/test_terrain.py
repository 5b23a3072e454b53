"""DEM loading, reprojection, cropping, nodata, normals, synthetic terrains."""

import numpy as np
import pytest

from planner.errors import TerrainError
from planner.synthetic import synthetic_heights
from planner.terrain import dem_from_array, load_dem, make_terrain, normals_from_heights
from tests.helpers import shared


def _square(half):
    return np.array([[-half, -half], [half, -half], [half, half], [-half, half]], float)


def test_plane_normals():
    y, x = np.mgrid[0:20, 0:30] * 0.5
    n = normals_from_heights(0.5 * x, 0.5)  # 1:2 slope rising east
    expect = np.array([-0.5, 0.0, 1.0]) / np.sqrt(1.25)
    assert np.allclose(n[5:-5, 5:-5], expect)


def test_crop_resample_and_points():
    h = np.add.outer(np.arange(101) * 0.1, np.zeros(101))  # rises north, 0.1 m per cell
    dem = dem_from_array(h, 1000.0, 2000.0, 0.5, "", "ramp")
    origin = (1025.0, 2025.0)
    t = make_terrain(dem, _square(10.0), origin, 1.0, 5.0)
    # Bilinear resampling of a ramp is exact: z = 0.2 * (north of grid start).
    expect = 0.2 * (t.point_enu_m[:, 1] + origin[1] - 2000.0 - 0.25)
    assert np.allclose(t.point_enu_m[:, 2], expect, atol=1e-9)
    assert np.all(np.abs(t.point_enu_m[:, :2]) <= 10.0 + 1e-9)
    assert t.n_points == 21 * 21
    assert t.height_at(0.0, 0.0) == pytest.approx(0.2 * (25.0 - 0.25))
    j, i = t.point_cell[7]
    assert t.point_index[j, i] == 7


def test_roi_outside_dem_is_an_error():
    dem = dem_from_array(np.zeros((10, 10)), 0.0, 0.0, 1.0, "", "small")
    with pytest.raises(TerrainError, match="outside the DEM"):
        make_terrain(dem, _square(3.0), (500.0, 500.0), 1.0, 1.0)


def test_all_nodata_roi_is_an_error():
    h = np.full((40, 40), np.nan)
    h[:5] = 1.0
    dem = dem_from_array(h, 0.0, 0.0, 1.0, "", "holes")
    with pytest.raises(TerrainError, match="no valid DEM cell"):
        make_terrain(dem, _square(4.0), (20.0, 30.0), 1.0, 2.0)


def test_nodata_cells_make_no_points_but_heights_stay_finite():
    h = np.zeros((40, 40))
    h[18:22, 18:22] = np.nan
    dem = dem_from_array(h, 0.0, 0.0, 1.0, "", "hole")
    t = make_terrain(dem, _square(8.0), (20.0, 20.0), 1.0, 2.0)
    assert t.n_roi_nodata_cells > 0
    assert np.isfinite(t.height_m).all()
    assert t.n_points == 17 * 17 - t.n_roi_nodata_cells


def test_synthetic_is_deterministic_and_has_walls():
    a = synthetic_heights("spillway", (60, 60), 0.25, 3)
    b = synthetic_heights("spillway", (60, 60), 0.25, 3)
    c = synthetic_heights("spillway", (60, 60), 0.25, 4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    step = np.abs(np.diff(a, axis=1)).max()
    assert step > 3.0  # channel walls are vertical: a metres-high jump between cells
    lev = synthetic_heights("levee", (500, 120), 0.5, 1)
    assert lev.shape == (241, 1001) and np.ptp(lev) > 6.0
    with pytest.raises(TerrainError, match="unknown"):
        synthetic_heights("volcano", (10, 10), 1.0, 0)


def test_real_dem_urban_lidar():
    path = shared("dem", "alexandria_va_2m", "dsm.tif")
    dem = load_dem(path)
    assert dem.resolution_m == pytest.approx(2.0)
    assert "26918" in dem.crs_wkt or "UTM zone 18N" in dem.crs_wkt
    t = make_terrain(dem, _square(60.0), (321781.0, 4297759.0), 2.0, 20.0)
    assert t.n_points == 61 * 61
    assert np.ptp(t.point_enu_m[:, 2]) > 10.0  # buildings


def test_real_dem_nan_nodata_counted():
    path = shared("dem", "tuniu_river_0p8m", "dsm.tif")
    dem = load_dem(path)
    assert dem.n_nodata == 217160 - 195844  # PROVENANCE.txt: 195844/217160 valid


def test_ascii_grid_without_crs_needs_crs_key():
    path = shared("dem", "landlab_small", "kootenai_side_channel_1m.asc")
    with pytest.raises(TerrainError, match="no CRS"):
        load_dem(path)
    dem = load_dem(path, crs="EPSG:26911")
    assert dem.height_m.shape == (37, 50)
    t = make_terrain(dem, _square(10.0), (556465.0, 5394950.0), 1.0, 3.0)
    assert 537.0 < t.point_enu_m[:, 2].min() < t.point_enu_m[:, 2].max() < 544.0


def test_bad_crs_and_missing_file(tmp_path):
    path = shared("dem", "landlab_small", "bijou_gully_subset_5m_filled.asc")
    with pytest.raises(TerrainError, match="not a CRS"):
        load_dem(path, crs="EPSG:99999999")
    with pytest.raises(TerrainError, match="not found"):
        load_dem(tmp_path / "missing.tif")
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a tiff")
    with pytest.raises(TerrainError, match="cannot read"):
        load_dem(junk)


def test_geographic_dem_is_reprojected_to_utm(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    lon0, lat0, step = -111.63, 40.27, 1e-5  # ~0.85 m x 1.1 m cells
    h = np.add.outer(np.zeros(200), np.arange(200) * 0.05)  # rises east
    path = tmp_path / "geo.tif"
    with rasterio.open(path, "w", driver="GTiff", height=200, width=200, count=1,
                       dtype="float32", crs="EPSG:4326",
                       transform=from_origin(lon0, lat0, step, step), nodata=-9999) as ds:
        ds.write(h.astype("float32"), 1)
    dem = load_dem(path)
    assert dem.reprojected_from is not None and "UTM zone 12N" in dem.crs_wkt
    assert dem.resolution_m < 1.2
    assert np.nanmax(dem.height_m) == pytest.approx(199 * 0.05, abs=0.1)
