"""Planning terrain: DEM loading (the planner's only I/O), cropping, resampling, normals.

A :class:`DemGrid` is a raster in a projected CRS with metre units. A :class:`Terrain`
is the planning model: a regular height grid in the local frame (x east, y north,
metres from the site origin, z in the DEM's vertical datum), the terrain points inside
the region of interest (ROI) with their normals, and line-of-sight queries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from planner.errors import TerrainError
from planner.geometry import points_in_polygon


@dataclass(frozen=True, eq=False)
class DemGrid:
    """A DEM raster in a projected, metre-unit CRS.

    ``height_m``: (rows, cols) float64 in raster order (row 0 = north), NaN = nodata.
    ``transform``: GDAL-style affine (a, b, c, d, e, f): x = a*col + b*row + c,
    y = d*col + e*row + f at pixel corners. ``crs_wkt``: the (possibly reprojected) CRS.
    """

    height_m: np.ndarray
    transform: tuple[float, float, float, float, float, float]
    crs_wkt: str
    n_nodata: int
    source: str
    reprojected_from: str | None = None

    @property
    def resolution_m(self) -> float:
        a, b, _, d, e, _ = self.transform
        return math.sqrt(abs(a * e - b * d))

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the raster's corners in its CRS."""
        rows, cols = self.height_m.shape
        a, b, c, d, e, f = self.transform
        xs = [c, a * cols + c, b * rows + c, a * cols + b * rows + c]
        ys = [f, d * cols + f, e * rows + f, d * cols + e * rows + f]
        return min(xs), min(ys), max(xs), max(ys)


def _utm_epsg(lon_deg: float, lat_deg: float) -> int:
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


def load_dem(path: str | Path, crs: str | None = None) -> DemGrid:
    """Read a GeoTIFF or ESRI ASCII grid with rasterio.

    ``crs`` (e.g. ``"EPSG:32612"``) is used only where the file has none. A geographic
    (or non-metre) CRS is reprojected to the UTM zone of the DEM's centre, bilinearly.
    Nodata cells become NaN and are counted.
    """
    import rasterio
    from rasterio.crs import CRS
    from rasterio.errors import RasterioIOError

    path = Path(path)
    if not path.is_file():
        raise TerrainError(f"{path}: DEM file not found")
    try:
        with rasterio.open(path) as ds:
            band = ds.read(1, masked=True).astype(np.float64)
            file_crs = ds.crs
            transform = ds.transform
    except RasterioIOError as exc:
        raise TerrainError(f"{path}: cannot read as a DEM ({exc})") from None
    height = band.filled(np.nan)
    height[~np.isfinite(height)] = np.nan
    if file_crs is None:
        if crs is None:
            raise TerrainError(
                f"{path}: the DEM has no CRS; set terrain.crs (e.g. 'EPSG:32612') in the site file")
        try:
            file_crs = CRS.from_user_input(crs)
        except Exception as exc:  # rasterio raises CRSError; report what was given
            raise TerrainError(f"terrain.crs = {crs!r}: not a CRS ({exc})") from None
    n_nodata = int(np.isnan(height).sum())
    if n_nodata == height.size:
        raise TerrainError(f"{path}: every cell is nodata")
    dem = DemGrid(height, tuple(transform)[:6], file_crs.to_wkt(), n_nodata, str(path))
    units = (file_crs.linear_units or "").lower()
    if file_crs.is_geographic or units not in ("metre", "meter", "m"):
        dem = _reproject_to_utm(dem)
    return dem


def _reproject_to_utm(dem: DemGrid) -> DemGrid:
    """Reproject a geographic (or non-metre) DEM to its centre's UTM zone."""
    from rasterio.crs import CRS
    from rasterio.transform import Affine
    from rasterio.warp import Resampling, calculate_default_transform, reproject, transform

    src_crs = CRS.from_wkt(dem.crs_wkt)
    xmin, ymin, xmax, ymax = dem.bounds()
    lon, lat = transform(src_crs, "EPSG:4326", [(xmin + xmax) / 2], [(ymin + ymax) / 2])
    dst_crs = CRS.from_epsg(_utm_epsg(lon[0], lat[0]))
    rows, cols = dem.height_m.shape
    dst_transform, w, h = calculate_default_transform(
        src_crs, dst_crs, cols, rows, left=xmin, bottom=ymin, right=xmax, top=ymax)
    out = np.full((h, w), np.nan)
    reproject(dem.height_m, out, src_transform=Affine(*dem.transform), src_crs=src_crs,
              dst_transform=dst_transform, dst_crs=dst_crs, src_nodata=np.nan,
              dst_nodata=np.nan, resampling=Resampling.bilinear)
    return DemGrid(out, tuple(dst_transform)[:6], dst_crs.to_wkt(), int(np.isnan(out).sum()),
                   dem.source, reprojected_from=src_crs.to_string())


