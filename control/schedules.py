"""The baselines' per-step schedules, run inside the 1 kHz loop.

Baseline 1 (paper Sec. V-B: the desired motion as reference and a variable impedance whose
stiffness follows the tracking error, damping from stiffness by a fixed relation): the error
norm is low-passed, K*(e) = K_min + (K_max - K_min)(1 - exp(-(e/e0)^2)), K follows K* at a
bounded rate and the damping is D = ratio sqrt(K). K_min = 200 N/m equals the proposed
method's K_P,xy (a fair comparison), K_max = 1000 N/m the paper's stiffest translational gain;
ratio 1.8 reproduces the paper's own pairs (800 -> 51, 1000 -> 57, 50 -> 13 N s/m) to 0.3.

Baseline 2 (paper Sec. V-B: the therapist's corrective force transmitted directly to a
zero-impedance patient arm): the therapist-side estimated force is delayed by the link,
low-passed, gated with hysteresis (on above 10 N, the proposed method's via-point threshold,
off below 7 N), rate-limited and capped, then commanded as a Cartesian force on the patient
arm, whose planar impedance is zero.
"""

from __future__ import annotations

import math
from collections import deque

from control.config import Baseline1Config, Baseline2Config, damping_from_stiffness


class VariableStiffness:
    """Baseline-1 stiffness state; :meth:`step` takes the planar error norm [m]."""

    def __init__(self, cfg: Baseline1Config, dt: float) -> None:
        self.cfg = cfg
        self.alpha = dt / (cfg.error_tau + dt)
        self.max_delta = cfg.rate_limit * dt
        self.error = 0.0  # filtered error [m]
        self.stiffness = cfg.k_min  # [N/m]
        self.damping = damping_from_stiffness(cfg.k_min, cfg.damping_ratio)  # [N s/m]

    def target(self, error: float) -> float:
        """K*(e) [N/m]."""
        c = self.cfg
        return c.k_min + (c.k_max - c.k_min) * (1.0 - math.exp(-((error / c.error_scale) ** 2)))

    def step(self, error: float) -> tuple[float, float]:
        """Advance one step with the current error norm; returns (K [N/m], D [N s/m])."""
        self.error += self.alpha * (error - self.error)
        delta = self.target(self.error) - self.stiffness
        delta = min(max(delta, -self.max_delta), self.max_delta)
        self.stiffness += delta
        self.damping = damping_from_stiffness(self.stiffness, self.cfg.damping_ratio)
        return self.stiffness, self.damping


class ForceTransmission:
    """Baseline-2 transmitted force; :meth:`step` takes the therapist-side force [N]."""

    def __init__(self, cfg: Baseline2Config, dt: float, rate_limit: float = 200.0) -> None:
        self.cfg = cfg
        n = max(1, int(round(cfg.delay / dt)))
        self.line: deque[tuple[float, float]] = deque([(0.0, 0.0)] * n, maxlen=n)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.cutoff * dt)
        self.max_delta = rate_limit * dt  # [N per step]
        self.filtered = (0.0, 0.0)
        self.output = (0.0, 0.0)
        self.gate = False
        self.openings = 0

    def step(self, fx: float, fy: float) -> tuple[float, float]:
        """Push the current measurement; returns the force to command now [N]."""
        dx, dy = self.line[0]
        self.line.append((fx, fy))
        a = self.alpha
        gx = self.filtered[0] + a * (dx - self.filtered[0])
        gy = self.filtered[1] + a * (dy - self.filtered[1])
        self.filtered = (gx, gy)
        norm = math.hypot(gx, gy)
        if not self.gate and norm > self.cfg.gate_on:
            self.gate = True
            self.openings += 1
        elif self.gate and norm < self.cfg.gate_off:
            self.gate = False
        tx, ty = (gx, gy) if self.gate else (0.0, 0.0)
        cap = self.cfg.max_force
        if norm > cap and self.gate:
            tx, ty = tx * cap / norm, ty * cap / norm
        ox = self.output[0] + min(max(tx - self.output[0], -self.max_delta), self.max_delta)
        oy = self.output[1] + min(max(ty - self.output[1], -self.max_delta), self.max_delta)
        self.output = (ox, oy)
        return ox, oy
