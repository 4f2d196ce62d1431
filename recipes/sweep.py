r"""Figures and the table from the runs a sweep left: aggregation, labelling, publishing.

Sweeps themselves run through hydra (``recipes/train.py`` is a hydra app;
docs/running-at-scale.md): each job of ``python recipes/train.py --multirun ... out_dir=ROOT`` writes its run folder
``ROOT/<its overrides>``, and resubmitting the same command with ``resume=auto`` continues the
jobs that were stopped. This script reads such a root (or any folder of run folders, e.g. the
committed ``benchmarks/learning``)::

    # HER vs HERDT on FetchPush, 3 seeds, two runs at a time, then the figure and the table
    python recipes/train.py --multirun preset=FetchPush algo=her,herdt seed=0,1,2 test_rollouts=20 \
        progress=false resume=auto out_dir=runs/push hydra/launcher=joblib hydra.launcher.n_jobs=2
    python recipes/sweep.py --root runs/push
    # an ablation figure from one root, at an equal budget (labels: see discover_runs)
    python recipes/sweep.py --root runs/ablation-n --labels herdt-single,herdt.n_recursive=2 \
        herdt-single,herdt.n_recursive=3 --name fig7 --max-cycles 60 --seeds 0 1
    # the same runs through another metrics.csv column, e.g. success on the curriculum's own goals
    python recipes/sweep.py --root runs/push --name push-train --metric train_success_rate
    # the table's cycles to success on 100-episode retests of kept policies (recipes/retest.py)
    python recipes/sweep.py --root runs/push --success success_rate_retest
    # the leading indicators and test success of every variant at equal env steps (a table)
    python recipes/sweep.py --root runs/levers --indicators-at 100000 300000 500000 --name levers-indicators
    # the paper's table over seeds: per task, levels, speed-up ratios with bootstrap intervals, verdicts, IQM
    python recipes/sweep.py --root runs/push runs/reach --out runs/all --paper-table --levels 0.5 0.8 0.9
    # one figure (a panel per task) and one table from several roots
    python recipes/sweep.py --root runs/push runs/reach --labels her-single herdt-single --out runs/all --name fig6
    # commit a run's data (metrics.csv, config.yaml) under benchmarks/learning, then figure it
    python recipes/sweep.py --root benchmarks/learning --publish runs/push/algo=her,preset=FetchPush,seed=0
    python recipes/sweep.py --root benchmarks/learning --tasks FetchPush --out benchmarks/figures --name push
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path
from typing import Sequence

import numpy as np
from omegaconf import OmegaConf

from recipes import plots, seed_statistics
from recipes.curriculum_history import FILE as CURRICULUM_FILE, HGG_FILE, read_curriculum, read_hgg_goals
from recipes.paper_table import PAPER_TABLE_LEVELS, VERDICT_LEVELS, paper_table
from recipes.run_folder import (
    CONFIG_FILE,
    METRICS_FILE,
    RETEST_COLUMN,
    RETEST_FILE,
    read_metrics,
    relative_config_yaml,
)
from recipes.run_index import (
    LEVELS,
    METRIC_LABELS,
    PAPER_CYCLES,
    algo_name,
    as_roots,
    check_levels,
    defining_settings,
    discover_runs,
    first_cycle_at,
    out_folder,
    panel_name,
    protocol_name,
    run_name,
    run_settings,
    select_runs,
)

#: what scripts and the figures read through this module (the runs' names and selection live in
#: recipes.run_index, the paper's table in recipes.paper_table)
__all__ = [
    "LEVELS",
    "METRIC_LABELS",
    "PAPER_CYCLES",
    "PAPER_TABLE_LEVELS",
    "RETEST_COLUMN",
    "VERDICT_LEVELS",
    "aggregate",
    "algo_name",
    "defining_settings",
    "discover_runs",
    "first_cycle_at",
    "indicator_table",
    "main",
    "panel_name",
    "paper_table",
    "protocol_name",
    "publish",
    "read_metrics",
    "run_name",
    "run_settings",
    "select_runs",
]


def publish(run_dirs: Sequence[Path], dest: Path) -> list[Path]:
    """Copies each run's ``metrics.csv`` and ``config.yaml`` (and ``retest.csv`` where it has one)
    to ``dest/<run_name>/``, and a HERDT run's curriculum as one ``curriculum.npz`` or an HGG
    run's goals as one ``hgg_goals.npz`` (:mod:`recipes.curriculum_history`): the small files
    behind a learning figure and a Fig. 3 analogue, for committing (``benchmarks/learning``). The
    copy's ``out_dir`` is relative to the run's repository; a run folder outside any repository
    is refused (ValueError)."""
    written = []
    for run_dir in map(Path, run_dirs):
        missing = [n for n in (METRICS_FILE, CONFIG_FILE) if not (run_dir / n).is_file()]
        if missing:
            raise FileNotFoundError(f"{run_dir} has no {' or '.join(missing)}: it is not a training run (yet).")
        config = relative_config_yaml(run_dir)  # before anything is written
        target = Path(dest) / run_name(OmegaConf.load(run_dir / CONFIG_FILE))
        target.mkdir(parents=True, exist_ok=True)
        (target / CONFIG_FILE).write_text(config)
        for n in (METRICS_FILE, RETEST_FILE):
            if (run_dir / n).is_file():
                shutil.copyfile(run_dir / n, target / n)
        # a run under way may have written its next cycle's goals before its metrics row
        rows = read_metrics(target)
        last = int(rows[-1]["cycle"]) if rows else 0
        curriculum, hgg_goals = read_curriculum(run_dir), read_hgg_goals(run_dir)
        if curriculum is not None:
            curriculum.until(last).save(target / CURRICULUM_FILE)
        if hgg_goals is not None:
            hgg_goals.until(last).save(target / HGG_FILE)
        written.append(target)
    return written


def aggregate(
    root: Path | Sequence[Path],
    *,
    out: Path | None = None,
    labels: Sequence[str] | None = None,
    name: str | None = None,
    max_cycles: int | None = None,
    metric: str = "success_rate",
    success: str = "success_rate",
    seeds: Sequence[int] | None = None,
    tasks: Sequence[str] | None = None,
    goals: Sequence[str] | None = None,
    levels: Sequence[float] = LEVELS,
) -> str:
    """Writes ``success.png`` (success bands per task) and ``table.md``; returns the table.

    With ``name`` the files are ``<name>.png`` and ``<name>.md`` instead. ``root`` may be
    several sweeps' roots (e.g. one per task, for a Fig. 6 with a panel per task); the files
    go to ``out``, which defaults to the root when there is only one.

    ``labels`` keeps only those variants, in that order (an ablation figure from a shared
    root); ``seeds`` keeps only those seeds (compare variants on the same seeds) and ``tasks``
    only those tasks (one task's figure from a root shared by several), ``goals`` only those goal
    distributions (``standard`` / ``interval``);
    ``max_cycles`` cuts every run to its first cycles (compare at an equal budget).
    ``metric`` is the ``metrics.csv`` column the figure shows (e.g. ``train_success_rate``,
    ``curriculum_done``); the table always reports test success, from the column ``success``:
    ``success_rate`` (the training's tests) or ``success_rate_retest`` (the retest's, where
    ``recipes/retest.py`` played a cycle again on more episodes; the table then says so).
    ``levels`` are the test-success rates the table gives cycles, env steps and wall time to
    (e.g. ``(0.5, 0.8, 0.9)`` where runs plateau near 0.9 and the first 0.9 is a touch of the line).
    """
    levels = check_levels(levels)
    roots = as_roots(root)
    out = out_folder(roots, out, "the figure and the table")
    runs = select_runs(roots, labels=labels, seeds=seeds, tasks=tasks, goals=goals)
    curves: dict[str, dict[str, list]] = {}
    steps: dict[str, dict[str, list]] = {}
    results: dict[tuple[str, str], list[list[dict]]] = {}
    paper: dict[str, str] = {}
    arms: dict[tuple[str, str], tuple[str, str]] = {}  # (panel, label) -> (algo, protocol)
    for run in runs:
        rows = read_metrics(Path(run["out_dir"]))[:max_cycles]
        if rows:
            settings = run_settings(run)
            panel = panel_name(run["task"], settings)
            # the paper's numbers are for interval goals (DESIGN 4.2): next to other rows they mislead
            known = run["task"] in PAPER_CYCLES and (
                settings is None or settings.get("goal_distribution") != "standard"
            )
            paper[panel] = "{} / {}".format(*PAPER_CYCLES[run["task"]]) if known else "-"
            for column in (metric, success):
                if column not in rows[0]:
                    hint = " (run recipes/retest.py on it)" if column == RETEST_COLUMN else ""
                    raise ValueError(
                        f"{run['out_dir']} logs no {column!r}{hint}; its metrics.csv has {sorted(rows[0])}."
                    )
            curves.setdefault(panel, {}).setdefault(run["label"], []).append([r[metric] for r in rows])
            # the longest seed's schedule: every seed's cycles end at the same env steps
            label_steps = steps.setdefault(panel, {}).setdefault(run["label"], [])
            if len(rows) > len(label_steps):
                label_steps[:] = [r["env_steps"] for r in rows]
            results.setdefault((panel, run["label"]), []).append(rows)
            if settings is not None:
                arms[(panel, run["label"])] = (settings.algo, protocol_name(settings))
    out.mkdir(parents=True, exist_ok=True)
    if curves:
        rate = metric.endswith("success_rate")
        plots.plot_success_bands(
            curves,
            out / f"{name or 'success'}.png",
            steps=steps,
            ylabel=METRIC_LABELS.get(metric, metric),
            ylim=(-0.02, 1.02) if rate else None,
        )
    to = " / ".join(f"{level:g}" for level in levels)
    header = (
        ["task", "variant", "seeds", "cycles run", "final success (mean)"]
        + [f"{what} to {level:g} (median [range])" for what in ("cycles", "env steps") for level in levels]
        + [f"wall min to {to} (median)", f"HER / this, env steps to {to}", "paper HERDT / HER"]
    )
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    hits = {
        key: {level: [first_cycle_at(r, level, success) for r in seed_rows] for level in levels}
        for key, seed_rows in results.items()
    }
    budgets = {key: float(min(rows[-1]["env_steps"] for rows in seed_rows)) for key, seed_rows in results.items()}
    for (task, label), seed_rows in results.items():
        n_cycles = min(len(r) for r in seed_rows)
        final = np.mean([_last_tested(r[:n_cycles], success) for r in seed_rows])
        run_hits = hits[(task, label)]
        # cycles to each level, then env steps to each level
        cells = [
            _median_or_miss(run_hits[level], index, n_cycles) + _spread(run_hits[level], index)
            for index in (0, 1)
            for level in levels
        ]
        walls = " / ".join(_median_or_miss(run_hits[level], 2, n_cycles, digits=0) for level in levels)
        ratio = _her_ratio(task, label, arms, hits, budgets, levels)
        lines.append(
            f"| {task} | {label} | {len(seed_rows)} | {n_cycles} | {final:.2f} | {' | '.join(cells)} | {walls} | {ratio} | {paper[task]} |"
        )
    if success != "success_rate":
        lines += ["", f"Test success from `{success}`: {METRIC_LABELS.get(success, success)}."]
    table = "\n".join(lines) + "\n"
    (out / (f"{name}.md" if name else "table.md")).write_text(table)
    return table


def _her_ratio(panel: str, label: str, arms: dict, hits: dict, budgets: dict, levels: Sequence[float]) -> str:
    """``HER / this`` in env steps to each test-success level (the paper's speed-up measure;
    medians over seeds), against the HER row of the same panel and protocol: ``> r`` where only
    this row got there (HER's budget, the fewest env steps any of its seeds ran, over this row's
    steps), ``< r`` where only HER did, ``-`` where neither did, for HER's own rows or where the
    panel has no HER row of that protocol."""
    if (panel, label) not in arms or arms[(panel, label)][0] == "her":
        return "-"
    protocol = arms[(panel, label)][1]
    her = [key for key, (algo, proto) in arms.items() if key[0] == panel and algo == "her" and proto == protocol]
    if not her:
        return "-"
    this = (panel, label)
    cells = []
    for level in levels:
        her_steps, steps = _censored_median(hits[her[0]][level], 1), _censored_median(hits[this][level], 1)
        if np.isfinite(her_steps) and np.isfinite(steps):
            cells.append(f"{her_steps / steps:.2f}")
        elif np.isfinite(steps):
            cells.append(f"> {budgets[her[0]] / steps:.2f}")
        elif np.isfinite(her_steps):
            cells.append(f"< {her_steps / budgets[this]:.2f}")
        else:
            cells.append("-")
    return " / ".join(cells)


def _last_tested(rows: list[dict], success: str = "success_rate") -> float:
    """Test success of the last tested cycle (runs may test every k-th cycle only), nan if none."""
    tested = [r[success] for r in rows if not np.isnan(r[success])]
    return tested[-1] if tested else float("nan")


def _censored_median(hits, index: int) -> float:
    """Median over seeds of entry ``index`` of :func:`first_cycle_at`'s hits, seeds that never got there counted
    later than any that did (:func:`~recipes.seed_statistics.censored_median`: ``inf`` when at least half did not)."""
    later = max((h[index] for h in hits if h is not None), default=0.0) + 1.0  # a miss's budget plays no part
    return seed_statistics.censored_median([later if h is None else h[index] for h in hits], [h is None for h in hits])


def _median_or_miss(hits, index: int, n_cycles: int, digits: int | None = None) -> str:
    if any(h is not None and np.isnan(h[index]) for h in hits):
        return "-"  # runs that predate the wall_s column
    med = _censored_median(hits, index)
    if np.isinf(med):
        return f"not reached in {n_cycles}"
    return f"{med:g}" if digits is None else f"{med:.{digits}f}"


def _spread(hits, index: int) -> str:
    """`` [first-last]`` over the seeds (``-not reached`` where a seed never got there); empty for
    one seed, or where none got there."""
    values = sorted(h[index] for h in hits if h is not None)
    if len(hits) < 2 or not values:
        return ""
    last = f"{values[-1]:g}" if len(values) == len(hits) else "not reached"
    return f" [{values[0]:g}-{last}]"


#: the leading indicators of ``recipes/train.py``'s ``metrics.csv`` and test success, with the
#: headers :func:`indicator_table` gives them
INDICATORS = {
    "moved_5cm": "moved >= 5 cm",
    "towards_goal_cm": "towards goal (cm)",
    "train_success_rate": "train success",
    "success_rate": "test success",
}


def indicator_table(
    root: Path | Sequence[Path],
    *,
    at: Sequence[int],
    window: int = 50_000,
    out: Path | None = None,
    name: str | None = None,
    labels: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    tasks: Sequence[str] | None = None,
    goals: Sequence[str] | None = None,
) -> str:
    """Each variant's leading indicators and test success at equal env steps; writes
    ``<name>.md`` (default ``indicators.md``) to ``out`` (default: the one root) and returns it.

    For every step count of ``at``: the mean of each :data:`INDICATORS` column over a run's
    cycles whose env steps lie in ``(step - window, step]`` (untested cycles skipped), averaged
    over the seeds that ran that far (the ``seeds`` column; ``-`` where none did). Protocols
    whose cycles differ in length (the single worker's 2,500 env steps, the workers protocol's
    2,400) line up at equal env steps where their cycle numbers would not. The selection is
    :func:`select_runs`'.
    """
    at = sorted(int(step) for step in at)
    if not at or at[0] <= 0 or window <= 0 or len(set(at)) != len(at):
        raise ValueError(
            f"indicator steps must be distinct positive env-step counts and window positive; got {at}, {window}."
        )
    roots = as_roots(root)
    out = out_folder(roots, out, "the table")
    arms: dict[tuple[str, str], list[list[dict]]] = {}
    for run in select_runs(roots, labels=labels, seeds=seeds, tasks=tasks, goals=goals):
        rows = read_metrics(Path(run["out_dir"]))
        if rows:
            arms.setdefault((panel_name(run["task"], run_settings(run)), run["label"]), []).append(rows)
    header = ["task", "variant", "env steps", "seeds", *INDICATORS.values()]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for (panel, label), seed_rows in arms.items():
        for step in at:
            reached = [rows for rows in seed_rows if rows[-1]["env_steps"] >= step]
            means = {}
            for column in INDICATORS:
                per_seed = [_window_mean(rows, column, step - window, step) for rows in reached]
                per_seed = [m for m in per_seed if np.isfinite(m)]
                means[column] = float(np.mean(per_seed)) if per_seed else float("nan")
            cells = [_indicator_cell(column, value) for column, value in means.items()]
            lines.append(f"| {panel} | {label} | {step:,} | {len(reached)} | {' | '.join(cells)} |")
    table = "\n".join(lines) + "\n"
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{name or 'indicators'}.md").write_text(table)
    return table


def _window_mean(rows: list[dict], column: str, low: float, high: float) -> float:
    """Mean of ``column`` over the rows with ``low < env_steps <= high`` (nan rows skipped; nan
    where none is left, or the run predates the column)."""
    values = [r.get(column, float("nan")) for r in rows if low < r["env_steps"] <= high]
    values = [v for v in values if not np.isnan(v)]
    return float(np.mean(values)) if values else float("nan")


def _indicator_cell(column: str, value: float) -> str:
    if not np.isfinite(value):
        return "-"
    return f"{value:+.1f}" if column == "towards_goal_cm" else f"{value:.2f}"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--root",
        type=Path,
        nargs="+",
        required=True,
        help="folders of run folders (a multirun's out_dir, benchmarks/learning, ...)",
    )
    parser.add_argument("--tasks", nargs="+", default=None, help="only these tasks (default all)")
    parser.add_argument("--seeds", nargs="+", type=int, default=None, help="only these seeds (default all)")
    parser.add_argument("--goals", nargs="+", default=None, help="only these goal distributions (default all)")
    parser.add_argument("--aggregate", action="store_true", help="(the default action; kept for older commands)")
    parser.add_argument("--labels", nargs="+", default=None, help="only these variants, in this order")
    parser.add_argument("--name", default=None, help="figure and table file stem (default success / table)")
    parser.add_argument("--max-cycles", type=int, default=None, help="cut runs to their first cycles")
    parser.add_argument(
        "--metric", default="success_rate", help="the metrics.csv column to plot (the table stays on test success)"
    )
    parser.add_argument(
        "--success",
        default="success_rate",
        choices=("success_rate", RETEST_COLUMN),
        help="the table's test success: the training's tests, or the retest's where recipes/retest.py ran",
    )
    parser.add_argument(
        "--levels",
        nargs="+",
        type=float,
        default=list(LEVELS),
        help="the test-success rates the table gives cycles and env steps to (default 0.5 0.9)",
    )
    parser.add_argument(
        "--indicators-at",
        nargs="+",
        type=int,
        default=None,
        metavar="ENV_STEPS",
        help="instead of the figure: the leading indicators and test success at these env steps, "
        "averaged over the --window env steps before each",
    )
    parser.add_argument(
        "--window", type=int, default=50_000, help="env steps the indicators average over (default 50000)"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for the figure and the table (default: the root; required for several roots)",
    )
    parser.add_argument(
        "--publish",
        type=Path,
        nargs="+",
        default=None,
        metavar="RUN_DIR",
        help="copy these runs' metrics.csv and config.yaml to <root>/<task>-<goals>-<algo>-<protocol>-seed<k>/",
    )
    parser.add_argument(
        "--paper-table",
        action="store_true",
        help="instead of the figure: the paper's table over seeds per task (paper_table: cycles and env "
        "steps to --levels, ratios with bootstrap intervals and verdicts, IQM), and its Fig. 6 analogue",
    )
    parser.add_argument(
        "--arms",
        nargs="+",
        default=None,
        metavar="ARM",
        help="with --paper-table: only these arms (<algo>-<protocol>, as in the run folders' names), in this order",
    )
    args = parser.parse_args(argv)
    if args.publish:
        try:
            written = publish(args.publish, args.root[0])
        except (FileNotFoundError, ValueError) as err:  # not a run, or one outside the repository
            parser.exit(2, f"error: {err}\n")
        print("\n".join(map(str, written)))
        return
    if len(args.root) > 1 and args.out is None:
        parser.error("aggregating several roots needs --out, the folder for the figure and the table.")
    if args.indicators_at:
        print(
            indicator_table(
                args.root,
                at=args.indicators_at,
                window=args.window,
                out=args.out,
                name=args.name,
                labels=args.labels,
                seeds=args.seeds,
                tasks=args.tasks,
                goals=args.goals,
            )
        )
        return
    if args.paper_table:
        verdict_levels = [level for level in VERDICT_LEVELS if level in args.levels] or [max(args.levels)]
        print(
            paper_table(
                args.root,
                out=args.out,
                name=args.name or "paper_table",
                arms=args.arms,
                success=args.success,
                levels=args.levels,
                verdict_levels=verdict_levels,
            )
        )
        return
    print(
        aggregate(
            args.root,
            out=args.out,
            labels=args.labels,
            name=args.name,
            max_cycles=args.max_cycles,
            metric=args.metric,
            success=args.success,
            seeds=args.seeds,
            tasks=args.tasks,
            goals=args.goals,
            levels=args.levels,
        )
    )


if __name__ == "__main__":
    main()
