"""Figures of the recipes: training curves, the curriculum (Fig. 3; and its analogue for HGG's
goals), GE convergence (Fig. 4), success bands over seeds (Figs. 6-8)."""

from __future__ import annotations

import math
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from recipes.curriculum_history import HGGGoalHistory  # noqa: E402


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


@dataclass(frozen=True)
class GoalLayers:
    """What the layers of a goals figure (:func:`goals_figure`) are called, and their marker sizes."""

    targets: str
    starts: str
    goals: str
    fallback: str
    target_size: float = 30
    start_size: float = 12


#: HERDT's curriculum: one start and one target per track, the goals made along the tracks.
CURRICULUM_LAYERS = GoalLayers("track targets", "track starts", "curriculum goals", "env goals (after hand-over)")
#: HGG: every episode's desired goal and start (many points), the goals taken from the pool.
HGG_LAYERS = GoalLayers(
    "desired goals (the env's)",
    "achieved goals at reset",
    "HGG goals",
    "env goals (none matched from the pool)",
    target_size=10,
    start_size=8,
)


def plot_curriculum(history, path: Path, *, title: str = "curriculum goals", obstacles=()) -> None:
    """Fig. 3 analogue: every curriculum goal handed out, coloured by cycle; the tracks' targets
    in grey (``history``: a :class:`recipes.curriculum_history.CurriculumHistory`). The x-y
    plane of the table, and beside it the height against y where the goals or targets leave
    the table's plane by more than a centimetre (PickAndPlace's and Reach's targets lie in the air).
    The figure is :func:`curriculum_figure`'s; ``obstacles`` (boxes with ``low`` and ``high``
    corners, :class:`~torchrl_herdt.envs.obstacle.ObstacleBox`) are drawn in each plane."""
    fig = curriculum_figure(history, title=title, obstacles=obstacles)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def curriculum_figure(history, *, title: str = "curriculum goals", obstacles=()) -> Figure:
    """The figure :func:`plot_curriculum` saves, left open for the caller (who closes it)."""
    return goals_figure(**_goal_layers_of(history), title=title, obstacles=obstacles)


def plot_hgg_goals(history, path: Path, *, title: str = "HGG goals", obstacles=()) -> None:
    """The Fig. 3 analogue of an HGG run: every goal the pool gave an episode, coloured by cycle,
    over the episodes' desired goals (grey) and starts (``history``: a
    :class:`recipes.curriculum_history.HGGGoalHistory`); laid out as :func:`plot_curriculum`."""
    fig = goals_figure(**_goal_layers_of(history), title=title, obstacles=obstacles)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _goal_layers_of(history) -> dict:
    """:func:`goals_figure`'s layers of a HERDT run's curriculum or an HGG run's goals."""
    if isinstance(history, HGGGoalHistory):
        return dict(
            goals=history.goal,
            cycles=history.cycle,
            targets=history.desired,
            starts=history.initial,
            fallback=~history.from_pool,
            layers=HGG_LAYERS,
        )
    return dict(
        goals=history.goal,
        cycles=history.cycle,
        targets=history.targets,
        starts=history.starts,
        fallback=history.handover,
        layers=CURRICULUM_LAYERS,
    )


def goals_figure(
    goals: np.ndarray,
    cycles: np.ndarray,
    *,
    targets: np.ndarray,
    starts: np.ndarray,
    fallback: np.ndarray,
    layers: GoalLayers,
    title: str,
    obstacles=(),
) -> Figure:
    """Goals ``[E, D]`` handed out, coloured by their ``cycles`` ``[E]``, over ``targets`` and
    ``starts``; the episodes that got the env's goal instead (``fallback`` ``[E]``) as rings. The
    x-y plane, and the height against y beside it where goals or targets leave the plane by
    more than a centimetre; each of ``obstacles`` (a box with ``low`` and ``high`` corners) as a
    hatched rectangle in each plane. Left open for the caller (who closes it)."""
    in_air = goals.shape[1] == 3 and np.ptp(np.concatenate([goals[:, 2], targets[:, 2]])) > 0.01
    axes_pairs = [(0, 1), (1, 2)] if in_air else [(0, 1)]
    fig, axes = plt.subplots(1, len(axes_pairs), figsize=(5.5 * len(axes_pairs), 5), squeeze=False)
    last = max(int(cycles.max()) if cycles.size else 0, 2)
    for ax, pair in zip(axes[0], axes_pairs):
        sc = _draw_goals(
            ax,
            pair,
            goals,
            cycles,
            targets=targets,
            starts=starts,
            fallback=fallback,
            layers=layers,
            obstacles=obstacles,
            last=last,
        )
    _cycle_colorbar(fig, sc, list(axes[0]))
    axes[0][0].legend(loc="best", fontsize=8)
    fig.suptitle(textwrap.fill(title, 48 * len(axes_pairs)), fontsize=9)
    return fig


