"""Robustness of a plan to position and attitude error (the paper's Figs. 10 and 19)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.baselines import perturb
from planner.scoring import Scorer


@dataclass(frozen=True)
class RobustnessLevel:
    """Functional coverage over ``draws`` plans perturbed by +-noise_m and +-noise_deg."""

    noise_m: float
    noise_deg: float
    functional_coverage_mean: float
    p5: float
    p95: float
    draws: int

    def as_dict(self) -> dict:
        return {"noise_m": self.noise_m, "noise_deg": self.noise_deg,
                "functional_coverage_mean": self.functional_coverage_mean,
                "p5": self.p5, "p95": self.p95, "draws": self.draws}


def robustness(scorer: Scorer, views: np.ndarray, levels: np.ndarray | None = None,
               draws: int = 30, seed: int = 0) -> list[RobustnessLevel]:
    """Perturb ``views`` (n, 5) by uniform +-k m and +-k degrees for each level k.

    Each level scores ``draws`` perturbed copies in one population call. Level 0 is the
    plan itself (one draw). Returns one :class:`RobustnessLevel` per level.
    """
    levels = np.arange(0, 6) if levels is None else np.asarray(levels, float)
    rng = np.random.default_rng(seed)
    out = []
    for k in levels:
        k = float(k)
        if k == 0.0:
            pop = np.asarray(views, float)[None]
        else:
            pop = np.stack([perturb(views, rng, k, k) for _ in range(draws)])
        fc = scorer.score_population(pop)[1]
        out.append(RobustnessLevel(k, k, float(fc.mean()), float(np.percentile(fc, 5)),
                                   float(np.percentile(fc, 95)), len(pop)))
    return out
