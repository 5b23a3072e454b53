"""Synthetic terrains for the paper's two cases, deterministic from a seed.

Both return a south-to-north height grid (rows = y increasing) centred on (0, 0) with
heights above ``base_m``. Heights are built from simple analytic shapes plus fractal
(power-law spectrum) roughness, so that they look like the real thing to the scoring
kernel: vertical walls, steep faces and flats next to each other.
"""

from __future__ import annotations

import numpy as np

from planner.errors import TerrainError

KINDS = ("spillway", "levee")


def fractal_noise(shape: tuple[int, int], resolution_m: float, rng: np.random.Generator,
                  beta: float = 2.2, min_wavelength_m: float = 0.0) -> np.ndarray:
    """Zero-mean, unit-std fractal noise (ny, nx) with a 1/f^beta power spectrum."""
    ny, nx = shape
    white = rng.standard_normal(shape)
    fy = np.fft.fftfreq(ny, d=resolution_m)[:, None]
    fx = np.fft.rfftfreq(nx, d=resolution_m)[None, :]
    f = np.hypot(fx, fy)
    f[0, 0] = np.inf
    amp = f ** (-beta / 2.0)
    if min_wavelength_m > 0:
        amp[f > 1.0 / min_wavelength_m] = 0.0
    noise = np.fft.irfft2(np.fft.rfft2(white) * amp, s=shape)
    noise -= noise.mean()
    std = noise.std()
    return noise / std if std > 0 else noise


def _grid(size_xy_m: tuple[float, float], resolution_m: float) -> tuple[np.ndarray, np.ndarray]:
    nx = int(round(size_xy_m[0] / resolution_m)) + 1
    ny = int(round(size_xy_m[1] / resolution_m)) + 1
    if nx * ny > 40_000_000:
        raise TerrainError(f"synthetic terrain of {nx}x{ny} cells is too large (max 40M)")
    x = (np.arange(nx) - (nx - 1) / 2) * resolution_m
    y = (np.arange(ny) - (ny - 1) / 2) * resolution_m
    return np.meshgrid(x, y)


def spillway(size_xy_m: tuple[float, float], resolution_m: float, seed: int) -> np.ndarray:
    """A spillway through an earth dike (the paper's Case 1, about 50 m).

    An earth embankment runs east-west (crest 6 m high, 5 m wide, 1:2 faces) with a
    rip-rap (rocky) upstream face on the south; a 7 m wide concrete channel with vertical
    walls cuts through it north-south, its floor sloping 2 % to the north and opening on a
    paved flat apron; rough ground with fractal relief around.
    """
    rng = np.random.default_rng(seed)
    x, y = _grid(size_xy_m, resolution_m)
    crest_h, crest_w, face = 6.0, 5.0, 2.0
    dist = np.abs(y) - crest_w / 2
    dike = np.clip(crest_h - np.maximum(dist, 0.0) / face, 0.0, None)
    ground = 0.6 * fractal_noise(x.shape, resolution_m, rng, beta=3.0)
    z = ground + dike
    # Rip-rap on the upstream (south) face: rocks of ~0.5 m.
    rocky = (y < -crest_w / 2) & (dike > 0.05)
    rocks = 0.25 * fractal_noise(x.shape, resolution_m, rng, beta=1.6, min_wavelength_m=0.3)
    z = np.where(rocky, z + np.abs(rocks), z)
    # Concrete channel: vertical walls, floor 0.5 m below ground at the dike, 2 % slope.
    half_w = 3.5
    in_channel = (np.abs(x) < half_w) & (y > -crest_w / 2 - crest_h * face - 4.0)
    floor = -0.5 - 0.02 * y
    z = np.where(in_channel, floor, z)
    # Wall caps stand 0.3 m proud of the dike surface on both sides of the channel.
    wall = (np.abs(x) >= half_w) & (np.abs(x) < half_w + 0.4) & (dike > 0.05)
    z = np.where(wall, z + 0.3, z)
    # Paved apron downstream: flat concrete, 16 m x 12 m, at the channel outlet.
    apron = (np.abs(x) < 8.0) & (y > crest_w / 2 + crest_h * face) & \
            (y < crest_w / 2 + crest_h * face + 12.0)
    apron_h = -0.5 - 0.02 * (crest_w / 2 + crest_h * face)
    z = np.where(apron, apron_h, z)
    # Fine texture everywhere (concrete is smooth, but not perfectly).
    z += 0.01 * fractal_noise(x.shape, resolution_m, rng, beta=1.2)
    return z


def levee(size_xy_m: tuple[float, float], resolution_m: float, seed: int) -> np.ndarray:
    """A river levee (the paper's Case 2, about 500 m long) running east-west.

    Land side to the south with a toe ditch, 1:3 land-side face, 8 m high crest with a
    6 m crowned gravel road, 1:2.5 water-side face with rip-rap down to the water, whose
    flat surface covers the north. Crest height and alignment wander along the length.
    """
    rng = np.random.default_rng(seed)
    x, y = _grid(size_xy_m, resolution_m)
    length = size_xy_m[0]
    wander = 6.0 * np.sin(2 * np.pi * x / (1.3 * length) + rng.uniform(0, 2 * np.pi))
    yc = y - wander
    crest_h = 8.0 + 0.8 * np.sin(2 * np.pi * x / (0.7 * length) + rng.uniform(0, 2 * np.pi))
    road_w, land_face, water_face = 6.0, 3.0, 2.5
    land = crest_h - np.maximum(-yc - road_w / 2, 0.0) / land_face
    water = crest_h - np.maximum(yc - road_w / 2, 0.0) / water_face
    body = np.where(yc < 0, land, water)
    ground = 1.0 * fractal_noise(x.shape, resolution_m, rng, beta=3.2)
    z = np.maximum(body, ground)
    # Crowned road on the crest.
    on_road = np.abs(yc) < road_w / 2
    z = np.where(on_road, crest_h + 0.12 * (1 - (2 * yc / road_w) ** 2), z)
    # Toe ditch on the land side.
    toe = road_w / 2 + crest_h * land_face
    z -= 1.2 * np.exp(-(((-yc) - toe - 4.0) / 1.5) ** 2) * (yc < 0)
    # Rip-rap on the water side above the water, water surface flat at 2 m.
    water_level = 2.0
    riprap = (yc > road_w / 2) & (z > water_level)
    rocks = 0.3 * fractal_noise(x.shape, resolution_m, rng, beta=1.6, min_wavelength_m=0.4)
    z = np.where(riprap, z + np.abs(rocks), z)
    z = np.where((yc > 0) & (z < water_level), water_level, z)
    z += 0.02 * fractal_noise(x.shape, resolution_m, rng, beta=1.2)
    return z


def synthetic_heights(kind: str, size_xy_m: tuple[float, float], resolution_m: float,
                      seed: int) -> np.ndarray:
    """Height grid (ny, nx), south to north, of the synthetic terrain ``kind``."""
    if kind not in KINDS:
        raise TerrainError(f"synthetic kind {kind!r} is unknown; known: {', '.join(KINDS)}")
    if not resolution_m > 0:
        raise TerrainError(f"synthetic resolution_m = {resolution_m!r}: must be > 0")
    return {"spillway": spillway, "levee": levee}[kind](size_xy_m, resolution_m, seed)