def dem_from_array(height_m: np.ndarray, x_min_m: float, y_min_m: float, resolution_m: float,
                   crs_wkt: str, source: str) -> DemGrid:
    """Wrap a south-to-north height grid (rows = y increasing) as a :class:`DemGrid`."""
    rows = height_m.shape[0]
    raster = np.ascontiguousarray(height_m[::-1], dtype=np.float64)
    transform = (resolution_m, 0.0, x_min_m, 0.0, -resolution_m, y_min_m + rows * resolution_m)
    return DemGrid(raster, transform, crs_wkt, int(np.isnan(raster).sum()), source)


@dataclass(frozen=True, eq=False)
class HeightGrid:
    """A height grid in the local frame: ``height_m`` (ny, nx), rows south to north, cell
    (j, i) centred at (``x0_m + i*resolution_m``, ``y0_m + j*resolution_m``), no NaN."""

    height_m: np.ndarray
    x0_m: float
    y0_m: float
    resolution_m: float

    def height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Bilinear height at ENU positions (any shape); clamped at the edges."""
        return _bilinear(self.height_m, self.x0_m, self.y0_m, self.resolution_m,
                         np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))

    def max_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """The highest of the four cells around ENU positions (any shape)."""
        g = self.height_m
        ny, nx = g.shape
        fx = np.clip((np.asarray(x_m, float) - self.x0_m) / self.resolution_m, 0.0, nx - 1.0)
        fy = np.clip((np.asarray(y_m, float) - self.y0_m) / self.resolution_m, 0.0, ny - 1.0)
        i0, j0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
        return np.maximum(np.maximum(g[j0, i0], g[j0, i1]), np.maximum(g[j1, i0], g[j1, i1]))


@dataclass(frozen=True, eq=False)
class Terrain:
    """The planning terrain in the local frame.

    Grid: ``height_m`` (ny, nx) with cell (j, i) centred at
    (``x0_m + i*resolution_m``, ``y0_m + j*resolution_m``): rows run south to north.
    Nodata is filled with the nearest valid height so that line-of-sight queries work,
    but no terrain point is made there. Points: ``point_enu_m`` (T, 3) and unit
    ``normal_enu`` (T, 3) for the cells inside the ROI; ``point_cell`` (T, 2) holds
    their (j, i); ``point_index`` (ny, nx) int32 maps a cell to its point or -1.

    Safety uses the real ground, not the smoothed planning grid: ``raw`` holds the DEM's
    own cells under the planning grid (default: the planning grid itself, for a terrain
    built from heights alone).
    """

    height_m: np.ndarray
    x0_m: float
    y0_m: float
    resolution_m: float
    roi_enu_m: np.ndarray
    point_enu_m: np.ndarray
    normal_enu: np.ndarray
    point_cell: np.ndarray
    point_index: np.ndarray
    normal_grid: np.ndarray
    n_nodata_cells: int
    n_roi_nodata_cells: int
    info: dict = field(default_factory=dict)
    raw: HeightGrid | None = None

    @property
    def n_points(self) -> int:
        return len(self.point_enu_m)

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_m.shape

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the cell centres."""
        ny, nx = self.height_m.shape
        r = self.resolution_m
        return self.x0_m, self.y0_m, self.x0_m + (nx - 1) * r, self.y0_m + (ny - 1) * r

    @cached_property
    def z_range_m(self) -> tuple[float, float]:
        """(lowest, highest) height of the grid, scanned once (every scoring call needs it)."""
        return float(self.height_m.min()), float(self.height_m.max())

    def height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """Bilinear terrain height at ENU positions (any shape); clamped at the edges."""
        return _bilinear(self.height_m, self.x0_m, self.y0_m, self.resolution_m,
                         np.asarray(x_m, dtype=float), np.asarray(y_m, dtype=float))

    @property
    def raw_resolution_m(self) -> float:
        return self.resolution_m if self.raw is None else self.raw.resolution_m

    def raw_height_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """The raw DEM's height (bilinear between its own cells) at ENU positions."""
        if self.raw is None:
            return self.height_at(x_m, y_m)
        return self.raw.height_at(x_m, y_m)

    @property
    def raw_grid(self) -> HeightGrid:
        """The raw DEM's cells (the planning grid where the terrain has no other)."""
        return self.raw or HeightGrid(self.height_m, self.x0_m, self.y0_m, self.resolution_m)

    def ground_max_at(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """The highest of the four raw DEM cells around ENU positions: an upper bound of
        the raw ground there, whichever way the DEM is interpolated."""
        return self.raw_grid.max_at(x_m, y_m)

    def clearance_along_m(self, start_enu_m: np.ndarray, end_enu_m: np.ndarray,
                          step_m: float | None = None) -> np.ndarray:
        """Height above the raw DEM of samples along the straight segment start -> end.

        Sampled every ``step_m`` (default: half the raw DEM's resolution, so that every
        raw cell the leg crosses is sampled), both ends included. Returns (k,) clearances
        in metres; a negative value means the segment is below the ground there.
        """
        start, end = np.asarray(start_enu_m, float), np.asarray(end_enu_m, float)
        step = step_m or 0.5 * self.raw_resolution_m
        n = max(2, int(math.ceil(np.linalg.norm(end[:2] - start[:2]) / step)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts = start + t * (end - start)
        return pts[:, 2] - self.raw_height_at(pts[:, 0], pts[:, 1])

    def line_of_sight(self, a_enu_m: np.ndarray, b_enu_m: np.ndarray, tolerance_m: float = 0.0
                      ) -> bool:
        """True when the segment a -> b stays above the terrain (ends excluded).

        A slow, exact-as-the-grid reference for the scoring kernel's occlusion test.
        """
        a, b = np.asarray(a_enu_m, float), np.asarray(b_enu_m, float)
        step = self.resolution_m / 4.0
        n = max(3, int(math.ceil(np.linalg.norm(b[:2] - a[:2]) / step)) + 1)
        t = np.linspace(0.0, 1.0, n)[1:-1, None]
        # Skip the half cell next to each end: the surface itself is there.
        length = max(np.linalg.norm(b - a), 1e-9)
        margin = self.resolution_m / length
        t = t[(t[:, 0] > margin) & (t[:, 0] < 1.0 - margin)]
        pts = a + t * (b - a)
        return bool(np.all(pts[:, 2] - self.height_at(pts[:, 0], pts[:, 1]) >= -tolerance_m))


def _bilinear(grid: np.ndarray, x0: float, y0: float, res: float, x: np.ndarray,
              y: np.ndarray) -> np.ndarray:
    ny, nx = grid.shape
    fx = np.clip((x - x0) / res, 0.0, nx - 1.0)
    fy = np.clip((y - y0) / res, 0.0, ny - 1.0)
    i0 = np.minimum(np.floor(fx).astype(np.int64), max(nx - 2, 0))
    j0 = np.minimum(np.floor(fy).astype(np.int64), max(ny - 2, 0))
    i1, j1 = np.minimum(i0 + 1, nx - 1), np.minimum(j0 + 1, ny - 1)
    wx, wy = fx - i0, fy - j0
    return ((grid[j0, i0] * (1 - wx) + grid[j0, i1] * wx) * (1 - wy)
            + (grid[j1, i0] * (1 - wx) + grid[j1, i1] * wx) * wy)


MIN_VALID_FRACTION = 0.5  # a coarse cell is valid where at least half its area is


def _cell_centre_grid(dem: DemGrid, xmin: float, ymin: float, xmax: float, ymax: float,
                      origin_xy_m: tuple[float, float]) -> HeightGrid:
    """The raw DEM cells whose centres cover [xmin, xmax] x [ymin, ymax] (local frame, grown
    by two cells), unresampled, rows south to north; nodata filled with the nearest valid
    height. A rotated raster is sampled bilinearly at its own resolution instead."""
    from scipy import ndimage

    ox, oy = origin_xy_m
    a, b, c, d, e, f = dem.transform
    res = dem.resolution_m
    rows, cols = dem.height_m.shape
    if b == 0.0 and d == 0.0 and a > 0 and e < 0:
        c0 = max(0, int(math.floor((xmin + ox - c) / a - 0.5)) - 2)
        c1 = min(cols - 1, int(math.ceil((xmax + ox - c) / a - 0.5)) + 2)
        r0 = max(0, int(math.floor((ymax + oy - f) / e - 0.5)) - 2)
        r1 = min(rows - 1, int(math.ceil((ymin + oy - f) / e - 0.5)) + 2)
        block = dem.height_m[r0:r1 + 1, c0:c1 + 1][::-1]
        x0 = c + a * (c0 + 0.5) - ox
        y0 = f + e * (r1 + 0.5) - oy
    else:
        nx = int(math.ceil((xmax - xmin) / res)) + 5
        ny = int(math.ceil((ymax - ymin) / res)) + 5
        x0, y0 = xmin - 2 * res, ymin - 2 * res
        gx, gy = np.meshgrid(x0 + ox + res * np.arange(nx), y0 + oy + res * np.arange(ny))
        block = _sample(dem, gx, gy, order=1)
    block = np.array(block, dtype=np.float64)
    hole = ~np.isfinite(block)
    if hole.all():
        raise TerrainError(f"the ROI holds no valid DEM cell in {dem.source}")
    if hole.any():
        idx = ndimage.distance_transform_edt(hole, return_distances=False, return_indices=True)
        block = block[idx[0], idx[1]]
    return HeightGrid(np.ascontiguousarray(block), float(x0), float(y0), float(res))


def _sample(dem: DemGrid, gx: np.ndarray, gy: np.ndarray, order: int,
            source: np.ndarray | None = None) -> np.ndarray:
    """``source`` (default the DEM's heights, raster order) at CRS positions gx, gy."""
    from scipy import ndimage

    a, b, c, d, e, f = dem.transform
    det = a * e - b * d
    col = (e * (gx - c) - b * (gy - f)) / det - 0.5
    row = (-d * (gx - c) + a * (gy - f)) / det - 0.5
    src = dem.height_m if source is None else source
    return ndimage.map_coordinates(src, [row, col], order=order, mode="nearest")


def masked_mean_resample(dem: DemGrid, gx: np.ndarray, gy: np.ndarray,
                         resolution_m: float) -> np.ndarray:
    """Heights at CRS positions gx, gy from cells ``resolution_m`` wide, nodata-aware.

    A masked mean: the DEM's valid heights and its validity mask are box-averaged over
    the coarse cell (when it spans more than 1.5 DEM cells, so that a coarse grid does
    not alias) and interpolated bilinearly, each on its own; the height is their ratio
    where at least ``MIN_VALID_FRACTION`` of the cell is valid, NaN elsewhere. Nodata
    never spreads beyond the cells it covers.
    """
    from scipy import ndimage

    valid = np.isfinite(dem.height_m)
    heights = np.where(valid, dem.height_m, 0.0)
    weight = valid.astype(np.float64)
    factor = resolution_m / dem.resolution_m
    if factor > 1.5:
        size = int(round(factor)) | 1  # odd, so that the average stays centred
        heights = ndimage.uniform_filter(heights, size=size, mode="nearest")
        weight = ndimage.uniform_filter(weight, size=size, mode="nearest")
    total = _sample(dem, gx, gy, 1, heights)
    frac = _sample(dem, gx, gy, 1, weight)
    ok = frac >= MIN_VALID_FRACTION - 1e-9
    out = np.full(gx.shape, np.nan)
    out[ok] = total[ok] / frac[ok]
    return out


def make_terrain(dem: DemGrid, roi_enu_m: np.ndarray, origin_xy_m: tuple[float, float],
                 resolution_m: float, margin_m: float) -> Terrain:
    """Crop ``dem`` to the ROI plus ``margin_m``, resample to ``resolution_m``, make points.

    ``roi_enu_m``: (k, 2) ROI polygon in the local frame, whose origin sits at
    ``origin_xy_m`` in the DEM's CRS. The ROI must overlap the DEM; cells of the ROI
    that are nodata carry no terrain point (counted in ``n_roi_nodata_cells``).
    Resampling is a masked mean (:func:`masked_mean_resample`). The raw DEM under the
    planning grid is kept beside it (``raw``), for clearance over the real ground.
    """
    from scipy import ndimage

    if not resolution_m > 0:
        raise TerrainError(f"planning_resolution_m = {resolution_m!r}: must be > 0")
    roi = np.asarray(roi_enu_m, dtype=float)
    ox, oy = origin_xy_m
    bxmin, bymin, bxmax, bymax = dem.bounds()
    rxmin, rymin = roi.min(axis=0) + (ox, oy)
    rxmax, rymax = roi.max(axis=0) + (ox, oy)
    if rxmax <= bxmin or rxmin >= bxmax or rymax <= bymin or rymin >= bymax:
        raise TerrainError(
            f"the ROI (x {rxmin:.1f}..{rxmax:.1f}, y {rymin:.1f}..{rymax:.1f} in the DEM CRS) "
            f"lies outside the DEM {dem.source} (x {bxmin:.1f}..{bxmax:.1f}, "
            f"y {bymin:.1f}..{bymax:.1f})")
    # Grid of cell centres over ROI + margin, clipped to the DEM, in local coordinates.
    xmin = max(rxmin - margin_m, bxmin) - ox
    xmax = min(rxmax + margin_m, bxmax) - ox
    ymin = max(rymin - margin_m, bymin) - oy
    ymax = min(rymax + margin_m, bymax) - oy
    x0 = math.ceil(xmin / resolution_m) * resolution_m
    y0 = math.ceil(ymin / resolution_m) * resolution_m
    nx = int(math.floor((xmax - x0) / resolution_m)) + 1
    ny = int(math.floor((ymax - y0) / resolution_m)) + 1
    if nx < 3 or ny < 3:
        raise TerrainError(
            f"the ROI overlaps the DEM {dem.source} in fewer than 3x3 planning cells "
            f"at {resolution_m} m")
    xs = x0 + resolution_m * np.arange(nx) + ox
    ys = y0 + resolution_m * np.arange(ny) + oy
    gx, gy = np.meshgrid(xs, ys)
    height = masked_mean_resample(dem, gx, gy, resolution_m)
    nodata = ~np.isfinite(height)
    cell_xy = np.stack([gx.ravel() - ox, gy.ravel() - oy], axis=1)
    in_roi = points_in_polygon(cell_xy, roi).reshape(ny, nx)
    n_roi_nodata = int((in_roi & nodata).sum())
    if (in_roi & ~nodata).sum() == 0:
        raise TerrainError(
            f"the ROI holds no valid DEM cell in {dem.source} ({n_roi_nodata} nodata cells)")
    if nodata.any():
        idx = ndimage.distance_transform_edt(nodata, return_distances=False, return_indices=True)
        height = height[idx[0], idx[1]]
    raw = _cell_centre_grid(dem, x0, y0, x0 + (nx - 1) * resolution_m,
                            y0 + (ny - 1) * resolution_m, origin_xy_m)
    normal_grid = normals_from_heights(height, resolution_m)
    pts_mask = in_roi & ~nodata
    jj, ii = np.nonzero(pts_mask)
    point_index = np.full((ny, nx), -1, dtype=np.int32)
    point_index[jj, ii] = np.arange(len(jj), dtype=np.int32)
    points = np.stack([x0 + ii * resolution_m, y0 + jj * resolution_m, height[jj, ii]], axis=1)
    return Terrain(
        height_m=np.ascontiguousarray(height),
        x0_m=float(x0), y0_m=float(y0), resolution_m=float(resolution_m),
        roi_enu_m=roi, point_enu_m=points, normal_enu=normal_grid[jj, ii],
        point_cell=np.stack([jj, ii], axis=1).astype(np.int32), point_index=point_index,
        normal_grid=normal_grid, n_nodata_cells=int(nodata.sum()),
        n_roi_nodata_cells=n_roi_nodata,
        info={"dem": dem.source, "dem_resolution_m": dem.resolution_m,
              "dem_nodata_cells": dem.n_nodata, "reprojected_from": dem.reprojected_from},
        raw=raw,
    )


def normals_from_heights(height_m: np.ndarray, resolution_m: float) -> np.ndarray:
    """Unit surface normals (ny, nx, 3) of a south-to-north height grid (central differences)."""
    dzdy, dzdx = np.gradient(height_m, resolution_m)
    n = np.stack([-dzdx, -dzdy, np.ones_like(height_m)], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)
