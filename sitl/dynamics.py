"""The airframe and its environment, stepped in fixed simulated time.

A point-mass multicopter: a P position controller with speed, acceleration, climb,
descent and yaw-rate limits; wind gusts (Ornstein-Uhlenbeck, fought by the controller,
so the vehicle holds a waypoint only to within a gust-dependent error); a GPS that reads
the truth plus a slowly wandering bias and noise; free fall once the motors stop.

Determinism: every random draw comes from the environment's own stream, one set of
draws per simulated step, and the stream is re-seeded from the seed and an epoch name
whenever the vehicle is armed or starts a mission. What a flight draws therefore depends
on the seed and on the steps since that instant only, never on how many messages the
wall clock let the vehicle send, nor on when the ground station's commands arrived.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

GRAVITY_M_S2 = 9.80665   # free fall after a kill, and the tilt that an acceleration needs
KP_POS = 1.2             # position controller gain (1/s)
GUST_TAU_S = 3.0         # gust correlation time
# Drag, as the acceleration it takes to hold against the air: DRAG_PER_S * v + DRAG_PER_M
# * v^2 along the air speed v. Fitted to the real ArduCopter SITL (master 2598e9d4, quad,
# tests/golden/transcripts/ardupilot_wind.json, 9 m/s steady wind): it leaned 24.1 deg
# holding (air 9 m/s) and 8.4 deg flying 5 m/s downwind (air 3.9 m/s); upwind it sat at
# its 30-deg ANGLE_MAX and made 1.7 m/s (air 10.7 m/s), which the fit predicts (1.73).
DRAG_PER_S = 0.276
DRAG_PER_M = 0.0235
# The most the airframe leans (acceleration and drag together; against a strong wind the
# vehicle then makes less ground speed): ArduCopter's ANGLE_MAX default (30 deg: the real
# SITL sat at it flying upwind in 9 m/s) and PX4's MPC_TILTMAX_AIR default (45 deg, not
# measured here). ``Airframe.max_tilt_deg``, set by the vehicle's personality.
AP_ANGLE_MAX_DEG = 30.0
PX4_TILT_MAX_DEG = 45.0
GPS_BIAS_TAU_S = 60.0    # GPS bias correlation time
LIFTOFF_M = 0.3          # height above which the vehicle counts as airborne
# Targets below any ground: "descend until touchdown" (land, RTL's last leg).
GROUND_TARGET_M = -1e9


@dataclass
class Limits:
    max_speed_m_s: float
    max_accel_m_s2: float
    max_climb_m_s: float
    max_descent_m_s: float
    max_yaw_rate_deg_s: float


class Airframe:
    """State of the vehicle's body in ENU about home; ``step`` advances it by ``dt_s``."""

    def __init__(self, limits: Limits, seed: int, gust_m_s: float, gps_noise_m: float,
                 gps_bias_m: float, wind_en_m_s: tuple[float, float] = (0.0, 0.0)):
        self.lim = limits
        self.wind_en_m_s = tuple(wind_en_m_s)  # the steady wind, where the air goes
        self.max_tilt_deg = AP_ANGLE_MAX_DEG
        self.seed = seed
        self.gust_sigma_m_s = gust_m_s
        self.gps_noise_m = gps_noise_m
        self.gps_bias_sigma_m = gps_bias_m
        self.pos_enu_m = [0.0, 0.0, 0.0]
        self.vel_enu_m_s = [0.0, 0.0, 0.0]
        self.accel_enu_m_s2 = [0.0, 0.0, 0.0]
        self.yaw_deg = 0.0
        self.yaw_target_deg: float | None = None
        self.target_enu_m: list[float] | None = None
        self.speed_m_s = 5.0
        self.landed = True
        self.falling = False
        self.epochs = 0
        self.reseed("boot")

    # --- randomness -------------------------------------------------------------------
    def reseed(self, epoch: str) -> None:
        """Restart the environment's random stream and state (arming, mission start)."""
        self.epochs += 1
        self.rng = random.Random(f"env:{self.seed}:{epoch}:{self.epochs}")
        self.gust_en_m_s = [0.0, 0.0]
        self.gps_bias_en_m = [0.0, 0.0]
        self.gps_noise_enu_m = (0.0, 0.0, 0.0)

    def _draw(self, dt_s: float) -> None:
        """The step's draws: gusts and GPS bias evolve, fresh GPS noise (always 7 draws)."""
        g = [self.rng.gauss(0.0, 1.0) for _ in range(7)]
        for k in range(2):
            self.gust_en_m_s[k] += -self.gust_en_m_s[k] * dt_s / GUST_TAU_S + \
                self.gust_sigma_m_s * math.sqrt(2 * dt_s / GUST_TAU_S) * g[k]
            self.gps_bias_en_m[k] += -self.gps_bias_en_m[k] * dt_s / GPS_BIAS_TAU_S + \
                self.gps_bias_sigma_m * math.sqrt(2 * dt_s / GPS_BIAS_TAU_S) * g[2 + k]
        s = self.gps_noise_m
        self.gps_noise_enu_m = (s * g[4], s * g[5], 0.5 * s * g[6])

    def estimate_enu_m(self) -> tuple[float, float, float]:
        """The position estimate of this step: truth + GPS bias + noise."""
        p, b, w = self.pos_enu_m, self.gps_bias_en_m, self.gps_noise_enu_m
        return p[0] + b[0] + w[0], p[1] + b[1] + w[1], p[2] + w[2]

    def drag_en_m_s2(self, vel_en=None) -> tuple[float, float]:
        """The acceleration that holds against the air's drag at ``vel_en`` (ground
        velocity, the current one by default): along the air speed, none on the ground."""
        if self.landed:
            return 0.0, 0.0
        v = vel_en or self.vel_enu_m_s
        air_e, air_n = v[0] - self.wind_en_m_s[0], v[1] - self.wind_en_m_s[1]
        k = DRAG_PER_S + DRAG_PER_M * math.hypot(air_e, air_n)
        return k * air_e, k * air_n

    def tilt_deg(self) -> tuple[float, float]:
        """(roll, pitch) the airframe holds to produce its horizontal acceleration and to
        hold against the drag of the air it moves through: a multicopter tilts towards
        where it accelerates (pitch down to speed up ahead) and into the wind."""
        d_e, d_n = self.drag_en_m_s2()
        a_e, a_n = self.accel_enu_m_s2[0] + d_e, self.accel_enu_m_s2[1] + d_n
        yaw = math.radians(self.yaw_deg)
        fwd = a_n * math.cos(yaw) + a_e * math.sin(yaw)
        right = -a_n * math.sin(yaw) + a_e * math.cos(yaw)
        return (math.degrees(math.atan2(right, GRAVITY_M_S2)),
                -math.degrees(math.atan2(fwd, GRAVITY_M_S2)))

    # --- stepping ------------------------------------------------------------------
    def step(self, dt_s: float, armed: bool) -> bool:
        """Advance by one step; returns True at the step the vehicle touched down."""
        self._draw(dt_s)
        if self.falling:
            return self._fall(dt_s)
        if not armed or (self.landed and (self.target_enu_m is None
                                          or self.target_enu_m[2] <= 0.0)):
            self.vel_enu_m_s = [0.0, 0.0, 0.0]
            self.accel_enu_m_s2 = [0.0, 0.0, 0.0]
            return False
        self._control(dt_s)
        gust = self.gust_en_m_s if not self.landed else [0.0, 0.0]
        p, v = self.pos_enu_m, self.vel_enu_m_s
        p[0] += (v[0] + gust[0]) * dt_s
        p[1] += (v[1] + gust[1]) * dt_s
        p[2] += v[2] * dt_s
        self._yaw(dt_s)
        if p[2] > 0.0:
            if p[2] > LIFTOFF_M:  # the land detector: airborne only once clearly up
                self.landed = False
            return False
        p[2] = 0.0
        tgt = self.target_enu_m
        if v[2] < 0 and (tgt is None or tgt[2] <= 0.0):
            self.landed = True
            self.vel_enu_m_s = [0.0, 0.0, 0.0]
            return True
        return False

    def _control(self, dt_s: float) -> None:
        """P position controller with the speed and acceleration limits; the steady wind
        is fought by an ideal estimate, the gusts are not, and produce the hold error."""
        lim = self.lim
        tgt = self.target_enu_m or list(self.pos_enu_m)
        vd = [KP_POS * (tgt[k] - self.pos_enu_m[k]) for k in range(3)]
        hs = math.hypot(vd[0], vd[1])
        if hs > self.speed_m_s:
            vd[0], vd[1] = vd[0] * self.speed_m_s / hs, vd[1] * self.speed_m_s / hs
        vd[2] = max(-lim.max_descent_m_s, min(lim.max_climb_m_s, vd[2]))
        amax = lim.max_accel_m_s2 * dt_s
        dv = [max(-amax, min(amax, vd[k] - self.vel_enu_m_s[k])) for k in range(3)]
        # The lean limit: acceleration plus drag within g tan(max tilt); past it the
        # airframe leans at the limit and what drag leaves is its acceleration.
        d_e, d_n = self.drag_en_m_s2()
        t_e, t_n = dv[0] / dt_s + d_e, dv[1] / dt_s + d_n
        tmax = GRAVITY_M_S2 * math.tan(math.radians(self.max_tilt_deg))
        tot = math.hypot(t_e, t_n)
        if tot > tmax:
            dv[0], dv[1] = (t_e * tmax / tot - d_e) * dt_s, (t_n * tmax / tot - d_n) * dt_s
        for k in range(3):
            self.vel_enu_m_s[k] += dv[k]
            self.accel_enu_m_s2[k] = dv[k] / dt_s

    def _yaw(self, dt_s: float) -> None:
        if self.yaw_target_deg is None:
            return
        d = (self.yaw_target_deg - self.yaw_deg + 180.0) % 360.0 - 180.0
        step = self.lim.max_yaw_rate_deg_s * dt_s
        self.yaw_deg = (self.yaw_deg + max(-step, min(step, d))) % 360.0

    def _fall(self, dt_s: float) -> bool:
        """Motors stopped: ballistic, until the ground."""
        v, p = self.vel_enu_m_s, self.pos_enu_m
        v[2] -= GRAVITY_M_S2 * dt_s
        for k in range(3):
            p[k] += v[k] * dt_s
        if p[2] > 0.0:
            return False
        p[2] = 0.0
        self.vel_enu_m_s = [0.0, 0.0, 0.0]
        self.accel_enu_m_s2 = [0.0, 0.0, 0.0]
        self.falling, self.landed, self.target_enu_m = False, True, None
        return True

    def kill(self) -> None:
        """Stop the motors: in the air the vehicle falls."""
        if not self.landed:
            self.falling = True
        self.target_enu_m = None

    def hold_here(self) -> None:
        self.target_enu_m = list(self.pos_enu_m)
