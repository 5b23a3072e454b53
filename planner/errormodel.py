"""Execution error models: how far the photos a drone really takes fall from the plan.

An :class:`ErrorModel` holds the measured residuals of one or more flights, executed minus
planned, one row per matched photo: ``(d_east_m, d_north_m, d_up_m, d_azimuth_deg,
d_elevation_deg)`` (azimuth wrapped to [-180, 180)). It is used two ways:

- :func:`robustness_measured`: the paper's Fig. 10 with the errors the vehicle really makes
  (the measured model scaled by 0, 0.5, 1, 2, 3) instead of uniform +-k m and +-k degrees;
- :class:`RobustScorer`: a drop-in for :class:`planner.scoring.Scorer` in the optimiser whose
  fitness is the expected (or the 10th-percentile) fitness over M perturbed copies of each
  plan. The copies use common random numbers: one fixed set of draws per image slot, made
  once from the seed, so every plan of every generation is compared on the same draws.

Sampling is a smoothed bootstrap: each perturbed photo takes the residual row of a random
measured photo (so bias and the correlation between axes are kept: a PX4 hold that sinks
gives a vertical bias, not a symmetric spread) plus Gaussian jitter of Silverman's
bandwidth per axis (so 18 measured photos do not give only 18 possible errors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.baselines import fold_elevation
from planner.errors import PlanError
from planner.scoring import PlanScore, Scorer

AXES = ("east_m", "north_m", "up_m", "azimuth_deg", "elevation_deg")
MIN_SAMPLES = 3


def residuals(executed: np.ndarray, planned: np.ndarray) -> np.ndarray:
    """Executed minus planned views, (m, 5) each -> (m, 5), azimuth wrapped to [-180, 180)."""
    executed = np.asarray(executed, float).reshape(-1, 5)
    planned = np.asarray(planned, float).reshape(-1, 5)
    if executed.shape != planned.shape:
        raise PlanError(f"executed {executed.shape} and planned {planned.shape} views: "
                        "expected matched rows of the same shape")
    d = executed - planned
    d[:, 3] = (d[:, 3] + 180.0) % 360.0 - 180.0
    return d


def _stats(x: np.ndarray) -> dict:
    return {"mean": float(np.mean(x)), "sd": float(np.std(x, ddof=1)) if len(x) > 1 else 0.0,
            "median_abs": float(np.median(np.abs(x))), "p95_abs": float(np.percentile(np.abs(x), 95))}


@dataclass(frozen=True, eq=False)
class ErrorModel:
    """Measured execution error: ``residuals_m_deg`` (m, 5) as :func:`residuals` gives them."""

    residuals_m_deg: np.ndarray
    autopilot: str = "unknown"
    sources: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        r = np.asarray(self.residuals_m_deg, float).reshape(-1, 5)
        if len(r) < MIN_SAMPLES:
            raise PlanError(f"error model: {len(r)} matched photos; at least {MIN_SAMPLES} "
                            "are needed to fit one")
        if not np.isfinite(r).all():
            raise PlanError("error model: residuals must be finite")
        object.__setattr__(self, "residuals_m_deg", r)

    @property
    def n_samples(self) -> int:
        return len(self.residuals_m_deg)

    def bandwidth(self) -> np.ndarray:
        """Silverman's rule per axis, (5,)."""
        r = self.residuals_m_deg
        sd = r.std(axis=0, ddof=1)
        iqr = np.subtract(*np.percentile(r, [75, 25], axis=0)) / 1.349
        spread = np.where(iqr > 0, np.minimum(sd, iqr), sd)
        return 0.9 * spread * len(r) ** -0.2

    def summary(self) -> dict:
        """Per-axis mean, sd, median and p95 of |error|, plus horizontal distance."""
        r = self.residuals_m_deg
        out = {a: _stats(r[:, i]) for i, a in enumerate(AXES)}
        out["horizontal_m"] = _stats(np.hypot(r[:, 0], r[:, 1]))
        return {"n_samples": self.n_samples, "autopilot": self.autopilot, "axes": out}

    def as_dict(self) -> dict:
        return {"kind": "fly-plan error model", "version": 1, "autopilot": self.autopilot,
                "sources": list(self.sources), "axes": list(AXES), **self.summary(),
                "residuals": np.round(self.residuals_m_deg, 4).tolist()}

    @staticmethod
    def from_dict(doc: dict) -> "ErrorModel":
        """The model of :meth:`as_dict`; PlanError (one line) on anything else."""
        if not isinstance(doc, dict) or doc.get("kind") != "fly-plan error model":
            raise PlanError("not a fly-plan error model (no \"kind\": \"fly-plan error model\")")
        try:
            r = np.asarray(doc["residuals"], float)
        except (KeyError, TypeError, ValueError):
            raise PlanError("error model: \"residuals\" must be a list of "
                            "[east_m, north_m, up_m, azimuth_deg, elevation_deg] rows") from None
        if r.ndim != 2 or r.shape[1] != 5:
            raise PlanError(f"error model: residuals of shape {r.shape}; expected (m, 5)")
        return ErrorModel(r, str(doc.get("autopilot", "unknown")), tuple(doc.get("sources", ())))

    @staticmethod
    def combine(models: list["ErrorModel"]) -> "ErrorModel":
        """One model from several flights (their residuals pooled)."""
        pilots = sorted({m.autopilot for m in models})
        return ErrorModel(np.concatenate([m.residuals_m_deg for m in models]),
                          pilots[0] if len(pilots) == 1 else "+".join(pilots),
                          tuple(s for m in models for s in m.sources))

    def draws(self, n_images: int, copies: int, seed: int) -> "Draws":
        """Common random numbers for ``copies`` perturbed copies of an ``n_images`` plan."""
        rng = np.random.default_rng(seed)
        rows = rng.integers(0, self.n_samples, (copies, n_images))
        jitter = rng.standard_normal((copies, n_images, 5)) * self.bandwidth()
        return Draws(self.residuals_m_deg[rows] + jitter)


