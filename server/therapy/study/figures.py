"""The paper's figures regenerated from results.json alone (matplotlib, Agg).

* ``overlay_<task>_<method>_s<stage>[_<variant>].png`` (paper Fig. 3/4, and Fig. 7/8 for the
  Stage-2 ``reproduced`` run): for each plotted iteration, the X-Y overlay of the desired
  motion, the J actual paths, the GMR mean with a +-2 sigma band, the via-points and the next
  reference, above the therapist force profile;
* ``metrics_<task>.png`` (paper Fig. 6): M1 and M2 (mean +- SD over episodes) of the methods
  over the iterations, Stage 1 and Stage 2; for a population the median over patients with
  the interquartile range as a band (:mod:`server.therapy.study.population_figures`);
* ``interventions_<task>.png``, ``severity.png``: therapist pushes and impulse per iteration,
  and the M1 reduction of ``proposed`` vs baseline 1 against band stiffness.

Only the first patient of a population has traces (overlays). Every figure is drawn by
:class:`server.therapy.study.render.FigureRenderer`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from control.types import Method

#: Colour and marker of each method (tests check that every method of METHODS has one).
STYLE: dict[Method, tuple[str, str]] = {
    "proposed": ("tab:blue", "o"),
    "baseline1": ("tab:orange", "s"),
    "baseline2": ("tab:purple", "^"),
    "reproduced": ("tab:green", "D"),
}


def save(fig: Any, path: Path) -> Path:
    """Save a figure as PNG (fast zlib level: the files are regenerated, not archived)."""
    fig.savefig(path, dpi=100, pil_kwargs={"compress_level": 1})
    plt.close(fig)
    return path


def overlay_figure(run: dict[str, Any], out: Path) -> Path | None:
    """Overlays of the plotted iterations of one run; None if the run has no traces."""
    traced = [it for it in run["iterations"] if "trace" in it]
    if not traced:
        return None
    fig, axes = plt.subplots(
        2, len(traced), figsize=(4.2 * len(traced), 6.4), height_ratios=[3, 1.1], squeeze=False
    )
    for col, it in enumerate(traced):
        _overlay(axes[0, col], it)
        _force_profile(axes[1, col], it)
    variant = "" if run["variant"] == "default" else f"_{run['variant']}"
    if run.get("link_delay") is not None:
        variant += f"_link{1000 * run['link_delay']:g}ms"
    title = f"{run['task']} - {run['method']} - stage {run['stage']}{variant.replace('_', ' ')}"
    if run.get("patient") is not None:
        title += f" - patient {run['patient']}"
    fig.suptitle(title)
    fig.subplots_adjust(left=0.06, right=0.99, top=0.92, bottom=0.07, wspace=0.28, hspace=0.3)
    return save(fig, out / f"overlay_{run['task']}_{run['method']}_s{run['stage']}{variant}.png")


def _overlay(ax: Any, it: dict[str, Any]) -> None:
    tr = it["trace"]
    ax.plot(*np.array(tr["desired"]).T, color="black", lw=1.6, label="desired x_e")
    for k, ep in enumerate(tr["episodes"]):
        ax.plot(*np.array(ep["x"]).T, color="0.6", lw=0.9, label="actual" if k == 0 else None)
    if "mu_w" in tr:
        mu, cov = np.array(tr["mu_w"]), np.array(tr["sigma_w"])
        _band(ax, mu, cov)
        ax.plot(*mu.T, color="tab:green", lw=1.4, label="GMR mean")
    ax.plot(*np.array(tr["next_reference"]).T, color="tab:blue", ls="--", lw=1.3, label="next x_r")
    vias = [v for v in it["via_points"] if v["source"] in ("therapist", "skill")]
    if vias:
        ax.scatter(
            *np.array([v["x"] for v in vias]).T, color="tab:red", zorder=6, s=28, label="via-points"
        )
    ax.scatter(*np.array(tr["key_points"]).T, marker="x", color="black", zorder=5, s=30)
    ax.set_aspect("equal")
    ax.set_title(f"iteration {it['index'] + 1}", fontsize=10)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=6, loc="upper right")


def _band(ax: Any, mu: np.ndarray, cov: np.ndarray, every: int = 4) -> None:
    """+-2 sigma band as the GMR covariance ellipses (2 sigma) along the mean path."""
    from matplotlib.collections import EllipseCollection

    vals, vecs = np.linalg.eigh(cov[::every])
    widths = 4.0 * np.sqrt(np.maximum(vals[:, 1], 0.0))
    heights = 4.0 * np.sqrt(np.maximum(vals[:, 0], 0.0))
    angles = np.degrees(np.arctan2(vecs[:, 1, 1], vecs[:, 0, 1]))
    ax.add_collection(
        EllipseCollection(
            widths,
            heights,
            angles,
            units="xy",
            offsets=mu[::every],
            offset_transform=ax.transData,
            facecolors="tab:green",
            alpha=0.12,
            linewidths=0,
        )
    )
    ax.fill([], [], color="tab:green", alpha=0.12, lw=0, label="+-2 sigma")  # legend entry


def _force_profile(ax: Any, it: dict[str, Any]) -> None:
    for k, ep in enumerate(it["trace"]["episodes"]):
        ax.plot(
            ep["t"],
            ep["therapist_force"],
            color="tab:red",
            lw=0.8,
            alpha=0.7,
            label="|f_ext,Th|" if k == 0 else None,
        )
    ax.axhline(10.0, color="black", ls=":", lw=0.8, label="10 N")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("force [N]")
    ax.legend(fontsize=6, loc="upper right")


def metrics_figure(results: dict[str, Any], task: str, out: Path) -> Path:
    """M1 and M2 over iterations (mean +- SD) of the task's default-variant runs."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    first = results["runs"][0].get("patient") if results["runs"] else None
    for run in results["runs"]:
        if run["task"] != task or run["variant"] != "default" or run.get("patient") != first:
            continue
        color, marker = STYLE.get(run["method"], ("gray", "."))
        ls = "-" if run["stage"] == 1 else "--"
        label = f"{run['method']} (stage {run['stage']})"
        idx = [it["index"] + 1 for it in run["iterations"]]
        for ax, key in ((a1, "M1"), (a2, "M2")):
            mean = [it["summary"][f"{key}_mean"] for it in run["iterations"]]
            sd = [it["summary"][f"{key}_sd"] for it in run["iterations"]]
            ax.errorbar(
                idx, mean, yerr=sd, color=color, marker=marker, ls=ls, capsize=3, ms=4, label=label
            )
    a1.set_ylabel("M1 mean corrective force [N]")
    a2.set_ylabel("M2 smoothness SPARC [-] (higher is smoother)")
    for ax in (a1, a2):
        ax.set_xlabel("therapy iteration")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{task}: corrective force and smoothness")
    fig.subplots_adjust(left=0.07, right=0.99, top=0.9, bottom=0.12, wspace=0.25)
    return save(fig, out / f"metrics_{task}.png")
