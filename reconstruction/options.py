"""Settings of the reconstruction simulation."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SimOptions:
    """Simulation settings. ``scale``: rendered pixels per side as a fraction of the
    camera's; ``detail_m``: std of the fractal relief added to the truth (default: one
    rendered GSD at the grid's distance); ``gps_noise_m``: horizontal GPS error of the
    photos' tags (vertical 1.5x) for plans; ``tolerance_m``: completeness radius (default:
    five rendered GSDs); ``fast``: triangulate from the true poses instead of mapping;
    ``dense``: the dense step after the sparse one, by each of ``engines``: "sgbm"
    (OpenCV semi-global matching from the sparse model's poses, :mod:`reconstruction.dense`;
    ``dense_*`` metrics) and/or "openmvs" (OpenMVS PatchMatch at half size,
    :mod:`reconstruction.openmvs`; ``openmvs_*`` metrics). ``max_features``: SIFT features per
    photo; ``max_partners``: each photo is matched with at most this many others, those
    whose footprints overlap its own most (None: every overlapping pair): 10 partners halve
    the pairs of case 1 and with :data:`reconstruction.colmap.MAPPING` half of COLMAP's
    CPU time, with the same dense figures (2048 features would save another third, at
    ~0.1 cm of dense accuracy: the poses are a little worse)."""

    scale: float = 0.25
    detail_m: float | None = None
    noise_dn: float = 1.5
    gps_noise_m: float = 0.5
    tolerance_m: float | None = None
    fast: bool = False
    dense: bool = True
    engines: tuple[str, ...] = ("sgbm",)  # dense judges: "sgbm" (dense_*), "openmvs" (openmvs_*)
    max_features: int = 4096
    max_partners: int | None = 10
    threads: int = 2
    seed: int = 1
    max_truth_cells: int = 3_000_000