@dataclass(frozen=True, eq=False)
class Draws:
    """Fixed offsets ``offsets_m_deg`` (M, n, 5) applied to any plan of n images."""

    offsets_m_deg: np.ndarray

    def apply(self, views: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """The M perturbed copies (M, n, 5) of ``views`` (n, 5); NaN rows stay NaN."""
        views = np.asarray(views, float)
        n = len(views)
        if n > self.offsets_m_deg.shape[1]:
            raise PlanError(f"plan of {n} images; draws made for "
                            f"{self.offsets_m_deg.shape[1]}")
        out = views[None] + scale * self.offsets_m_deg[:, :n]
        flat = out.reshape(-1, 5)
        fold_elevation(flat)
        flat[:, 4] = np.minimum(flat[:, 4], 0.0)  # a gimbal overshoot stays at the horizon
        return flat.reshape(out.shape)


@dataclass(frozen=True)
class MeasuredLevel:
    """Functional coverage over the copies perturbed by ``scale`` x the measured error."""

    scale: float
    functional_coverage_mean: float
    p5: float
    p10: float
    p95: float
    draws: int

    def as_dict(self) -> dict:
        return {"scale": self.scale, "functional_coverage_mean": self.functional_coverage_mean,
                "p5": self.p5, "p10": self.p10, "p95": self.p95, "draws": self.draws}


def robustness_measured(scorer: Scorer, views: np.ndarray, model: ErrorModel,
                        scales=(0.0, 0.5, 1.0, 2.0, 3.0), draws: int = 30, seed: int = 0
                        ) -> list[MeasuredLevel]:
    """Fig. 10 under the measured error: ``views`` (n, 5) perturbed by scale x the model."""
    views = np.asarray(views, float)
    d = model.draws(len(views), draws, seed)
    out = []
    for s in scales:
        pop = views[None] if s == 0 else d.apply(views, float(s))
        fc = scorer.score_population(pop)[1]
        out.append(MeasuredLevel(float(s), float(fc.mean()), float(np.percentile(fc, 5)),
                                 float(np.percentile(fc, 10)), float(np.percentile(fc, 95)),
                                 len(pop)))
    return out


STATISTICS = ("mean", "p10")


@dataclass(frozen=True, eq=False)
class RobustScorer:
    """A :class:`Scorer` whose population scores are over M perturbed copies of each plan.

    ``statistic`` "mean": expected coverage and functional coverage; "p10": their 10th
    percentile over the copies (a plan that rarely fails). :meth:`score` (per-point detail)
    stays nominal. ``n_images``: the largest plan that will be scored.
    """

    nominal: Scorer
    model: ErrorModel
    n_images: int
    copies: int = 8
    seed: int = 0
    statistic: str = "mean"

    def __post_init__(self) -> None:
        if self.statistic not in STATISTICS:
            raise PlanError(f"robust statistic {self.statistic!r}: use one of {STATISTICS}")
        if not 1 <= self.copies <= 256:
            raise PlanError(f"robust copies {self.copies!r}: use 1 to 256")
        object.__setattr__(self, "_draws", self.model.draws(self.n_images, self.copies,
                                                            self.seed))

    def __getattr__(self, name):  # terrain, camera, weights, ... of the nominal scorer
        return getattr(self.nominal, name)

    def _reduce(self, x: np.ndarray) -> np.ndarray:
        return x.mean(axis=1) if self.statistic == "mean" else np.percentile(x, 10, axis=1)

    def score_population(self, population: np.ndarray):
        """(P, n, 5) -> (coverage, fc, fitness) each (P,), over the copies."""
        population = np.asarray(population, float)
        P, n = population.shape[:2]
        copies = np.stack([self._draws.apply(p) for p in population])  # (P, M, n, 5)
        cov, fc, _ = self.nominal.score_population(copies.reshape(P * self.copies, n, 5))
        cov = self._reduce(cov.reshape(P, self.copies))
        fc = self._reduce(fc.reshape(P, self.copies))
        return cov, fc, self.nominal.fitness_of(cov, fc)

    def score(self, views: np.ndarray) -> PlanScore:
        return self.nominal.score(views)

    def points_seen_per_image(self, views: np.ndarray) -> np.ndarray:
        return self.nominal.points_seen_per_image(views)
