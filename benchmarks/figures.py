"""Every learning figure of ``benchmarks/RESULTS.md`` and its study pages, regenerated from the committed run data.

Each entry of :data:`FIGURES` is one figure (``benchmarks/figures/<name>.png``) and its table
(``<name>.md``): either the folders of ``benchmarks/learning`` whose runs it compares and the
selection ``recipes/sweep.py`` makes among them (:class:`Figure`), or the goals one HERDT or HGG
run handed out, the Fig. 3 analogue (:class:`CurriculumFigure`), or those of several runs side by side
(:class:`GoalComparisonFigure`); or a table alone, the leading
indicators of runs at equal env steps (:class:`IndicatorTable`); or the paper's table over seeds and
its Fig. 6 analogue (:class:`PaperTable`). The study pages
(``benchmarks/studies/*.md``) name the entry under each figure; this file is the one place that
says what a figure is drawn from.

Usage::

    python benchmarks/figures.py                         # every figure and table
    python benchmarks/figures.py push_interval_clip      # some of them
    python benchmarks/figures.py --list                  # the names and what each compares

The figures of the single-worker runs of 2026-12-13 to 2026-12-15 are not here: their run folders
were not kept (``benchmarks/studies/methods.md``, "Where the data and the figures live").
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path
from typing import ClassVar, Optional, Sequence, Union

from recipes import plots, sweep
from recipes.curriculum_history import HGGGoalHistory, read_curriculum, read_hgg_goals, shortfall_table
from recipes.run_folder import read_config
from torchrl_herdt.envs import get_task

BENCHMARKS = Path(__file__).resolve().parent
LEARNING = BENCHMARKS / "learning"
FIGURE_DIR = BENCHMARKS / "figures"

# the labels of the interval Push arms (sweep.discover_runs names a run by what varies in its panel)
_PACED_INTERVAL = "herdt-workers8,herdt.anchor=episode,herdt.q_scale=10.0"


@dataclass(frozen=True)
class Figure:
    """One figure and its table: ``roots`` are folders of ``benchmarks/learning``; the rest are
    :func:`recipes.sweep.aggregate`'s selection (``None``: everything the roots hold)."""

    roots: tuple[str, ...]
    what: str
    tasks: Optional[tuple[str, ...]] = None
    goals: Optional[tuple[str, ...]] = None
    seeds: Optional[tuple[int, ...]] = None
    labels: Optional[tuple[str, ...]] = None
    metric: str = "success_rate"
    #: the table's test success: ``success_rate_retest`` where the runs were retested (recipes/retest.py)
    success: str = "success_rate"
    #: the test-success rates the table gives cycles and env steps to
    levels: tuple[float, ...] = sweep.LEVELS
    #: what :meth:`draw` writes (RESULTS.md or a study page shows the first)
    files: ClassVar[tuple[str, ...]] = (".png", ".md")

    def showing(self, metric: str, what: str) -> "Figure":
        """The same runs through another ``metrics.csv`` column (e.g. a leading indicator)."""
        return replace(self, metric=metric, what=what)

    def draw(self, name: str, *, learning: Path = LEARNING, out: Path = FIGURE_DIR) -> str:
        """Writes ``out/<name>.png`` and ``out/<name>.md``; returns the table."""
        return sweep.aggregate(
            [learning / r for r in self.roots],
            out=out,
            name=name,
            metric=self.metric,
            success=self.success,
            labels=self.labels,
            seeds=self.seeds,
            tasks=self.tasks,
            goals=self.goals,
            levels=self.levels,
        )