def _draw_goals(ax, pair, goals, cycles, *, targets, starts, fallback, layers: GoalLayers, obstacles, last: int):
    """One plane (the coordinates ``pair``) of :func:`goals_figure`; returns the goals' scatter."""
    for k, box in enumerate(obstacles):
        low, high = np.asarray(box.low)[list(pair)], np.asarray(box.high)[list(pair)]
        ax.add_patch(
            Rectangle(
                low, *(high - low), facecolor="0.85", edgecolor="0.3", hatch="//", label=None if k else "obstacle"
            )
        )
    ax.scatter(*targets[:, pair].T, c="0.6", s=layers.target_size, marker="s", label=layers.targets)
    ax.scatter(*starts[:, pair].T, c="k", s=layers.start_size, marker="x", label=layers.starts)
    sc = ax.scatter(
        *goals[~fallback][:, pair].T,
        c=cycles[~fallback],
        cmap="coolwarm_r",
        s=8,
        alpha=0.8,
        vmin=1,
        vmax=last,
        label=layers.goals,
    )
    if fallback.any():
        ax.scatter(
            *goals[fallback][:, pair].T,
            facecolors="none",
            edgecolors="0.4",
            s=14,
            linewidths=0.6,
            label=layers.fallback,
        )
    names = "xyz"
    ax.set_xlabel(f"{names[pair[0]]} (m)")
    ax.set_ylabel(f"{names[pair[1]]} (m)")
    ax.set_aspect("equal", adjustable="datalim")
    return sc


def _cycle_colorbar(fig: Figure, scatter, axes) -> None:
    colorbar = fig.colorbar(scatter, ax=axes, label="cycle")
    colorbar.locator = MaxNLocator(integer=True)  # cycles are whole numbers: no tick at cycle 1.5
    colorbar.update_ticks()


def plot_goal_comparison(histories: Mapping, path: Path, *, title: str, obstacles=()) -> None:
    """Where each run's goals went, side by side: :func:`goal_comparison_figure`, saved."""
    fig = goal_comparison_figure(histories, title=title, obstacles=obstacles)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def goal_comparison_figure(histories: Mapping, *, title: str, obstacles=()) -> Figure:
    """One x-y panel per run of ``histories`` (label: a HERDT run's
    :class:`~recipes.curriculum_history.CurriculumHistory` or an HGG run's
    :class:`~recipes.curriculum_history.HGGGoalHistory`), its goals coloured by cycle over its
    targets and the ``obstacles``, as :func:`goals_figure` draws them; and a last panel with each
    run's median shortfall per cycle (the distance from its episodes' goals to the goals the task
    would have set, :meth:`~recipes.curriculum_history.CurriculumHistory.shortfall`), where HER,
    which plays the task's goals, sits at 0. Left open for the caller (who closes it)."""
    if not histories:
        raise ValueError("goal_comparison_figure needs at least one run's goals.")
    n = len(histories)
    fig, axes = plt.subplots(1, n + 1, figsize=(5.0 * (n + 1), 4.8), squeeze=False)
    last = max(max(h.cycles for h in histories.values()), 2)
    scatter = None
    for ax, (label, history) in zip(axes[0], histories.items()):
        scatter = _draw_goals(ax, (0, 1), **_goal_layers_of(history), obstacles=obstacles, last=last)
        ax.set_title(label, fontsize=9)
        ax.legend(loc="best", fontsize=7)
    _cycle_colorbar(fig, scatter, list(axes[0][:n]))
    ax = axes[0][n]
    for label, history in histories.items():
        shortfall = history.shortfall()
        cycles = np.unique(history.cycle)
        medians = [100 * np.median(shortfall[history.cycle == c]) for c in cycles]
        ax.plot(cycles, medians, marker="o", markersize=2, label=label)
    ax.axhline(0.0, color="0.4", linestyle="--", linewidth=1, label="HER (the task's goals)")
    ax.set_xlabel("cycle")
    ax.set_ylabel("goal's shortfall from the task's goal (cm, median)")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.suptitle(textwrap.fill(title, 60 * (n + 1)), fontsize=9)
    return fig


def plot_warmup_convergence(warmup_file: Path, path: Path, *, track: int | None = None) -> None:
    """Fig. 4 (right) analogue from a run's ``warmup.pt``: :func:`warmup_convergence_figure` of
    its ``history`` and ``reached`` (and ``stopped_at``, where the run saved it)."""
    saved = torch.load(warmup_file, weights_only=True)
    fig = warmup_convergence_figure(
        saved["history"], reached=saved.get("reached"), stopped_at=saved.get("stopped_at"), track=track
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)


