"""The baselines' per-step schedules, run inside the 1 kHz loop.

Baseline 1 (paper Sec. V-B: the desired motion as reference and a variable impedance whose
stiffness follows the tracking error, damping from stiffness by a fixed relation): the error
norm is low-passed, K*(e) = K_min + (K_max - K_min)(1 - exp(-(e/e0)^2)), K follows K* at a
bounded rate and the damping is D = ratio sqrt(K). K_min = 200 N/m equals the proposed
method's K_P,xy (a fair comparison), K_max = 1000 N/m the paper's stiffest translational gain;
ratio 1.8 reproduces the paper's own pairs (800 -> 51, 1000 -> 57, 50 -> 13 N s/m) to 0.3.

Baseline 2 (paper Sec. V-B: the therapist's corrective force transmitted directly to a
zero-impedance patient arm): the therapist-side estimated force crosses the therapist link
(:class:`control.link.SampleLine`; the default 1 ms link is the one step of this schedule's
own line), is low-passed, gated with hysteresis (on above 10 N, the proposed method's
via-point threshold, off below 7 N), rate-limited and capped, then commanded as a Cartesian
force on the patient arm, whose planar impedance is zero. With a browser therapist the
transmission lives only while that human's input is fresh (``alive``): once the input is
older than its TTL the commanded force is zero at once (releasing is always safe), so a lost
link never keeps pushing the patient.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from control.config import Baseline1Config, Baseline2Config, damping_from_stiffness
from control.link import SampleLine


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
    """Baseline-2 transmitted force; :meth:`step` takes the therapist-side force [N].

    ``link``: the therapist link beyond its first step (None: the default 1 ms link);
    ``alive``: whether the therapist's input is fresh (None: a simulated therapist, always).
    """

    def __init__(
        self,
        cfg: Baseline2Config,
        dt: float,
        rate_limit: float = 200.0,
        link: SampleLine | None = None,
        alive: Callable[[], bool] | None = None,
    ) -> None:
        self.cfg = cfg
        self.link, self.alive = link, alive
        self.line = (0.0, 0.0)  # the update of the previous step (the link's first step)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cfg.cutoff * dt)
        self.max_delta = rate_limit * dt  # [N per step]
        self.filtered = (0.0, 0.0)
        self.output = (0.0, 0.0)
        self.gate = False
        self.openings = 0

    def step(self, fx: float, fy: float) -> tuple[float, float]:
        """Push the current measurement; returns the force to command now [N]."""
        if self.link is not None:
            fx, fy = self.link.push(fx, fy)
        (dx, dy), self.line = self.line, (fx, fy)
        if self.alive is not None and not self.alive():
            return self._release()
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

    def _release(self) -> tuple[float, float]:
        """The human's input went stale: nothing transmitted, the filter and gate reset."""
        self.filtered = self.output = (0.0, 0.0)
        self.gate = False
        return 0.0, 0.0