@dataclass(frozen=True)
class CurriculumFigure:
    """Fig. 3 analogue: the goals one run handed out and the table of their pace. ``run`` is a
    folder of ``benchmarks/learning`` published by ``recipes/sweep.py --publish``: a HERDT run's
    curriculum (``curriculum.npz``; :func:`recipes.plots.plot_curriculum`,
    :meth:`~recipes.curriculum_history.CurriculumHistory.summary_table`) or an HGG run's goals
    (``hgg_goals.npz``; :func:`recipes.plots.plot_hgg_goals`,
    :meth:`~recipes.curriculum_history.HGGGoalHistory.summary_table`). The obstacle boxes of the
    run's scene (``goal_distribution=obstacle``) are drawn under the goals."""

    run: str
    what: str
    #: what :meth:`draw` writes (RESULTS.md or a study page shows the first)
    files: ClassVar[tuple[str, ...]] = (".png", ".md")

    @property
    def roots(self) -> tuple[str, ...]:
        return (str(Path(self.run).parent),)

    def draw(self, name: str, *, learning: Path = LEARNING, out: Path = FIGURE_DIR) -> str:
        """Writes ``out/<name>.png`` and ``out/<name>.md``; returns the table."""
        run_dir = learning / self.run
        history = _read_goals(run_dir)
        plot = plots.plot_hgg_goals if isinstance(history, HGGGoalHistory) else plots.plot_curriculum
        cfg = read_config(run_dir)
        out.mkdir(parents=True, exist_ok=True)
        plot(
            history,
            out / f"{name}.png",
            title=self.what,
            obstacles=get_task(cfg.task).obstacles_of(cfg.goal_distribution),
        )
        table = history.summary_table()
        (out / f"{name}.md").write_text(table)
        return table


def _read_goals(run_dir: Path):
    """A published run's goals: its curriculum (HERDT) or its HGG goals."""
    history = read_curriculum(run_dir)
    if history is None:
        history = read_hgg_goals(run_dir)
    if history is None:
        raise FileNotFoundError(
            f"{run_dir} holds neither a curriculum nor HGG goals (publish the run with recipes/sweep.py --publish)."
        )
    return history


@dataclass(frozen=True)
class GoalComparisonFigure:
    """Where the goals of several runs of one scene went (e.g. HGG and HERDT on obstacle Push, HER
    being the task's own goals): each run's goals over its targets and the scene's obstacle boxes,
    and their median shortfall from the task's goals per cycle
    (:func:`recipes.plots.plot_goal_comparison`), with the table of it per block of cycles
    (:func:`recipes.curriculum_history.shortfall_table`). ``runs`` are published folders of
    ``benchmarks/learning``, ``labels`` their names in the figure (one per run)."""

    runs: tuple[str, ...]
    labels: tuple[str, ...]
    what: str
    #: what :meth:`draw` writes (RESULTS.md or a study page shows the first)
    files: ClassVar[tuple[str, ...]] = (".png", ".md")

    def __post_init__(self) -> None:
        if len(self.runs) != len(self.labels) or not self.runs:
            raise ValueError(f"a goal comparison needs one label per run, got {len(self.labels)} for {len(self.runs)}.")

    @property
    def roots(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(str(Path(run).parent) for run in self.runs))

    def draw(self, name: str, *, learning: Path = LEARNING, out: Path = FIGURE_DIR) -> str:
        """Writes ``out/<name>.png`` and ``out/<name>.md``; returns the table."""
        histories = {label: _read_goals(learning / run) for label, run in zip(self.labels, self.runs)}
        scenes = {(cfg.task, cfg.goal_distribution) for cfg in (read_config(learning / run) for run in self.runs)}
        if len(scenes) != 1:
            raise ValueError(
                f"the runs of a goal comparison share one task and goal distribution, got {sorted(scenes)}."
            )
        ((task, goal_distribution),) = scenes
        out.mkdir(parents=True, exist_ok=True)
        plots.plot_goal_comparison(
            histories, out / f"{name}.png", title=self.what, obstacles=get_task(task).obstacles_of(goal_distribution)
        )
        table = shortfall_table(histories)
        (out / f"{name}.md").write_text(table)
        return table


