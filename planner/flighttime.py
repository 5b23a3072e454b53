"""What a plan costs in the air, estimated fast enough to sit inside the optimiser.

The mission (``mission/build.py``) flies the exact tour, holds at each photo until the
yaw turn and the gimbal move are done plus a settle time, and takes the photo. Here the
same model on a greedy nearest-neighbour tour from home and back (no exact tour, no
terrain-following detours, no battery sorties): close enough to rank plans by time and
to bound the optimiser, never a mission's figure (the report gives that).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from planner.errors import PlanError

BUDGET_PENALTY = 10.0  # fitness lost per unit of relative excess over the budget


@dataclass(frozen=True)
class FlightModel:
    """The vehicle's rates (as ``mission.build.VehicleConfig``); ``three_axis``: the gimbal
    yaws and the vehicle keeps its heading."""

    cruise_speed_m_s: float = 5.0
    climb_rate_m_s: float = 2.5
    descent_rate_m_s: float = 1.5
    yaw_rate_deg_s: float = 45.0
    gimbal_rate_deg_s: float = 60.0
    settle_time_s: float = 1.0
    photo_time_s: float = 1.0
    three_axis: bool = False

    def __post_init__(self) -> None:
        for name in ("cruise_speed_m_s", "climb_rate_m_s", "descent_rate_m_s",
                     "yaw_rate_deg_s", "gimbal_rate_deg_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise PlanError(f"flight model {name} = {v!r}: must be > 0")


@numba.njit(cache=True)
def _leg(a, b, speed, climb, descent):
    horiz = math.hypot(b[0] - a[0], b[1] - a[1])
    dz = b[2] - a[2]
    return max(horiz / speed, dz / climb if dz > 0 else -dz / descent)


@numba.njit(cache=True)
def _turn(y0, p0, y1, p1, yaw_rate, gimbal_rate, three_axis):
    dy = abs((y1 - y0 + 180.0) % 360.0 - 180.0)
    if three_axis:  # the gimbal yaws; the vehicle does not turn
        return max(dy, abs(p1 - p0)) / gimbal_rate
    return max(dy / yaw_rate, abs(p1 - p0) / gimbal_rate)


@numba.njit(parallel=True, cache=True)
def _estimate(pop, home, speed, climb, descent, yaw_rate, gimbal_rate, settle, photo,
              three_axis):
    """Seconds per plan of ``pop`` (P, n, 5) (NaN rows absent) from ``home`` (3,)."""
    P, n = pop.shape[0], pop.shape[1]
    out = np.zeros(P)
    for k in numba.prange(P):
        done = np.zeros(n, np.bool_)
        for i in range(n):
            done[i] = not math.isfinite(pop[k, i, 0])
        cur = home.copy()
        above = home.copy()
        yaw, pitch = 0.0, -90.0
        t = 0.0
        first = True
        while True:
            best, bd = -1, np.inf
            for i in range(n):
                if not done[i]:
                    d = math.hypot(pop[k, i, 0] - cur[0], pop[k, i, 1] - cur[1])
                    if d < bd:
                        best, bd = i, d
            if best < 0:
                break
            done[best] = True
            nxt = pop[k, best, :3]
            if first:  # take-off straight up to the first photo's height
                above[2] = nxt[2]
                t += _leg(cur, above, speed, climb, descent)
                cur = above.copy()
                yaw = pop[k, best, 3]
                first = False
            t += _leg(cur, nxt, speed, climb, descent)
            t += _turn(yaw, pitch, pop[k, best, 3], pop[k, best, 4], yaw_rate, gimbal_rate,
                       three_axis) + settle + photo
            yaw, pitch = pop[k, best, 3], pop[k, best, 4]
            cur = nxt.copy()
        if not first:
            back = home.copy()
            back[2] = cur[2]
            t += _leg(cur, back, speed, climb, descent) + _leg(back, home, speed, climb, descent)
        out[k] = t
    return out


def estimate_flight_s(views: np.ndarray, home_enu_m: np.ndarray,
                      model: FlightModel = FlightModel()) -> np.ndarray:
    """Estimated flight seconds of a plan (n, 5) -> float, or a population (P, n, 5) -> (P,)."""
    v = np.asarray(views, np.float64)
    pop = v[None] if v.ndim == 2 else v
    m = model
    out = _estimate(np.ascontiguousarray(pop), np.asarray(home_enu_m, np.float64),
                    m.cruise_speed_m_s, m.climb_rate_m_s, m.descent_rate_m_s,
                    m.yaw_rate_deg_s, m.gimbal_rate_deg_s, m.settle_time_s, m.photo_time_s,
                    m.three_axis)
    return float(out[0]) if v.ndim == 2 else out


@dataclass(frozen=True, eq=False)
class BudgetScorer:
    """Another scorer's fitness less :data:`BUDGET_PENALTY` times the relative excess of a
    plan's estimated flight time over ``budget_s``: the optimiser keeps within the budget
    wherever a plan that does so scores nearly as well. Its refinement is the nominal one,
    checked against this fitness (the GA's rule for a scorer without its own moves)."""

    inner: object
    home_enu_m: np.ndarray
    budget_s: float
    model: FlightModel = FlightModel()
    refiner = None  # no moves of its own: the GA refines nominally and checks here
    keep_seed = True  # the GA keeps the unperturbed grid (within any budget >= 1) in play

    def __getattr__(self, name):  # terrain, camera, nominal, weights... of the inner scorer
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    @property
    def nominal(self):
        return getattr(self.inner, "nominal", self.inner)

    def penalty(self, population: np.ndarray) -> np.ndarray:
        t = estimate_flight_s(population, self.home_enu_m, self.model)
        return BUDGET_PENALTY * np.maximum(0.0, np.asarray(t) / self.budget_s - 1.0)

    def score_population(self, population: np.ndarray):
        cov, fc, fit = self.inner.score_population(population)
        return cov, fc, fit - self.penalty(np.asarray(population, np.float64))

    def score(self, views: np.ndarray):
        from dataclasses import replace
        s = self.inner.score(views)
        return replace(s, fitness=float(s.fitness - self.penalty(np.asarray(views)[None])[0]))
