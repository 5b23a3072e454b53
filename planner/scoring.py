"""Coverage, functional coverage and fitness of view plans.

A *view plan* is an array ``views`` (n, 5) of [east_m, north_m, up_m, azimuth_deg,
elevation_deg]; a population is (P, n, 5). Rows holding NaN are absent images, so plans
of different lengths share one array.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from planner import horizon as hz
from planner import visibility as vis
from planner import vislists as vl
from planner.camera import Camera
from planner.errors import PlanError
from planner.terrain import Terrain


@dataclass(frozen=True)
class Weights:
    """Fitness f = coverage * C + functional * Fc + stereo * S (the paper's Eq. 1 has the
    first two 1 and no S); S is the predicted dense completeness of
    :class:`planner.stereo.StereoScorer`, which the optimiser uses when ``stereo`` > 0."""

    coverage: float = 1.0
    functional: float = 1.0
    stereo: float = 0.0


@dataclass(frozen=True, eq=False)
class PlanScore:
    """Scores of one plan; ``mask`` (T,) uint8 and ``image_count`` (T,) are per point.

    ``mask`` bits 0-3: angle bins 0-10, 10-20, 20-30, 30-40 degrees; bit 4: seen.
    """

    n_images: int
    coverage: float
    functional_coverage: float
    fitness: float
    mask: np.ndarray = field(repr=False)
    image_count: np.ndarray = field(repr=False)

    @property
    def n_bins(self) -> np.ndarray:
        """Angle bins reached per point (T,), 0..4."""
        m = self.mask
        return (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1) + ((m >> 3) & 1)

    @property
    def functional(self) -> np.ndarray:
        """Per point: reconstructable (seen from >= 3 bins), (T,) bool."""
        return self.n_bins >= vis.MIN_BINS_FUNCTIONAL

    @property
    def seen(self) -> np.ndarray:
        return (self.mask & vis.SEEN_BIT) != 0

    def summary(self) -> dict:
        """The four figures of the paper's Table 4, as fractions 0-1."""
        return {"n_images": self.n_images, "coverage": self.coverage,
                "functional_coverage": self.functional_coverage, "fitness": self.fitness}