@dataclass(frozen=True)
class IndicatorTable:
    """A table, no figure: the leading indicators and test success of the runs of ``roots`` at the
    env steps ``at`` (:func:`recipes.sweep.indicator_table`), so that protocols whose cycles differ
    in length compare at equal env steps."""

    roots: tuple[str, ...]
    what: str
    at: tuple[int, ...]
    labels: Optional[tuple[str, ...]] = None
    seeds: Optional[tuple[int, ...]] = None
    goals: Optional[tuple[str, ...]] = None
    window: int = 50_000
    #: what :meth:`draw` writes (RESULTS.md or a study page links the first)
    files: ClassVar[tuple[str, ...]] = (".md",)

    def draw(self, name: str, *, learning: Path = LEARNING, out: Path = FIGURE_DIR) -> str:
        """Writes ``out/<name>.md``; returns the table."""
        return sweep.indicator_table(
            [learning / r for r in self.roots],
            at=self.at,
            window=self.window,
            out=out,
            name=name,
            labels=self.labels,
            seeds=self.seeds,
            goals=self.goals,
        )


@dataclass(frozen=True)
class PaperTable:
    """The paper's table at the paper's scale (:func:`recipes.sweep.paper_table`): per task, the arms'
    cycles and env steps to each test-success level, the paper's claims as ratios with bootstrap
    intervals and a verdict, the IQM over cycles; and the Fig. 6 analogue over all seeds. A root
    not published yet (a rerun under way) is left out, and the table says so."""

    roots: tuple[str, ...]
    what: str
    arms: tuple[str, ...]
    #: the table's test success: the 100-episode retests where a run has them (recipes/retest.py)
    success: str = sweep.RETEST_COLUMN
    levels: tuple[float, ...] = sweep.PAPER_TABLE_LEVELS
    #: what :meth:`draw` writes (a study page links the first)
    files: ClassVar[tuple[str, ...]] = (".md", ".png")

    def draw(self, name: str, *, learning: Path = LEARNING, out: Path = FIGURE_DIR) -> str:
        """Writes ``out/<name>.md`` and ``out/<name>.png``; returns the table."""
        published = [r for r in self.roots if any((learning / r).glob("*/config.yaml"))]
        pending = [r for r in self.roots if r not in published]
        notes = (
            [f"Not published yet (left out): {', '.join(f'`benchmarks/learning/{r}`' for r in pending)}."]
            if pending
            else []
        )
        return sweep.paper_table(
            [learning / r for r in published],
            out=out,
            name=name,
            arms=self.arms,
            success=self.success,
            levels=self.levels,
            notes=notes,
        )


_INTERVAL_WORKERS = Figure(("push-interval-workers",), "HER (2 seeds) and unpaced HERDT, interval goals")
_INTERVAL_CLIP = Figure(
    ("push-interval-workers", "push-interval-levers", "push-paced"),
    "HER at clip 5 and 100, paced HERDT, interval goals",
    goals=("interval",),
    labels=("her-workers8", "her-workers8-clip100", _PACED_INTERVAL),
)
_MOVED = "moved_5cm", "the same, share of episodes moving the object >= 5 cm"
_AUTHORS = "single-bufferfeed-xavier-bootclip-energy"  # the protocol name of preset=<Task> (the authors' settings)
_LEVERS = Figure(
    ("push-standard-levers",),
    "lever study, FetchPush standard goals: the paper's single worker, with the authors' settings or some of them, the workers protocol (+ buffer feed)",
    labels=(
        "her-single",
        f"her-{_AUTHORS}",
        "her-single-bufferfeed-energy",
        "her-single-energy",
        "her-single-xavier",
        "her-single-bufferfeed",
        "her-single-bootclip",
        "her-workers8",
        "her-workers8-bufferfeed",
        "her-workers8-bufferfeed-xavier-bootclip-energy",
    ),
    levels=(0.5, 0.8, 0.9),
)
_INTERVAL_REFERENCE = Figure(
    ("push-interval-reference", "push-interval-levers"),
    "HER, interval goals: the single-worker protocol with the authors' settings against the workers protocol at clip 100",
    goals=("interval",),
    labels=("her-workers8-clip100", f"her-{_AUTHORS}"),
)

