"""The delay study's figure, one per task, from results.json alone: ``delay_<task>.png``.

Six panels against the one-way link delay [ms]: M1, SPARC, the spatial key-point error and
the therapist's pushes per episode (the paper's outcomes and the therapist's effort), then
baseline 2's safety: the share of samples at a force cap and the 3-20 Hz force oscillation
(:mod:`server.therapy.safety_metrics`). Each arm is its mean with a 95 % confidence band
(:mod:`server.therapy.study.delay`: over patients, or one patient's episodes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from server.therapy.study.delay import CAP_LIMIT, METRICS, OSCILLATION_LIMIT
from server.therapy.study.figures import STYLE, save

ARM_STYLE = {  # label: (colour, marker, line style)
    "proposed": (STYLE["proposed"][0], "o", "-"),
    "proposed, age-corrected": ("tab:cyan", "D", "--"),
    "baseline 1": (STYLE["baseline1"][0], "s", ":"),
    "baseline 2": (STYLE["baseline2"][0], "^", "-"),
}
LIMITS = {"force_cap_share": 100.0 * CAP_LIMIT, "oscillation": OSCILLATION_LIMIT}


def _panel(ax: Any, delays: list[float], arms: dict[str, Any], key: str) -> None:
    label, scale, _ = METRICS[key]
    for arm, series in arms.items():
        colour, marker, ls = ARM_STYLE.get(arm, ("gray", ".", "-"))
        mean = scale * np.array([p["mean"] for p in series[key]])
        band = scale * np.array([p["ci95"] for p in series[key]])
        ax.plot(delays, mean, color=colour, marker=marker, ls=ls, ms=4, label=arm)
        ax.fill_between(delays, band[:, 0], band[:, 1], color=colour, alpha=0.15, lw=0)
    if key in LIMITS:
        ax.axhline(LIMITS[key], color="black", ls=":", lw=0.8, label="unsafe above")
    ax.set_ylabel(label)
    ax.set_xlabel("one-way link delay [ms]")
    ax.grid(alpha=0.3)


def delay_figure(results: dict[str, Any], task: str, out: Path) -> Path:
    """Six panels of one task against the link delay (see the module docstring)."""
    summary = results["delay_study"]
    delays, arms = summary["delays_ms"], summary["tasks"][task]["curves"]
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    for ax, key in zip(axes.ravel(), METRICS, strict=True):
        _panel(ax, delays, arms, key)
    axes[0, 0].legend(fontsize=7)
    axes[1, 1].legend(fontsize=7)
    link = results["config"]["study"]
    extra = f", jitter {1000 * link['link_jitter']:g} ms, loss {100 * link['link_loss']:g} %"
    band = summary["band"]
    fig.suptitle(f"{task}: Stage 1 against the therapist link's delay{extra} (95 % band: {band})")
    fig.subplots_adjust(left=0.06, right=0.99, top=0.92, bottom=0.08, wspace=0.28, hspace=0.3)
    return save(fig, out / f"delay_{task}.png")