@dataclass(frozen=True, eq=False)
class Scorer:
    """Scores plans against one terrain with one camera.

    ``max_range_m``: farthest distance at which a point still counts as seen (from
    ``max_gsd_m``). ``occlusion``: test lines of sight against the terrain (on by
    default; off is for benchmarks and comparisons with the paper, which had none).
    """

    terrain: Terrain
    camera: Camera
    max_range_m: float
    weights: Weights = Weights()
    occlusion: bool = True
    occlusion_tolerance_m: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_range_m) and self.max_range_m > 0):
            raise PlanError(f"max_range_m = {self.max_range_m!r}: must be > 0")
        t = self.terrain
        tol = self.occlusion_tolerance_m
        object.__setattr__(self, "_tol", 0.05 * t.resolution_m if tol is None else tol)
        nb_cells = int(2 * self.max_range_m / t.resolution_m) + 6
        object.__setattr__(self, "_hbuf_size", nb_cells * nb_cells)
        object.__setattr__(self, "_cos2", vis.cos2_bin_edges())
        normal = np.ascontiguousarray(np.moveaxis(t.normal_grid, -1, 0))  # (3, ny, nx)
        normal_t = np.ascontiguousarray(normal[[1, 0, 2]].transpose(0, 2, 1))
        pidx_t = np.ascontiguousarray(t.point_index.T)
        object.__setattr__(self, "_grid", (
            t.height_m, normal, t.point_index, np.ascontiguousarray(t.height_m.T), normal_t,
            pidx_t, vis.point_spans(t.point_index), vis.point_spans(pidx_t))
            + vis.column_ranks(t.point_index) + self._occlusion_bounds())

    def _occlusion_bounds(self) -> tuple:
        """The slope tiles of the terrain and of its transpose, the highest cell of each row
        and column and of each tile (and transposed): what the kernel needs to skip the
        sweep where no line of sight can be blocked (:func:`planner.visibility._row_free`)."""
        t = self.terrain
        if not self.occlusion:  # never read: one cell each, of the types the kernel takes
            one, row = np.zeros((1, 1)), np.zeros(1)
            return one, one, row, row, one, one
        tiles = vis.slope_tiles(t.height_m, t.resolution_m)
        h = np.asarray(t.height_m, dtype=np.float64)
        top = vis.tile_max(h)
        return (tiles, np.ascontiguousarray(tiles.T), np.ascontiguousarray(h.max(axis=1)),
                np.ascontiguousarray(h.max(axis=0)), top, np.ascontiguousarray(top.T))

    def _args(self) -> tuple:
        t, c = self.terrain, self.camera
        zmin, zmax = t.z_range_m
        return (self._grid, t.n_points, t.x0_m, t.y0_m,
                t.resolution_m, zmin, zmax, math.tan(c.half_fov_width_rad),
                math.tan(c.half_fov_height_rad), float(self.max_range_m), self._cos2,
                bool(self.occlusion), float(self._tol), int(self._hbuf_size))

    def fitness_of(self, coverage: np.ndarray, functional: np.ndarray) -> np.ndarray:
        return self.weights.coverage * coverage + self.weights.functional * functional

    def score_population(self, population: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Score P plans at once: ``population`` (P, n, 5) -> (coverage, fc, fitness), each (P,).

        Plans are spread over the CPU cores; each image only visits the cells of its
        own footprint.
        """
        population = np.asarray(population, dtype=np.float64)
        if population.ndim != 3 or population.shape[-1] != 5:
            raise PlanError(f"population shape {population.shape}: expected (P, n, 5)")
        cams, valid = vis.cameras_from_views(population)
        old = numba.set_parallel_chunksize(1)  # plans to whichever thread is free
        try:
            counts = vis._population_kernel(cams, valid, *self._args())
        finally:
            numba.set_parallel_chunksize(old)
        total = max(self.terrain.n_points, 1)
        cov = counts[:, 0] / total
        fc = counts[:, 1] / total
        return cov, fc, self.fitness_of(cov, fc)

    def horizon(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The horizon map of the terrain points (T, sectors, bands) uint8, its tan
        table and band edges (m), built on first use (see :func:`score_population_horizon`)."""
        cached = getattr(self, "_horizon", None)
        if cached is None:
            t = self.terrain
            r = float(self.max_range_m)
            edges = np.array([0.0, r / 8.0, r / 2.0, r + t.resolution_m])
            hmap = hz._horizon_map(t.height_m, t.point_cell, t.resolution_m, r, float(self._tol),
                                   edges, hz.HORIZON_SECTORS)
            cached = (hmap, hz.horizon_tan_table(), edges)
            object.__setattr__(self, "_horizon", cached)
        return cached

    def score_population_horizon(self, population: np.ndarray
                                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """As :meth:`score_population`, with occlusion looked up in a horizon map (per
        point, sector and distance band) instead of swept per camera: an approximation
        of the reference kernel, for measuring (benchmarks/score_kernel.py)."""
        population = np.asarray(population, dtype=np.float64)
        if population.ndim != 3 or population.shape[-1] != 5:
            raise PlanError(f"population shape {population.shape}: expected (P, n, 5)")
        hmap, tan_tab, edges = self.horizon()
        cams, valid = vis.cameras_from_views(population)
        t, c = self.terrain, self.camera
        zmin, zmax = t.z_range_m
        counts = hz._population_kernel_horizon(
            cams, valid, self._grid, hmap, tan_tab, edges, t.n_points, t.x0_m, t.y0_m,
            t.resolution_m, zmin, zmax, math.tan(c.half_fov_width_rad),
            math.tan(c.half_fov_height_rad), float(self.max_range_m), self._cos2)
        total = max(t.n_points, 1)
        cov, fc = counts[:, 0] / total, counts[:, 1] / total
        return cov, fc, self.fitness_of(cov, fc)

    def horizon_masks(self, views: np.ndarray) -> np.ndarray:
        """Per image of ``views`` (n, 5) its own per-point mask (n, T) uint8, occlusion
        from the horizon map (for comparing pairs with the reference kernel)."""
        views = _check_views(views)
        hmap, tan_tab, edges = self.horizon()
        cams, valid = vis.cameras_from_views(views)
        t, c = self.terrain, self.camera
        zmin, zmax = t.z_range_m
        return hz._image_masks_horizon(
            cams, valid, self._grid, hmap, tan_tab, edges, t.n_points, t.x0_m, t.y0_m,
            t.resolution_m, zmin, zmax, math.tan(c.half_fov_width_rad),
            math.tan(c.half_fov_height_rad), float(self.max_range_m), self._cos2)

    def score(self, views: np.ndarray) -> PlanScore:
        """Score one plan ``views`` (n, 5) with per-point detail."""
        views = _check_views(views)
        cams, valid = vis.cameras_from_views(views)
        mask, count = vis._detail_kernel(cams, valid, *self._args())
        total = max(self.terrain.n_points, 1)
        seen = int(np.count_nonzero(mask & vis.SEEN_BIT))
        m = mask
        nbins = (m & 1) + ((m >> 1) & 1) + ((m >> 2) & 1) + ((m >> 3) & 1)
        functional = int(np.count_nonzero(nbins >= vis.MIN_BINS_FUNCTIONAL))
        cov, fc = seen / total, functional / total
        return PlanScore(int(valid.sum()), cov, fc, float(self.fitness_of(cov, fc)), mask, count)

    def points_seen_per_image(self, views: np.ndarray) -> np.ndarray:
        """Terrain points each image sees, (n,) int; 0 for absent (NaN) images."""
        views = _check_views(views)
        return np.concatenate([self._lists_chunk(views[a:a + 64])[2]
                               for a in range(0, len(views), 64)] or [np.zeros(0, np.int64)])

    def sees_any(self, views: np.ndarray) -> np.ndarray:
        """Per image of ``views`` (n, 5), whether it sees any terrain point, (n,) bool:
        ``points_seen_per_image(views) > 0``, stopped at the first point (no occlusion
        sweep is needed for that when occlusion is off)."""
        views = _check_views(views)
        if self.occlusion:
            return self.points_seen_per_image(views) > 0
        cams, valid = vis.cameras_from_views(views)
        return vis._sees_any_kernel(cams, valid, *self._args())

    def _lists_chunk(self, views: np.ndarray):
        """The list kernel on a few images: (idx, bits, offsets, length), gaps between
        the images' lists (each has room for its bound)."""
        cams, valid = vis.cameras_from_views(views)
        bound = vl._list_bounds_kernel(cams, valid, *self._args())
        offsets = np.zeros(len(cams) + 1, dtype=np.int64)
        np.cumsum(bound, out=offsets[1:])
        n_chunks = max(1, min(len(cams), numba.get_num_threads()))
        idx, bits, length = vl._image_lists_kernel(cams, valid, offsets, n_chunks,
                                                    *self._args())
        return idx, bits, length, offsets[:-1]

    def image_lists(self, views: np.ndarray, chunk: int = 64) -> "ImageLists":
        """Per image of ``views`` (n, 5): the points it sees and their mask bits, the
        exact kernel's visibility, packed (:class:`ImageLists`); absent (NaN) images have
        empty lists. Images go in chunks to bound the memory of the list buffers."""
        views = _check_views(views)
        parts = []
        for a in range(0, len(views), chunk):
            idx, bits, length, offsets = self._lists_chunk(views[a:a + chunk])
            parts.append(ImageLists(*vl._pack(idx, bits, offsets, length), length))
        if not parts:
            return ImageLists(np.empty(0, np.int32), np.empty(0, np.uint8),
                              np.empty(0, np.int64), np.empty(0, np.int64))
        return ImageLists.join(parts)

    def plan_state(self, lists: "ImageLists") -> "PlanState":
        """The incremental state of a plan from its images' lists (:meth:`image_lists`)."""
        st = PlanState(self, np.zeros((self.terrain.n_points, 5), np.int32),
                       np.zeros(self.terrain.n_points, np.int32))
        for i in range(len(lists)):
            st.add(*lists.get(i))
        return st


@dataclass(frozen=True, eq=False)
class ImageLists:
    """Visible points of m images, packed: image i's point indices are
    ``idx[offset[i]:offset[i] + length[i]]`` (int32, each point once) and their mask
    bits (seen bit + one angle-bin bit) the same slice of ``bits`` (uint8)."""

    idx: np.ndarray
    bits: np.ndarray
    offset: np.ndarray
    length: np.ndarray

    def __len__(self) -> int:
        return len(self.offset)

    def get(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        o, k = self.offset[i], self.length[i]
        return self.idx[o:o + k], self.bits[o:o + k]

    @staticmethod
    def join(parts: list["ImageLists"]) -> "ImageLists":
        """One packing of several (chunks, or fixed views then a plan)."""
        if len(parts) == 1:
            return parts[0]
        base = np.cumsum([0] + [len(p.idx) for p in parts[:-1]])
        return ImageLists(np.concatenate([p.idx for p in parts]),
                          np.concatenate([p.bits for p in parts]),
                          np.concatenate([p.offset + b for p, b in zip(parts, base)]),
                          np.concatenate([p.length for p in parts]))


@dataclass(eq=False)
class PlanState:
    """Per terrain point, images per angle bin and bins reached (T, 5) and images (T,) of
    one plan, so that adding, removing or swapping an image costs the length of its
    list, not a plan pass. ``n_seen`` and ``n_functional`` are the plan's point counts."""

    scorer: Scorer
    bins: np.ndarray
    seen: np.ndarray
    n_seen: int = 0
    n_functional: int = 0

    def add(self, idx: np.ndarray, bits: np.ndarray, sign: int = 1) -> None:
        ds, df = vl._state_apply(idx, bits, sign, self.bins, self.seen)
        self.n_seen += ds
        self.n_functional += df

    def remove(self, idx: np.ndarray, bits: np.ndarray) -> None:
        self.add(idx, bits, -1)

    @property
    def coverage(self) -> float:
        return self.n_seen / max(self.scorer.terrain.n_points, 1)

    @property
    def functional_coverage(self) -> float:
        return self.n_functional / max(self.scorer.terrain.n_points, 1)

    @property
    def fitness(self) -> float:
        return float(self.scorer.fitness_of(self.coverage, self.functional_coverage))


def _check_views(views: np.ndarray) -> np.ndarray:
    views = np.asarray(views, dtype=np.float64)
    if views.ndim != 2 or views.shape[1] != 5:
        raise PlanError(f"view plan shape {views.shape}: expected (n, 5)")
    return views
