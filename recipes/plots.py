"""Figures of the recipes: training curves, the curriculum (Fig. 3), GE convergence (Fig. 4),
success bands over seeds (Figs. 6-8)."""
from __future__ import annotations

import math
import textwrap
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402


def plot_training_curves(history: Sequence[Mapping], path: Path, *, title: str = "") -> None:
    """Success rate and both losses against cycles (and env steps on the top axis)."""
    if not history:
        return
    cycles = [row["cycle"] for row in history]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    tested = [(row["cycle"], row["success_rate"]) for row in history if not math.isnan(row["success_rate"])]
    axes[0].plot([c for c, _ in tested], [r for _, r in tested], marker="o")  # cycles with a test
    axes[0].set_ylim(-0.02, 1.02)
    axes[0].set_ylabel("test success rate")
    axes[1].plot(cycles, [row["loss_value"] for row in history], color="tab:orange", marker="o", markersize=3)
    axes[1].set_ylabel("critic loss")
    axes[2].plot(cycles, [row["loss_actor"] for row in history], color="tab:green", marker="o", markersize=3)
    axes[2].set_ylabel("actor loss")
    for ax in axes:
        ax.set_xlabel("cycle")
        # cycles are whole numbers: a tick per cycle for short runs, integer ticks otherwise
        if len(cycles) <= 12:
            ax.set_xticks(cycles)
            ax.set_xlim(min(cycles) - 0.5, max(cycles) + 0.5)
        else:
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_curriculum(history, path: Path, *, title: str = "curriculum goals") -> None:
    """Fig. 3 analogue: every curriculum goal handed out, coloured by cycle; the tracks' targets
    in grey (``history``: a :class:`recipes.curriculum_history.CurriculumHistory`). The x-y
    plane of the table, and beside it the height against y where the goals or targets leave
    the table's plane by more than a centimetre (PickAndPlace's and Reach's targets lie in the air)."""
    in_air = history.goal.shape[1] == 3 and np.ptp(np.concatenate([history.goal[:, 2], history.targets[:, 2]])) > 0.01
    axes_pairs = [(0, 1), (1, 2)] if in_air else [(0, 1)]
    fig, axes = plt.subplots(1, len(axes_pairs), figsize=(5.5 * len(axes_pairs), 5), squeeze=False)
    for ax, pair in zip(axes[0], axes_pairs):
        sc = _curriculum_projection(ax, history, pair)
    fig.colorbar(sc, ax=list(axes[0]), label="cycle")
    axes[0][0].legend(loc="best", fontsize=8)
    fig.suptitle(textwrap.fill(title, 48 * len(axes_pairs)), fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _curriculum_projection(ax, history, pair: tuple[int, int]):
    """One projection of :func:`plot_curriculum`; returns the goals' scatter (for the colour bar)."""
    cycles, handover = history.cycle, history.handover
    points, targets, starts = history.goal[:, pair], history.targets[:, pair], history.starts[:, pair]
    ax.scatter(targets[:, 0], targets[:, 1], c="0.6", s=30, marker="s", label="track targets")
    ax.scatter(starts[:, 0], starts[:, 1], c="k", s=12, marker="x", label="track starts")
    cur = ~handover
    sc = ax.scatter(points[cur, 0], points[cur, 1], c=cycles[cur], cmap="coolwarm_r", s=8, alpha=0.8,
                    vmin=1, vmax=max(history.cycles, 2), label="curriculum goals")
    if handover.any():
        ax.scatter(points[handover, 0], points[handover, 1], facecolors="none", edgecolors="0.4", s=14,
                   linewidths=0.6, label="env goals (after hand-over)")
    names = "xyz"
    ax.set_xlabel(f"{names[pair[0]]} (m)")
    ax.set_ylabel(f"{names[pair[1]]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    return sc


def plot_warmup_convergence(warmup_file: Path, path: Path, *, track: int | None = None) -> None:
    """Fig. 4 (right) analogue: best fitness per generation, one line per track (or one track)."""
    saved = torch.load(warmup_file, weights_only=True)
    history = saved["history"].float().numpy()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    if track is None:
        for row in history:
            ax.plot(row, color="tab:blue", alpha=0.15)
        ax.plot(np.nanmean(history, 0), color="tab:blue", lw=2, label="mean over tracks")
        ax.legend()
    else:
        ax.plot(history[track], marker="o")
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _thousands(value: float, _position) -> str:
    return f"{value / 1e6:g}M" if abs(value) >= 1e6 else f"{value / 1e3:g}k" if value else "0"


def seed_band(x: np.ndarray, data: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The points to draw one label's seeds at, and their mean and inter-quartile range there.

    ``data`` is (seeds, cycles), NaN where a seed has no value (runs testing every k-th cycle).
    The points are the cycles every seed has a value at: a seed testing every cycle beside one
    testing every 5th would otherwise make the line zigzag between the mean of one seed and of
    both. Where the seeds share no such cycle, every cycle any seed has a value at is drawn,
    averaged over the seeds that have one; cycles without any value are left out, not drawn as gaps.
    """
    shared = ~np.isnan(data).any(0)
    keep = shared if shared.any() else ~np.isnan(data).all(0)
    x, data = x[keep], data[:, keep]
    return x, np.nanmean(data, 0), np.nanpercentile(data, 25, 0), np.nanpercentile(data, 75, 0)


def plot_success_bands(
    curves: Mapping[str, Mapping[str, Sequence[np.ndarray]]],
    path: Path,
    *,
    steps: Mapping[str, Mapping[str, Sequence[float]]] | None = None,
    title: str = "",
    ylabel: str = "test success rate",
    ylim: tuple[float, float] | None = (-0.02, 1.02),
) -> None:
    """Figs. 6-8 analogue: per panel (task), per label (algorithm / ablation), the mean success
    over seeds (line) and the inter-quartile range (band).

    ``curves[panel][label]`` is a list of per-seed arrays indexed by cycle; runs of different
    lengths are cut to the shortest. ``steps[panel][label]``, where given, is the env steps at
    the end of each cycle (a label's seeds share the schedule): the x-axis is then env steps,
    which compares protocols whose cycles differ in size. ``ylim=None`` leaves the y-axis to the
    data (a metric that is not a rate).
    """
    panels = list(curves)
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.4), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        for label, runs in curves[panel].items():
            n = min(len(r) for r in runs)
            data = np.stack([np.asarray(r[:n], dtype=float) for r in runs])
            x = np.asarray(steps[panel][label][:n], dtype=float) if steps is not None else np.arange(1, n + 1)
            x, mean, low, high = seed_band(x, data)
            ax.plot(x, mean, label=f"{label} ({len(runs)} seed{'s' * (len(runs) != 1)})")
            ax.fill_between(x, low, high, alpha=0.25)
        ax.set_title(panel)
        ax.set_xlabel("env steps" if steps is not None else "cycle")
        if steps is not None:
            ax.xaxis.set_major_formatter(FuncFormatter(_thousands))
        ax.set_ylabel(ylabel)
        if ylim is not None:
            ax.set_ylim(*ylim)
        ax.grid(alpha=0.3)
        # below the axes: labels of ablations are long, and the curves need the whole panel
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.2), frameon=False)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")  # the legends lie below the axes
    plt.close(fig)
