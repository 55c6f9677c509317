"""Matplotlib figure of one episode (headless Agg backend); the study's figures are in
:mod:`server.therapy.study.figures`."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from control.record import EpisodeRecord
from control.tasks import DesiredMotion

COLORS = {
    "desired": "black",
    "reference": "tab:blue",
    "actual": "0.55",
    "mean": "tab:green",
    "via": "tab:red",
    "therapist": "tab:orange",
}


def plot_episode(record: EpisodeRecord, task: DesiredMotion, path: Path) -> None:
    """X-Y paths (desired, reference, patient, therapist arm) over the therapist force."""
    fig, (ax, axf) = plt.subplots(2, 1, figsize=(6, 7), height_ratios=[3, 1.2])
    ax.plot(*record.x_e.T, color=COLORS["desired"], lw=1.5, label="desired x_e")
    ax.plot(*record.x_r.T, color=COLORS["reference"], ls=":", lw=1.5, label="reference x_r")
    ax.plot(*record.patient_pos[:, :2].T, color=COLORS["actual"], lw=1.2, label="patient")
    ax.plot(
        *record.therapist_pos[:, :2].T,
        color=COLORS["therapist"],
        lw=0.8,
        alpha=0.8,
        label="therapist arm",
    )
    ax.scatter(*task.key_points.T, marker="x", color="k", zorder=5, label="key points")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    meta = record.meta
    ax.set_title(f"{meta.task} - {meta.method} - stage {meta.stage}")
    ax.legend(fontsize=7, loc="best")
    axf.plot(
        record.t,
        np.linalg.norm(record.f_ext_therapist[:, :2], axis=1),
        color=COLORS["therapist"],
        label="|f_ext,Th| (observer)",
    )
    axf.plot(
        record.t,
        np.linalg.norm(record.corrective_force, axis=1),
        color=COLORS["reference"],
        lw=0.8,
        label="|corrective force|",
    )
    axf.axhline(10.0, color=COLORS["via"], ls="--", lw=0.8, label="10 N threshold")
    axf.set_xlabel("t [s]")
    axf.set_ylabel("force [N]")
    axf.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