_PUSH_REFERENCE = Figure(
    ("push-interval-reference",),
    "HER vs HERDT, interval goals, the single-worker protocol with the authors' settings",
    labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
    levels=(0.5, 0.8, 0.9),  # both plateau at ~0.75-0.9 on 100 episodes: the first 0.9 is a touch of the line
)

_SLIDE_REFERENCE = Figure(
    ("slide-interval-reference",),
    "FetchSlide, HER vs HERDT, interval goals, the single-worker protocol with the authors' settings",
    labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
    levels=(0.2, 0.3, 0.5),  # neither gets near 0.9 in the preset's 100 cycles
)

_PNP_REFERENCE = Figure(
    ("pnp-interval-reference",),
    "FetchPickAndPlace, HER vs HERDT, interval goals, the single-worker protocol with the authors' settings",
    labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
)

FIGURES: dict[str, Union[Figure, CurriculumFigure, GoalComparisonFigure, IndicatorTable, PaperTable]] = {
    # Learning the object tasks (#11): FetchPush, standard goals
    "push_standard_levers": _LEVERS,
    "push_standard_levers_moved": _LEVERS.showing(*_MOVED),
    "push_standard_levers_indicators": IndicatorTable(
        _LEVERS.roots,
        "the lever study's leading indicators and test success at equal env steps",
        at=(100_000, 150_000, 200_000, 300_000, 400_000, 500_000),
        labels=_LEVERS.labels,
    ),
    "push_standard_target60": Figure(
        ("wall-alone", "wall-alone-single"),
        "the 60-minute target: 3 seeds per protocol, each alone on the 2 cores (the workers protocol, and the single worker "
        "with the authors' settings collecting in its own process)",
    ),
    "push_standard_sb3_peer": Figure(("wall-alone", "sb3"), "the recipe's 3 seeds against SB3 DDPG + HerReplayBuffer"),
    # FetchPush, interval goals
    "push_interval_workers": _INTERVAL_WORKERS,
    "push_interval_workers_moved": _INTERVAL_WORKERS.showing(*_MOVED),
    "push_interval_clip": _INTERVAL_CLIP,
    "push_interval_clip_towards": _INTERVAL_CLIP.showing(
        "towards_goal_cm", "the same, the object's displacement towards the goal"
    ),
    "push_interval_clip100_her_vs_herdt": Figure(
        ("push-interval-levers", "push-interval-clip100"),
        "HER and paced HERDT at clip 100, workers protocol, interval goals",
        goals=("interval",),
        labels=("her-workers8-clip100", "herdt-workers8-clip100"),
    ),
    "push_interval_reference": _INTERVAL_REFERENCE,
    "push_interval_reference_towards": _INTERVAL_REFERENCE.showing(
        "towards_goal_cm", "the same, the object's displacement towards the goal"
    ),
    "push_interval_reference_switches": Figure(
        ("push-interval-reference",),
        "HER, interval goals, single worker, seed 0: the authors' four settings against some of them",
        seeds=(0,),
        labels=(
            f"her-{_AUTHORS}",
            "her-single-bufferfeed-energy",
            "her-single-xavier-bootclip-energy",
            "her-single-bufferfeed",
        ),
    ),
    # HER vs HERDT under the reference protocol (#12)
    "push_interval_reference_her_vs_herdt": _PUSH_REFERENCE,
    "push_interval_reference_her_vs_herdt_retest": replace(
        _PUSH_REFERENCE,
        metric=sweep.RETEST_COLUMN,
        success=sweep.RETEST_COLUMN,
        what="the same, the cycles that tested >= 0.7 (HER seed 2: >= 0.5) on 20 episodes retested on 100 (recipes/retest.py)",
    ),
    "push_interval_reference_feedback": Figure(
        ("push-interval-reference", "push-interval-reference-feedback"),
        "Fig. 8 analogue: HERDT with and without the feedback (Eq. 7), against HER, the authors' settings",
        labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS},herdt.feedback=True", f"herdt-{_AUTHORS},herdt.feedback=False"),
    ),
    "push_interval_reference_n": Figure(
        ("push-interval-reference", "push-interval-reference-n"),
        "Fig. 7 analogue: HERDT with n = 1, 2, 3 recursive goals, against HER, the authors' settings",
        seeds=(0, 1),
        labels=(f"her-{_AUTHORS}", *(f"herdt-{_AUTHORS},herdt.n_recursive={n}" for n in (1, 2, 3))),
    ),
    "curriculum_push_interval_reference_nofeedback_seed0": CurriculumFigure(
        f"push-interval-reference-feedback/FetchPush-interval-herdt,feedback=False-{_AUTHORS}-seed0",
        "FetchPush interval, HERDT without feedback (the authors' code's pace), the authors' settings, seed 0",
    ),
    "curriculum_push_interval_reference_seed0": CurriculumFigure(
        f"push-interval-reference/FetchPush-interval-herdt-{_AUTHORS}-seed0",
        "FetchPush interval, HERDT (recipe defaults), the authors' settings, seed 0",
    ),
    "slide_interval_reference_her_vs_herdt": _SLIDE_REFERENCE,
    "slide_interval_reference_her_vs_herdt_retest": replace(
        _SLIDE_REFERENCE,
        metric=sweep.RETEST_COLUMN,
        success=sweep.RETEST_COLUMN,
        what="the same, the cycles that tested >= 0.3 on 20 episodes retested on 100 (recipes/retest.py)",
    ),
    # the paper's Slide budget: seeds of the paper table continued to 300 cycles (its HER's convergence)
    "slide_interval_300": Figure(
        ("paper-table",),
        "FetchSlide, HER vs HERDT continued to the paper's 300 cycles, the authors' settings, interval goals "
        "(the seeds that have them)",
        tasks=("FetchSlide",),
        seeds=(2,),
        labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
        levels=(0.2, 0.3, 0.5, 0.8),
        success=sweep.RETEST_COLUMN,
    ),
    "reach_interval_reference_her_vs_herdt": Figure(
        ("reach-interval-reference",),
        "FetchReach, HER vs HERDT, interval goals, the single-worker protocol with the authors' settings",
        labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
    ),
    "pnp_interval_reference_her_vs_herdt": _PNP_REFERENCE,
    "pnp_interval_reference_towards": _PNP_REFERENCE.showing(
        "towards_goal_cm", "the same, the object's displacement towards the goal"
    ),
    "curriculum_pnp_interval_reference_seed0": CurriculumFigure(
        f"pnp-interval-reference/FetchPickAndPlace-interval-herdt-{_AUTHORS}-seed0",
        "FetchPickAndPlace interval, HERDT (recipe defaults), the authors' settings, seed 0",
    ),
    # Fig. 6 analogue: every task run under the authors' settings, a panel per task
    "fig6_reference": Figure(
        ("reach-interval-reference", "push-interval-reference", "slide-interval-reference", "pnp-interval-reference"),
        "Fig. 6 analogue: HER vs HERDT under the authors' settings, interval goals, a panel per task",
        labels=(f"her-{_AUTHORS}", f"herdt-{_AUTHORS}"),
    ),
    # the paper's table at the paper's scale: 10 seeds of Push and Reach (seeds 3-9 in paper-table), the ablations
    "paper_table": PaperTable(
        (
            "push-interval-reference",
            "reach-interval-reference",
            "paper-table",
            "slide-interval-reference",
            "pnp-interval-reference",
            "push-interval-reference-feedback",
            "push-interval-reference-n",
        ),
        "the paper's table per task over all seeds, the authors' settings, interval goals: levels, HER / HERDT and the "
        "ablations / HERDT with bootstrap intervals and verdicts, IQM; the Fig. 6 analogue",
        arms=(
            f"her-{_AUTHORS}",
            f"herdt-{_AUTHORS}",
            f"herdt,feedback=False-{_AUTHORS}",
            *(f"herdt,n_recursive={n}-{_AUTHORS}" for n in (2, 3)),
        ),
    ),
    "curriculum_slide_interval_reference_seed0": CurriculumFigure(
        f"slide-interval-reference/FetchSlide-interval-herdt-{_AUTHORS}-seed0",
        "FetchSlide interval, HERDT (recipe defaults), the authors' settings, seed 0",
    ),
    # HER vs HERDT under the workers protocol (#12)
    "push_standard_her_vs_herdt": Figure(
        ("wall-alone", "push-standard-workers-herdt", "push-paced"),
        "HER (3 seeds) against the HERDT variants, standard goals",
        goals=("standard",),
    ),
    "push_workers_her_vs_herdt": Figure(
        ("wall-alone", "push-standard-workers-herdt", "push-interval-workers", "push-paced"),
        "HER and HERDT on both goal distributions (clip 5)",
    ),
    "reach_interval_workers": Figure(
        ("reach-interval-workers",), "FetchReach, interval goals: HER vs paced HERDT, 3 seeds"
    ),
    # Fig. 3 analogues: one HERDT run's curriculum goals each, and the table of its pace
    "curriculum_push_interval_workers_seed0": CurriculumFigure(
        "push-interval-workers/FetchPush-interval-herdt-workers8-seed0",
        "FetchPush interval, HERDT (q_scale 50), workers protocol, seed 0",
    ),
    "curriculum_push_interval_paced_seed0": CurriculumFigure(
        "push-paced/FetchPush-interval-herdt,q_scale=10.0,anchor=episode-workers8-seed0",
        "FetchPush interval, paced HERDT (q_scale 10, anchor episode), seed 0",
    ),
    "curriculum_push_interval_clip100_seed0": CurriculumFigure(
        "push-interval-clip100/FetchPush-interval-herdt,q_scale=10.0,anchor=episode-workers8-clip100-seed0",
        "FetchPush interval, paced HERDT, clip 100, seed 0",
    ),
    "curriculum_push_standard_paced_seed0": CurriculumFigure(
        "push-paced/FetchPush-standard-herdt,q_scale=10.0-workers8-seed0",
        "FetchPush standard, paced HERDT (q_scale 10), seed 0",
    ),
    "curriculum_reach_interval_workers_seed0": CurriculumFigure(
        "reach-interval-workers/FetchReach-interval-herdt,q_scale=10.0-workers8-seed0",
        "FetchReach interval, paced HERDT (q_scale 10), seed 0",
    ),
    # where the rounds are played (scale-out)
    "push_collectors": Figure(
        ("wall-alone", "collectors"), "FetchPush: single, multiprocess and async collection", tasks=("FetchPush",)
    ),
    "reach_collectors": Figure(
        ("collectors",), "FetchReach: single, multiprocess, distributed and async collection", tasks=("FetchReach",)
    ),
}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", help="figures to draw (default: all)")
    parser.add_argument("--list", action="store_true", help="list the figures and what each compares")
    parser.add_argument("--out", type=Path, default=FIGURE_DIR, help="folder for the figures and tables")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in FIGURES]
    if unknown:
        parser.error(f"unknown figure {unknown[0]!r}; choose from {', '.join(FIGURES)}.")
    if args.list:
        for name, figure in FIGURES.items():
            print(f"{name}: {figure.what} ({', '.join(figure.roots)})")
        return
    for name in args.names or FIGURES:
        figure = FIGURES[name]
        figure.draw(name, out=args.out)
        print(args.out / f"{name}{figure.files[0]}")


if __name__ == "__main__":
    main()
