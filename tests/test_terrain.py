"""DEM loading, reprojection, cropping, nodata, normals, synthetic terrains."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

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


# --- nodata-aware resampling and the raw DEM beside the planning grid ----------------

REPO_DATA = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs" / "data"


def _holey_plane():
    """A 1 m DEM of the plane z = 0.1 x + 0.2 y (x, y from its south-west corner) with
    a 7 x 7 hole, a single nodata cell and a nodata column at the east edge."""
    y, x = np.mgrid[0:120, 0:120] + 0.5
    h = 0.1 * x + 0.2 * y
    h[40:47, 60:67] = np.nan
    h[90, 20] = np.nan
    h[:, -1] = np.nan
    return dem_from_array(h, 0.0, 0.0, 1.0, "", "holes"), h


@pytest.mark.parametrize("res", [1.0, 2.0, 3.0, 4.0, 5.0, 8.0])
def test_masked_mean_keeps_holes_local_at_every_resolution(res):
    dem, fine = _holey_plane()
    t = make_terrain(dem, _square(50.0), (60.0, 60.0), res, 8.0)
    ny, nx = t.shape
    gx = t.x0_m + res * np.arange(nx) + 60.0
    gy = t.y0_m + res * np.arange(ny) + 60.0
    X, Y = np.meshgrid(gx, gy)
    # A node further than a cell from every hole is valid and exact (a plane's mean).
    hole_y, hole_x = np.nonzero(np.isnan(fine))
    far = (np.minimum(X, Y) > res) & (np.maximum(X, Y) < 120.0 - res)  # off the DEM's rim
    for hx, hy in zip(hole_x + 0.5, hole_y + 0.5):
        far &= (np.abs(X - hx) > res + 1.0) | (np.abs(Y - hy) > res + 1.0)
    assert far.sum() > 0.5 * far.size
    assert np.allclose(t.height_m[far], 0.1 * X[far] + 0.2 * Y[far], atol=1e-9)
    # Nodata never spreads: the ROI lost at most the cells its holes cover (and a rim).
    assert t.n_roi_nodata_cells <= (7 + 2 * res) ** 2 / res ** 2 + 4
    assert t.n_points + t.n_roi_nodata_cells == (t.point_index >= -1).sum() - (
        ~_in_roi(t)).sum()


def _in_roi(t):
    from planner.geometry import points_in_polygon
    ny, nx = t.shape
    X, Y = np.meshgrid(t.x0_m + t.resolution_m * np.arange(nx),
                       t.y0_m + t.resolution_m * np.arange(ny))
    return points_in_polygon(np.stack([X.ravel(), Y.ravel()], 1), t.roi_enu_m).reshape(ny, nx)


def test_a_coarse_cell_needs_half_its_area_valid():
    h = np.full((40, 40), 10.0)
    h[:, :20] = np.nan  # the west half is nodata
    h[:, 20:] = 30.0
    dem = dem_from_array(h, 0.0, 0.0, 1.0, "", "half")
    t = make_terrain(dem, _square(10.0), (20.0, 20.0), 5.0, 5.0)
    # ROI nodes at x >= 20 (half their cell valid or more) keep the valid height; those
    # west of it are nodata.
    xs = t.x0_m + 20.0 + 5.0 * np.arange(t.shape[1])
    valid = np.isin(np.arange(t.shape[1]), np.unique(t.point_cell[:, 1]))
    in_roi = (xs >= 10.0) & (xs <= 30.0)
    assert np.all(valid[in_roi & (xs >= 20.0)]) and not np.any(valid[xs < 20.0])
    assert np.allclose(t.point_enu_m[:, 2], 30.0)


def test_alexandria_dem_at_4m_with_a_nodata_cell(tmp_path):
    from dataclasses import replace

    import rasterio

    from mission.config import load_site_config
    from mission.site import build_site

    cfg = load_site_config(REPO_DATA.parent / "alexandria_block.yaml")
    with rasterio.open(cfg.terrain.dem) as ds:  # the shipped DSM, cell (0, 0) nodata
        profile, band = ds.profile, ds.read(1)
    band[0, 0] = profile["nodata"]
    dsm = tmp_path / "dsm.tif"
    with rasterio.open(dsm, "w", **profile) as ds:
        ds.write(band, 1)
    assert load_dem(dsm).n_nodata == 1
    cfg = replace(cfg, terrain=replace(cfg.terrain, dem=dsm))
    for res in (2.0, 4.0, 6.0):
        b = build_site(replace(cfg, terrain=replace(cfg.terrain, planning_resolution_m=res)))
        assert b.site.terrain.n_points > 0 and np.isfinite(b.site.terrain.height_m).all()


def test_raw_dem_kept_beside_a_coarse_planning_grid():
    dem = load_dem(REPO_DATA / "mt_st_helens_landslide_pre_runout_10m.tif", crs="EPSG:32149")
    assert dem.n_nodata > 0
    origin = (361015.6 + 600.0, 71443.43 - 700.0)
    for res in (20.0, 30.0):
        t = make_terrain(dem, _square(150.0), origin, res, 60.0)
        assert t.resolution_m == res and t.raw.resolution_m == pytest.approx(10.0)
        # The raw grid holds the DEM's own cell values at their centres.
        a, _, c, _, e, f = dem.transform
        row, col = 70, 60
        x = c + a * (col + 0.5) - origin[0]
        y = f + e * (row + 0.5) - origin[1]
        assert t.raw_height_at(x, y) == pytest.approx(dem.height_m[row, col])
        assert t.clearance_along_m(np.array([x, y, 1000.0]), np.array([x, y, 1000.0]))[0] == \
            pytest.approx(1000.0 - dem.height_m[row, col])


@settings(max_examples=60, deadline=None)
@given(st.floats(-140, 140), st.floats(-140, 140))
def test_ground_max_bounds_the_raw_dem(x, y):
    t = _steep_terrain()
    assert t.ground_max_at(x, y) >= t.raw_height_at(x, y) - 1e-9


_STEEP = {}


def _steep_terrain():
    if "t" not in _STEEP:
        dem = load_dem(REPO_DATA / "mt_st_helens_landslide_pre_runout_10m.tif",
                       crs="EPSG:32149")
        _STEEP["t"] = make_terrain(dem, _square(150.0), (361015.6 + 600.0, 71443.43 - 700.0),
                                   20.0, 60.0)
    return _STEEP["t"]