def warmup_convergence_figure(history, *, reached=None, stopped_at=None, track: int | None = None) -> Figure:
    """The warm-up's convergence: each track's best fitness per generation, and where it stopped.

    Every generation is a marker, so that an evolution that stopped at generation 0 (every
    tree reached its target in the initial population, as in the quick start) still shows
    its points; where all values are equal the y-axis is centred on them. The title says how
    many tracks stopped at which generation and how many trees reach their targets.

    Args:
        history (Tensor or array): ``[K, G + 1]`` best fitness so far of each track, column 0
            the initial population (``WarmupResult.history``).

    Keyword Args:
        reached (Tensor or array, optional): bool ``[K]`` (or ``[M]`` pairs of a goal-conditioned
            tree): the trees' walks reach their targets.
        stopped_at (Tensor or array, optional): ``[K]`` the generation each track stopped at, -1
            for a track that ran every generation (``WarmupResult.stopped_at``); each stop is drawn
            as a star.
        track (int, optional): draw this track only. Defaults to every track and their mean.

    Returns:
        the matplotlib ``Figure`` (the caller saves and closes it).

    Examples:
        >>> import torch
        >>> fig = warmup_convergence_figure(torch.zeros(25, 1), reached=torch.ones(25, dtype=torch.bool),
        ...                                 stopped_at=torch.zeros(25, dtype=torch.long))
        >>> " ".join(fig.axes[0].get_title().split())  # the title is wrapped
        'Warm-up: best fitness per track; 25 tracks stopped at generation 0 (all reached their targets)'
    """
    history = _as_array(history, float)
    if history.ndim != 2 or history.shape[1] == 0:
        raise ValueError(f"history must have shape [tracks, generations + 1], got {history.shape}.")
    history = np.where(np.isfinite(history), history, np.nan)  # an invalid tree's -inf draws nothing
    stopped_at = None if stopped_at is None else _as_array(stopped_at, int)
    reached = None if reached is None else _as_array(reached, bool)
    generations = history.shape[1] - 1
    rows = list(range(len(history))) if track is None else [track]
    x = np.arange(generations + 1)
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    many = len(rows) > 1
    for i, k in enumerate(rows):
        ax.plot(
            x,
            history[k],
            color="tab:blue",
            marker="o",
            markersize=4 if many else 5,
            alpha=0.3 if many else 1.0,
            label="a track" if i == 0 and many else None,
        )
    if many:
        ax.plot(x, np.nanmean(history, 0), color="tab:blue", lw=2, marker="o", markersize=5, label="mean over tracks")
    if stopped_at is not None:
        stops = [
            (int(stopped_at[k]), history[k, int(stopped_at[k])]) for k in rows if 0 <= stopped_at[k] <= generations
        ]
        if stops:
            ax.scatter(*zip(*stops), marker="*", s=110, color="tab:red", zorder=3, label="track stopped (early stop)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    ax.set_xlabel("generation")
    ax.set_ylabel("best fitness")
    # generations are whole numbers; a single generation would otherwise span -0.04..0.04
    ax.set_xlim(-0.5, generations + 0.5)
    if generations < 12:
        ax.set_xticks(x)
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    finite = history[rows][np.isfinite(history[rows])]
    if finite.size and np.ptp(finite) == 0:
        pad = max(abs(float(finite[0])) * 0.1, 0.5)
        ax.set_ylim(float(finite[0]) - pad, float(finite[0]) + pad)
    ax.grid(alpha=0.3)
    what = "best fitness per track" if track is None else f"best fitness of track {track}"
    ax.set_title(
        textwrap.fill(f"Warm-up: {what}; {_warmup_outcome(history, rows, reached, stopped_at)}", 64), fontsize=9
    )
    fig.tight_layout()
    return fig


def _as_array(values, dtype) -> np.ndarray:
    if isinstance(values, torch.Tensor):
        values = values.detach().cpu().numpy()
    return np.asarray(values, dtype=dtype)


def _warmup_outcome(history: np.ndarray, rows: list[int], reached, stopped_at) -> str:
    """The title's account of the warm-up: which generation the tracks stopped at (or how many
    generations ran), and how many trees reach their targets."""
    generations = history.shape[1] - 1
    n = len(rows)
    tracks = f"{n} track{'s' * (n != 1)}"
    if stopped_at is None:  # a run that did not save when its tracks stopped
        stops = f"{tracks}, {generations} generation{'s' * (generations != 1)} after the initial population"
    else:
        at = stopped_at[rows]
        stopped = at[at >= 0]
        span = (
            f"generation {stopped.min()}"
            if stopped.size and stopped.min() == stopped.max()
            else (f"generations {stopped.min()}-{stopped.max()}" if stopped.size else "")
        )
        if stopped.size == n:
            stops = f"{tracks} stopped at {span}" if n > 1 else f"stopped at {span}"
        elif stopped.size:
            stops = (
                f"{stopped.size} of {tracks} stopped at {span}, {n - stopped.size} ran all {generations} generations"
            )
        else:
            stops = (
                f"no track stopped early, all ran {generations} generations"
                if n > 1
                else f"ran all {generations} generations"
            )
    if reached is None:
        return stops
    if len(reached) != len(history):  # a goal-conditioned tree: one row, scored on every pair
        return f"{stops} (its walks reach {int(reached.sum())} of {len(reached)} targets)"
    done = reached[rows]
    if done.all():
        verdict = "all reached their targets" if n > 1 else "reached its target"
    elif not done.any():
        verdict = "none reached its target" if n > 1 else "did not reach its target"
    else:
        verdict = f"{int(done.sum())} of {n} reached their targets"
    return f"{stops} ({verdict})"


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
