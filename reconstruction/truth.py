"""The ground truth of a site: its terrain at full DEM resolution with fine fractal relief
(as the paper did, so that structure-from-motion finds features) and an albedo
(procedural by default, or the site's orthophoto)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from mission.errors import ConfigError, InputFileError
from mission.site import SiteBundle
from planner.terrain import normals_from_heights
from reconstruction.options import SimOptions

if TYPE_CHECKING:  # render imports this module for Truth
    from reconstruction.render import Intrinsics


@dataclass(frozen=True, eq=False)
class Truth:
    """The true surface: ``height_m`` (ny, nx), cell (j, i) at (x0 + i*res, y0 + j*res).

    ``ortho`` (my, mx) albedo 0-1 on its own grid (``ortho_x0_m``, ``ortho_y0_m``,
    ``ortho_resolution_m``, rows south to north) or None for procedural albedo.
    """

    height_m: np.ndarray
    x0_m: float
    y0_m: float
    resolution_m: float
    roi_enu_m: np.ndarray
    texture_seed: int = 0
    ortho: np.ndarray | None = None
    ortho_x0_m: float = 0.0
    ortho_y0_m: float = 0.0
    ortho_resolution_m: float = 1.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.height_m.shape

    def normals(self) -> np.ndarray:
        """Unit normals (ny, nx, 3) by central differences."""
        return normals_from_heights(self.height_m, self.resolution_m)

    def cell_xy(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.height_m.shape
        return (self.x0_m + self.resolution_m * np.arange(nx),
                self.y0_m + self.resolution_m * np.arange(ny))


def add_detail(height_m: np.ndarray, resolution_m: float, detail_m: float, seed: int,
               max_wavelength_m: float = 4.0) -> np.ndarray:
    """Heights with fine fractal relief: std ``detail_m``, wavelengths 2 cells to
    ``max_wavelength_m`` (the paper's "fine fractal deformation")."""
    if detail_m <= 0:
        return height_m.copy()
    from planner.synthetic import fractal_noise
    rng = np.random.default_rng(seed)
    ny, nx = height_m.shape
    white = fractal_noise((ny, nx), resolution_m, rng, beta=2.0)
    # keep the short wavelengths only: subtract a smoothed copy (high-pass)
    from scipy import ndimage
    sigma = max_wavelength_m / resolution_m / 4.0
    hp = white - ndimage.gaussian_filter(white, sigma, mode="nearest")
    std = hp.std()
    return height_m + (detail_m * hp / std if std > 0 else 0.0)



def truth_resolution_m(bundle: SiteBundle, options: SimOptions) -> float:
    """The DEM's own resolution, refined to <= 0.5 m (so that coarse DEMs get relief at
    the scale photos resolve), coarsened while the truth would exceed the cell cap."""
    res = float(bundle.dem.resolution_m)
    if res > 0.5:
        res = res / math.ceil(res / 0.5)
    t = bundle.site.terrain
    x0, y0, x1, y1 = t.extent_m
    while (x1 - x0) * (y1 - y0) / res ** 2 > options.max_truth_cells:
        res *= 1.5
    return res


def rendered_gsd_m(bundle: SiteBundle, intr: Intrinsics) -> float:
    """Metres per rendered pixel at the grid's distance (the survey GSD / scale)."""
    d = bundle.site.camera.distance_for_gsd_m(bundle.site.survey.gsd_m)
    return d / intr.focal_px


def make_truth(bundle: SiteBundle, options: SimOptions, intr: Intrinsics) -> Truth:
    """The ground truth of the site: full-resolution terrain + fractal detail + albedo."""
    from planner.terrain import make_terrain
    site = bundle.site
    res = truth_resolution_m(bundle, options)
    t = make_terrain(bundle.dem, site.terrain.roi_enu_m,
                     (bundle.frame.origin_e_m, bundle.frame.origin_n_m), res,
                     site.info.get("margin_m", 10.0))
    detail = options.detail_m if options.detail_m is not None else rendered_gsd_m(bundle, intr)
    h = add_detail(t.height_m, res, detail, options.seed)
    ortho = None
    if bundle.config.terrain.ortho is not None:
        ortho = _ortho_on_grid(bundle, bundle.config.terrain.ortho, t.x0_m, t.y0_m, res,
                               h.shape)
    return Truth(h, t.x0_m, t.y0_m, res, site.terrain.roi_enu_m, options.seed, ortho,
                 t.x0_m, t.y0_m, res)


def _ortho_on_grid(bundle: SiteBundle, path: Path, x0: float, y0: float, res: float,
                   shape: tuple[int, int]) -> np.ndarray:
    """The orthophoto's brightness (0-1) resampled onto the truth grid (rows S to N)."""
    import rasterio
    from rasterio.crs import CRS
    from rasterio.transform import from_origin
    from rasterio.warp import Resampling, reproject
    ny, nx = shape
    dst = np.full((ny, nx), np.nan, np.float32)
    ox, oy = bundle.frame.origin_e_m, bundle.frame.origin_n_m
    transform = from_origin(x0 + ox - res / 2, y0 + oy + (ny - 0.5) * res, res, res)
    try:
        with rasterio.open(path) as src:
            bands = src.read(masked=True).astype(np.float32)
            grey = bands[:3].mean(axis=0) if bands.shape[0] >= 3 else bands[0]
            scale = 255.0 if src.dtypes[0] == "uint8" else float(np.nanmax(grey) or 1.0)
            reproject(np.ma.filled(grey, np.nan), dst, src_transform=src.transform,
                      src_crs=src.crs, dst_transform=transform,
                      dst_crs=CRS.from_wkt(bundle.frame.crs_wkt), resampling=Resampling.bilinear,
                      src_nodata=np.nan, dst_nodata=np.nan)
    except rasterio.errors.RasterioError as exc:
        raise InputFileError(f"{path}: cannot read the orthophoto ({exc})") from None
    dst = dst[::-1] / scale
    if not np.isfinite(dst).any():
        raise ConfigError(f"{path}: the orthophoto does not cover the site")
    return np.where(np.isfinite(dst), dst, np.nanmean(dst)).astype(np.float64)

