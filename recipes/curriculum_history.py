"""The curriculum goals a HERDT run handed out, cycle by cycle: the data of the Fig. 3 analogue.

A training run writes one ``curriculum-<cycle>.pt`` per cycle (the episodes' rows of
:meth:`torchrl_herdt.CurriculumGoalTransform.pop_issued_goals`) beside its ``warmup.pt`` (the
tracks' starts and targets). Publishing a run (``recipes/sweep.py --publish``) keeps all of it in
one small ``curriculum.npz``, so the Fig. 3 analogue and its table redraw from the committed data
(``benchmarks/figures.py``). :func:`read_curriculum` reads either form.

An HGG run (``algo=hgg``) writes the same kind of record of where its goals go: one
``hgg_goals-<cycle>.pt`` per cycle (:func:`save_hgg_goals`, :func:`read_hgg_goals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import ClassVar, TypeVar

import numpy as np
import torch
from omegaconf import OmegaConf

from recipes.config import saved_config

#: The published form of a run's curriculum, in its ``benchmarks/learning`` folder.
FILE = "curriculum.npz"

_Record = TypeVar("_Record", bound="_EpisodeRecord")


class _EpisodeRecord:
    """What a run's records of its episodes' goals share (the frozen dataclasses below): every
    column has one row per training episode, ``cycle`` among them, except the columns of the
    whole run named in ``_RUN_COLUMNS``."""

    #: Columns that describe the run, not its episodes: a cut by cycle keeps them whole.
    _RUN_COLUMNS: ClassVar[tuple[str, ...]] = ()

    @property
    def cycles(self) -> int:
        """The last cycle with episodes (0 when there are none)."""
        return int(self.cycle.max()) if self.cycle.size else 0

    def until(self: _Record, cycle: int) -> _Record:
        """The episodes of cycles ``1..cycle`` (e.g. those a run's ``metrics.csv`` has rows for)."""
        keep = self.cycle <= cycle
        return replace(
            self, **{f.name: getattr(self, f.name)[keep] for f in fields(self) if f.name not in self._RUN_COLUMNS}
        )

    def cycle_blocks(self, rows: int, *, what: str):
        """The blocks of cycles of a summary table, about ``rows`` of them: ``(label, last cycle,
        the block's episodes as a mask)``, the label ``"first-last"`` (``"first"`` for a block of one).

        Raises:
            ValueError: for a record without episodes (``what`` names what it lacks).
        """
        if self.cycles == 0:
            raise ValueError(f"the run handed out no {what}: there is nothing to tabulate.")
        for label, first, last in _cycle_ranges(self.cycles, rows):
            yield label, last, (self.cycle >= first) & (self.cycle <= last)

    def save(self, path: Path) -> None:
        """Writes every column to one compressed ``.npz`` (the published form :func:`read_curriculum`
        and :func:`read_hgg_goals` read back), in the order the dataclass declares them."""
        np.savez_compressed(path, **{f.name: getattr(self, f.name) for f in fields(self)})


def _cycle_ranges(cycles: int, rows: int):
    """Cycles ``1..cycles`` in about ``rows`` blocks: ``(label, first, last)``, the label
    ``"first-last"`` (``"first"`` for a block of one)."""
    block = max(1, math.ceil(cycles / rows))
    for first in range(1, cycles + 1, block):
        last = min(first + block - 1, cycles)
        yield (f"{first}-{last}" if last > first else f"{first}"), first, last


def _read_published(path: Path) -> dict[str, np.ndarray]:
    """The columns of a record :meth:`_EpisodeRecord.save` wrote, by name."""
    with np.load(path) as saved:
        return {name: saved[name] for name in saved.files}


@dataclass(frozen=True)
class CurriculumHistory(_EpisodeRecord):
    """Every training episode's curriculum row, in the order the episodes were reset.

    ``cycle``, ``track``, ``q`` (the critic's Q at the goal, Eq. 7; NaN on hand-over or without
    feedback), ``factor`` (Eq. 7's step factor) and ``handover`` (the track was done and the
    env's own goal was used) are ``[E]``; ``goal`` and ``point`` (the track's point the goal
    was made from; they differ under ``herdt.anchor=episode``) are ``[E, D]``; ``starts`` and
    ``targets`` are the tracks' ``[K, D]`` ends (Sect. 3.3).
    """

    cycle: np.ndarray
    track: np.ndarray
    goal: np.ndarray
    point: np.ndarray
    q: np.ndarray
    factor: np.ndarray
    handover: np.ndarray
    starts: np.ndarray
    targets: np.ndarray

    _RUN_COLUMNS: ClassVar[tuple[str, ...]] = ("starts", "targets")

    @property
    def on_own_goals(self) -> np.ndarray:
        """``[E]``: the episode played a curriculum goal (not the env's, after its track's hand-over)."""
        return ~self.handover

    def shortfall(self) -> np.ndarray:
        """``[E]``: how far short of the goal the task itself would have set each episode's goal
        stopped (m): from a curriculum goal to its track's target, 0 after the hand-over."""
        return np.where(self.handover, 0.0, np.linalg.norm(self.goal - self.targets[self.track], axis=-1))

    def summary_table(self, *, rows: int = 8) -> str:
        """The Fig. 3 analogue's table: per block of cycles (about ``rows`` blocks), the share of
        episodes on curriculum goals, the tracks handed over by the block's end, the critic's Q
        and Eq. 7's factor at the curriculum goals, and how far along its track each goal was:
        the distance from the track's point to the track's target (under ``anchor=episode``
        the goal itself sits elsewhere, at the episode's start plus the track's progress)."""
        lines = [
            "| cycles | episodes | on curriculum goals | tracks handed over (by the block's end) | "
            "critic Q at the goals (mean) | Eq. 7 factor (mean) | track's point to its target (cm, mean) |",
            "|---|---|---|---|---|---|---|",
        ]
        to_target = 100 * np.linalg.norm(self.point - self.targets[self.track], axis=-1)
        for cycles, last, here in self.cycle_blocks(rows, what="curriculum goals"):
            on_curriculum = here & ~self.handover
            handed = len(np.unique(self.track[(self.cycle <= last) & self.handover]))
            cells = [
                _statistic_or_dash(a[on_curriculum], d, np.mean)
                for a, d in ((self.q, 2), (self.factor, 2), (to_target, 1))
            ]
            share = on_curriculum.sum() / max(here.sum(), 1)
            lines.append(
                f"| {cycles} | {int(here.sum())} | {share:.2f} | {handed} of {len(self.starts)} | {' | '.join(cells)} |"
            )
        return "\n".join(lines) + "\n"


def _statistic_or_dash(values: np.ndarray, digits: int, statistic) -> str:
    """A table cell: ``statistic`` (``np.mean``, ``np.median``) of the values that are not NaN,
    "-" where there are none."""
    values = values[~np.isnan(values)]
    return f"{statistic(values):.{digits}f}" if values.size else "-"


def _unrecorded_points(run_dir: Path):
    """How to read the track points of rows recorded before the curriculum logged them
    (2026-12-18): as their goals, which they were unless the run anchored its goals to the
    episodes (then they are unknown: NaN, and the table says "-")."""
    config = run_dir / "config.yaml"
    anchored = (
        config.is_file() and saved_config(OmegaConf.to_container(OmegaConf.load(config))).herdt.anchor == "episode"
    )
    return (lambda goal: np.full_like(goal, np.nan)) if anchored else (lambda goal: goal)


def read_curriculum(run_dir: Path) -> CurriculumHistory | None:
    """The curriculum of a run folder or a published one; ``None`` for a run without one (HER)."""
    run_dir = Path(run_dir)
    if (run_dir / FILE).is_file():
        column = _read_published(run_dir / FILE)
        if "point" not in column:
            column["point"] = _unrecorded_points(run_dir)(column["goal"])
        return CurriculumHistory(**column)
    files = sorted(run_dir.glob("curriculum-*.pt"))
    if not files:
        return None
    if not (run_dir / "warmup.pt").is_file():
        raise FileNotFoundError(f"{run_dir} has curriculum files but no warmup.pt (the tracks' starts and targets).")
    warm = torch.load(run_dir / "warmup.pt", weights_only=True)
    per_cycle = [torch.load(f, weights_only=True) for f in files]
    # episode indices only grow; a resume by the recipe before 2026-12-18 logged one stale row
    # (episode 0, handed out by the curriculum before the checkpoint restored it) in its first
    # cycle: keep each file's rows past the episodes of the files before it
    last = -1
    for i, rows in enumerate(per_cycle):
        fresh = rows["episode"] > last
        if rows["episode"].numel():
            last = max(last, int(rows["episode"].max()))
        per_cycle[i] = {key: value[fresh] for key, value in rows.items()}
    if not all("point" in rows for rows in per_cycle):  # a run resumed across the change has both kinds
        unrecorded = _unrecorded_points(run_dir)
        for rows in per_cycle:
            rows.setdefault("point", torch.from_numpy(unrecorded(rows["goal"].numpy())))
    cycle = [np.full(len(rows["track"]), int(f.stem.split("-")[1])) for f, rows in zip(files, per_cycle)]
    column = {
        key: torch.cat([rows[key] for rows in per_cycle]).numpy()
        for key in ("track", "goal", "point", "q", "factor", "handover")
    }
    return CurriculumHistory(
        cycle=np.concatenate(cycle), **column, starts=warm["starts"].numpy(), targets=warm["targets"].numpy()
    )


# --------------------------------------------------------------------------- HGG's goals
#: An HGG run's goals of one cycle, in its run folder (``cycle`` counted from 1).
HGG_GOALS_FILE = "hgg_goals-{cycle:05d}.pt"
#: All of them in one file, as ``recipes/sweep.py --publish`` commits an HGG run's goals.
HGG_FILE = "hgg_goals.npz"


@dataclass(frozen=True)
class HGGGoalHistory(_EpisodeRecord):
    """Every training episode's goal under ``algo=hgg``, in the order the episodes were reset:
    the data of an HGG run's Fig. 3 analogue.

    ``cycle`` and ``from_pool`` (the goal came from the achieved-goal pool; ``False``: the pool
    had nothing to offer, the env's own goal was handed out) are ``[E]``; ``goal`` (what the
    episode pursued), ``desired`` (the env's goal it was matched against) and ``initial`` (the
    achieved goal at the episode's reset) are ``[E, D]``.
    """

    cycle: np.ndarray
    goal: np.ndarray
    desired: np.ndarray
    initial: np.ndarray
    from_pool: np.ndarray

    @property
    def on_own_goals(self) -> np.ndarray:
        """``[E]``: the episode played a goal matched from the pool (not the env's)."""
        return self.from_pool

    def shortfall(self) -> np.ndarray:
        """``[E]``: how far short of the env's desired goal each episode's goal stopped (m): from
        a pool goal to the desired goal it was matched against, 0 where the env's goal was played."""
        return np.where(self.from_pool, np.linalg.norm(self.goal - self.desired, axis=-1), 0.0)

    def summary_table(self, *, rows: int = 8) -> str:
        """The Fig. 3 analogue's table of an HGG run: per block of cycles (about ``rows`` blocks),

        * ``episodes``: the block's training episodes;
        * ``goals from the pool``: the share of them whose goal HGG matched from the pool of
          achieved-goal trajectories; the rest pursued the env's desired goal (with the
          threshold-sized noise while the pool was empty, as is where the matching left the
          episode without a trajectory);
        * ``pool goal to desired goal``: the median distance from a pool goal to the desired goal
          of its episode, how far short of the env's goal HGG's goal stops (it shrinks as the
          pool reaches further);
        * ``pool goal from start``: the median distance from a pool goal to the episode's initial
          achieved goal, how far HGG asks the episode to go;
        * ``start to desired goal``: the median distance from the initial achieved goal to the
          desired goal over all the block's episodes, the way there is to go (the scale of the
          two columns before it).

        The distances are in cm (goal coordinates in metres); "-" where the block took no goal
        from the pool.

        Raises:
            ValueError: for a record without episodes.

        Examples:
            >>> import numpy as np
            >>> history = HGGGoalHistory(
            ...     cycle=np.array([1, 2]),
            ...     goal=np.array([[0.1, 0.0], [0.3, 0.0]]),
            ...     desired=np.array([[0.1, 0.01], [0.5, 0.0]]),
            ...     initial=np.zeros((2, 2)),
            ...     from_pool=np.array([False, True]),
            ... )
            >>> print(history.summary_table().splitlines()[-1])
            | 2 | 1 | 1.00 | 20.0 | 30.0 | 50.0 |
        """
        lines = [
            "| cycles | episodes | goals from the pool | pool goal to desired goal (cm, median) | "
            "pool goal from start (cm, median) | start to desired goal (cm, median) |",
            "|---|---|---|---|---|---|",
        ]
        to_desired = 100 * np.linalg.norm(self.goal - self.desired, axis=-1)
        from_start = 100 * np.linalg.norm(self.goal - self.initial, axis=-1)
        start_to_desired = 100 * np.linalg.norm(self.desired - self.initial, axis=-1)
        for cycles, _, here in self.cycle_blocks(rows, what="HGG goals"):
            pooled = here & self.from_pool
            cells = [
                _statistic_or_dash(to_desired[pooled], 1, np.median),
                _statistic_or_dash(from_start[pooled], 1, np.median),
                _statistic_or_dash(start_to_desired[here], 1, np.median),
            ]
            share = pooled.sum() / max(here.sum(), 1)
            lines.append(f"| {cycles} | {int(here.sum())} | {share:.2f} | {' | '.join(cells)} |")
        return "\n".join(lines) + "\n"


def save_hgg_goals(run_dir: Path, cycle: int, plan) -> None:
    """Writes the goals HGG planned for a cycle's episodes (a ``TensorDict`` of batch ``[N]``
    with ``goal``, ``desired_goal``, ``initial_achieved_goal`` and ``trajectory``, the pool's
    trajectory each goal came from, ``-1`` for none); :func:`read_hgg_goals` reads them back."""
    torch.save(plan.to_dict(), Path(run_dir) / HGG_GOALS_FILE.format(cycle=cycle))


def read_hgg_goals(run_dir: Path) -> HGGGoalHistory | None:
    """The goals an HGG run handed out, cycle by cycle, from a run folder or a published one;
    ``None`` for a folder without any."""
    if (Path(run_dir) / HGG_FILE).is_file():
        return HGGGoalHistory(**_read_published(Path(run_dir) / HGG_FILE))
    files = sorted(Path(run_dir).glob(HGG_GOALS_FILE.replace("{cycle:05d}", "*")))
    if not files:
        return None
    per_cycle = [torch.load(f, weights_only=True) for f in files]
    cycle = [np.full(len(rows["trajectory"]), int(f.stem.split("-")[1])) for f, rows in zip(files, per_cycle)]

    def column(key: str) -> np.ndarray:
        return torch.cat([rows[key] for rows in per_cycle]).numpy()

    return HGGGoalHistory(
        cycle=np.concatenate(cycle),
        goal=column("goal"),
        desired=column("desired_goal"),
        initial=column("initial_achieved_goal"),
        from_pool=column("trajectory") >= 0,
    )


def shortfall_table(histories: dict[str, CurriculumHistory | HGGGoalHistory], *, rows: int = 8) -> str:
    """Where each run's goals went, side by side: per block of cycles (about ``rows`` blocks of
    the longest run), each run's share of episodes on its own goals (HERDT's curriculum, HGG's
    pool) and the median :meth:`~CurriculumHistory.shortfall` of its episodes, in cm (0 for an
    episode on the env's goal, as HER's every episode). ``histories``: the runs' records by label.

    Raises:
        ValueError: without runs, or where no run has episodes.

    Examples:
        >>> import numpy as np
        >>> hgg = HGGGoalHistory(
        ...     cycle=np.array([1, 2]),
        ...     goal=np.array([[0.1, 0.0], [0.3, 0.0]]),
        ...     desired=np.array([[0.1, 0.01], [0.5, 0.0]]),
        ...     initial=np.zeros((2, 2)),
        ...     from_pool=np.array([False, True]),
        ... )
        >>> print(shortfall_table({"HGG": hgg}).splitlines()[-1])
        | 2 | 1.00 | 20.0 |
    """
    if not histories:
        raise ValueError("shortfall_table needs at least one run's goals.")
    cycles = max(h.cycles for h in histories.values())
    if cycles == 0:
        raise ValueError("none of the runs handed out goals: there is nothing to tabulate.")
    header = " | ".join(f"{label}: on its own goals | {label}: shortfall (cm, median)" for label in histories)
    lines = [f"| cycles | {header} |", "|---|" + "---|---|" * len(histories)]
    shortfalls = {label: history.shortfall() for label, history in histories.items()}
    for label, first, last in _cycle_ranges(cycles, rows):
        cells = []
        for run, history in histories.items():
            here = (history.cycle >= first) & (history.cycle <= last)
            if not here.any():
                cells += ["-", "-"]
                continue
            cells.append(f"{history.on_own_goals[here].mean():.2f}")
            cells.append(f"{100 * np.median(shortfalls[run][here]):.1f}")
        lines.append(f"| {label} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"
