"""The therapist link in simulation: which update each site holds at each control step.

Two directions cross the link (:class:`control.config.LinkConfig`): *to the therapist* (the
patient handle's pose, which the therapist arm tracks) and *from the therapist* (the
therapist-side force estimate: what baseline 2 transmits to the patient arm and what the
policy takes its via-points from; one stream, so both see the same delays and losses).

A direction is realised once per episode as source indices: ``source[k]`` is the step whose
update the receiver holds at step ``k`` (-1: nothing arrived yet, the receiver keeps its
initial value). Update j arrives ``steps_j - 1`` steps after the step it was sent in, where
``steps_j = max(1, round(D_j / dt))`` and D_j is its transit time: the loop's own step is the
first of them, so the default 1 ms link holds this step's update (the code before the link
model). Arrivals keep the sending order (FIFO: an update that would overtake waits for the
one before it); a lost update never arrives. ``source`` therefore never decreases.

The loop uses the realisation at the three crossing points, each advanced once per step:
:class:`MirrorLine` (the pose; on the default link the loop writes it inline),
:class:`SampleLine` (baseline 2's input) and, after the run, :meth:`LinkPaths.received`
(the measurements as the patient side's server received them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from control.config import LinkConfig
from control.types import FloatArray

IntArray = NDArray[np.int64]


def transit_times(cfg: LinkConfig, n: int, rng: np.random.Generator) -> FloatArray:
    """One-way transit time of each of ``n`` updates [s]: delay + exponential(jitter)."""
    if cfg.jitter == 0.0:
        return np.full(n, cfg.delay)
    return cfg.delay + rng.exponential(cfg.jitter, n)


def gilbert_elliott(
    n: int,
    to_bad: float,
    to_good: float,
    rng: np.random.Generator,
    loss_good: float = 0.0,
    loss_bad: float = 1.0,
) -> NDArray[np.bool_]:
    """Which of ``n`` updates a two-state Gilbert-Elliott channel loses, shape (n,).

    Per update the state moves good -> bad with probability ``to_bad`` and bad -> good with
    ``to_good`` (the first update starts in the stationary distribution); an update is lost
    with probability ``loss_good`` in the good state and ``loss_bad`` in the bad one.
    """
    lost = np.zeros(n, dtype=bool)
    if n == 0 or to_bad == 0.0:
        return lost if loss_good == 0.0 else rng.random(n) < loss_good
    u = rng.random(n)
    bad = rng.random() < to_bad / (to_bad + to_good)
    states = np.empty(n, dtype=bool)
    for k in range(n):
        states[k] = bad
        bad = (u[k] >= to_good) if bad else (u[k] < to_bad)
    return rng.random(n) < np.where(states, loss_bad, loss_good)


def burst_rates(cfg: LinkConfig, dt: float) -> tuple[float, float]:
    """(good -> bad, bad -> good) transition probabilities per step for ``cfg.loss`` and a
    mean burst of ``cfg.loss_burst`` [s]: r = dt / burst, p = r loss / (1 - loss)."""
    to_good = min(1.0, dt / cfg.loss_burst)
    return to_good * cfg.loss / (1.0 - cfg.loss), to_good


def source_indices(arrival: FloatArray, n: int) -> IntArray:
    """``source[k]``: the newest update arrived by step k (-1: none), from each update's
    arrival step (inf: lost), after the FIFO order is imposed."""
    kept = np.flatnonzero(np.isfinite(arrival))
    ordered = np.maximum.accumulate(arrival[kept]) if kept.size else arrival[kept]
    count = np.searchsorted(ordered, np.arange(n), side="right")
    source = np.full(n, -1, dtype=np.int64)
    have = count > 0
    source[have] = kept[count[have] - 1]
    return source


def realise(cfg: LinkConfig, n: int, dt: float, rng: np.random.Generator) -> IntArray:
    """One direction of the link over ``n`` steps: the source index of every step."""
    return realise_lost(cfg, n, dt, rng)[0]


def realise_lost(
    cfg: LinkConfig, n: int, dt: float, rng: np.random.Generator
) -> tuple[IntArray, float]:
    """:func:`realise` and the share of the ``n`` updates the channel lost [-]."""
    steps = np.maximum(1, np.rint(transit_times(cfg, n, rng) / dt))
    arrival = np.arange(n, dtype=np.float64) + steps - 1.0
    lost = 0.0
    if cfg.loss > 0.0:
        to_bad, to_good = burst_rates(cfg, dt)
        dropped = gilbert_elliott(n, to_bad, to_good, rng)
        arrival[dropped] = math.inf
        lost = float(dropped.mean()) if n else 0.0
    return source_indices(arrival, n), lost


@dataclass(frozen=True)
class LinkPaths:
    """Both directions of one episode's link: ``to_therapist`` and ``from_therapist`` source
    indices, shape (n,) each (see the module docstring)."""

    to_therapist: IntArray
    from_therapist: IntArray
    dt: float  # [s]
    lost: tuple[float, float] = (0.0, 0.0)  # share of updates lost (to, from) the therapist

    @classmethod
    def build(cls, cfg: LinkConfig, n: int, dt: float, rng: np.random.Generator) -> LinkPaths:
        """Realise both directions from two child streams of ``rng`` (its own draws are
        untouched, so the rest of the episode is the same with or without the link)."""
        forward, back = rng.spawn(2)
        (to, lost_to), (back_src, lost_back) = (
            realise_lost(cfg, n, dt, forward),
            realise_lost(cfg, n, dt, back),
        )
        return cls(to, back_src, dt, (lost_to, lost_back))

    def received(self, values: FloatArray) -> FloatArray:
        """``values`` (n, ...) sent from the therapist site, as the patient site holds them
        step by step (zeros before the first update arrives)."""
        out = np.zeros_like(values)
        src = self.from_therapist[: len(values)]
        have = src >= 0
        out[have] = values[src[have]]
        return out

    def view_age(self) -> FloatArray:
        """Age of the patient state behind the therapist update the patient site holds, per
        step [s]: now minus the step of the pose the therapist arm showed when that update
        was sent (0 on the default link)."""
        n = len(self.from_therapist)
        sent = np.maximum(self.from_therapist, 0)
        seen = np.maximum(self.to_therapist[sent], 0)
        return np.asarray((np.arange(n) - seen) * self.dt, dtype=np.float64)


class MirrorLine:
    """The therapist arm's set-point over a slower link: the patient pose and twist the
    therapist site last received (the first pose before any arrived); stores step k's pose
    each call. (On the default link the loop writes this step's pose inline.)"""

    def __init__(
        self,
        source: IntArray,
        patient: tuple[FloatArray, FloatArray, FloatArray],  # handle pos, quat, twist views
        therapist: tuple[FloatArray, FloatArray, FloatArray],  # mocap pos, quat, ctrl views
        damping: FloatArray,  # (6,) D_Th
        offset: FloatArray,  # (3,) therapist base - patient base [m]
    ) -> None:
        self.patient, self.therapist = patient, therapist
        self.damping, self.offset = damping, offset
        n = len(source)
        self.source = np.maximum(source, 0).tolist()
        self.pos, self.quat, self.twist = np.zeros((n, 3)), np.zeros((n, 4)), np.zeros((n, 6))

    def __call__(self, k: int) -> None:
        pos_p, quat_p, vel_p = self.patient
        mocap, quat, ctrl = self.therapist
        self.pos[k], self.quat[k], self.twist[k] = pos_p, quat_p, vel_p
        j = self.source[k]
        np.add(self.pos[j], self.offset, out=mocap)
        quat[:] = self.quat[j]
        np.multiply(self.damping, self.twist[j], out=ctrl)


class SampleLine:
    """A planar force over the link, one :meth:`push` per step (baseline 2's input)."""

    def __init__(self, source: IntArray) -> None:
        self.source = source.tolist()
        self.sent = np.zeros((len(source), 2)).tolist()
        self.k = 0

    def push(self, fx: float, fy: float) -> tuple[float, float]:
        """Send this step's force [N]; returns the one the receiver holds now (0 before any)."""
        k, self.k = self.k, self.k + 1
        self.sent[k] = [fx, fy]
        j = self.source[k]
        if j < 0:
            return 0.0, 0.0
        x, y = self.sent[j]
        return x, y
