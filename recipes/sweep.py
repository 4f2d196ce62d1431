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
import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Sequence

import numpy as np
from omegaconf import OmegaConf

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from recipes import plots
from recipes import seed_statistics
from recipes.config import Config, HERDTConfig, run_defining_settings
from recipes.curriculum_history import FILE as CURRICULUM_FILE, read_curriculum
from recipes.run_folder import CONFIG_FILE, METRICS_FILE, RETEST_COLUMN, RETEST_FILE, read_metrics, relative_config_yaml

# Paper, Sect. 4: cycles ("epochs") to converge, HERDT / HER.
PAPER_CYCLES = {"FetchReach": (5, 6), "FetchPickAndPlace": (75, 400), "FetchPush": (35, 65), "FetchSlide": (50, 300)}
METRIC_LABELS = {
    "success_rate": "test success rate",
    "train_success_rate": "training success (curriculum goals)",
    "curriculum_done": "tracks handed over",
    "curriculum_q": "critic Q at the curriculum goals",
    "clipped_share": "transitions with an input beyond the normaliser's clip",
    RETEST_COLUMN: "test success (retested cycles: on the retest's episodes)",
}


def run_settings(run: dict):
    """The run's ``config.yaml`` (``None`` if it has none yet)."""
    config = Path(run["out_dir"]) / CONFIG_FILE
    return OmegaConf.load(config) if config.is_file() else None


def panel_name(task: str, settings) -> str:
    """``task (goal distribution)``: what a row compares under. The replay and the other levers
    name the row's protocol instead (:func:`protocol_name`), so that a figure can set them side
    by side on one task."""
    if settings is None or not settings.get("goal_distribution"):
        return task
    return f"{task} ({settings.goal_distribution})"


# settings that make a protocol differ from the paper's, and the word each adds to its name
_LEVER_WORDS = {
    ("normalizer_feed", "buffer"): "bufferfeed",
    ("init", "xavier"): "xavier",
    ("clip_placement", "bootstrap"): "bootclip",
    ("replay_priority", "energy"): "energy",
    # where the rounds are played (the protocol is the same; the exploration streams are not)
    ("collector", "multiprocess"): "multiprocess",
    ("collector", "distributed"): "distributed",
    ("collection", "async"): "async",
}


def protocol_name(settings) -> str:
    """``single`` (the paper's one worker) or ``workers<N>``, then a word per non-default lever
    (``clip<c>`` for a normaliser clip other than the default).

    Examples: ``single``, ``workers8``, ``workers8-bufferfeed-xavier``, ``workers8-clip100``.
    """
    num_envs = int(settings.get("num_envs", 1))
    words = ["single" if num_envs == 1 else f"workers{num_envs}"]
    words += [word for (key, value), word in _LEVER_WORDS.items() if settings.get(key) == value]
    clip = float(settings.get("normalizer_clip", Config.normalizer_clip))
    if clip != Config.normalizer_clip:
        words.append(f"clip{clip:g}")
    return "-".join(words)


def defining_settings(settings) -> dict:
    """A run's flattened run-defining settings (:func:`recipes.config.run_defining_settings`),
    a setting its ``config.yaml`` predates counted at the recipe's default: the value the run
    used, so that a later run that changes it is told apart from the runs before it."""
    saved = OmegaConf.to_container(settings)
    defaults = dataclasses.asdict(Config())
    merged = {**defaults, **saved}
    if saved.get("algo") == "herdt":
        merged["herdt"] = {**defaults["herdt"], **saved.get("herdt", {})}
    else:  # only a HERDT run has curriculum settings (a HER run's or a peer library's run has none)
        merged.pop("herdt")
    return run_defining_settings(merged)


def algo_name(settings) -> str:
    """``her``, ``herdt``, or ``herdt`` followed by ``,key=value`` for each curriculum setting
    that differs from the recipe's default (``herdt,q_scale=10,anchor=episode``), so that two
    HERDT variants of one task, protocol and seed are committed under different folders."""
    if settings.algo != "herdt" or "herdt" not in settings:
        return settings.algo
    defaults = dataclasses.asdict(HERDTConfig())
    changed = [f",{k}={v}" for k, v in settings.herdt.items() if k in defaults and v != defaults[k]]
    return settings.algo + "".join(changed)


def run_name(settings) -> str:
    """``<task>-<goals>-<algo>-<protocol>-seed<k>``: the folder a run's data is committed under
    (``<algo>``: :func:`algo_name`)."""
    s = settings
    return f"{s.task}-{s.goal_distribution}-{algo_name(s)}-{protocol_name(s)}-seed{s.seed}"


# settings a label never names: the seed and the task (a run's own coordinates), what the
# label's "<algo>-<protocol>" stem or the panel name already says, and test_every: it sets which
# cycles are tested, not what is learned (the test episodes draw nothing from the training's
# random streams), so two seeds tested every 2nd and every 5th cycle are one arm's seeds
_NOT_IN_LABELS = {"seed", "task", "algo", "goal_distribution", "num_envs", "replay_priority", "test_every", "normalizer_clip",
                  *(key for key, _ in _LEVER_WORDS)}


def discover_runs(root: Path | Sequence[Path]) -> list[dict]:
    """The runs in the sub-folders of ``root`` (one folder or several) that hold a
    ``config.yaml`` (a multirun's jobs, or committed learning data).

    Each is labelled ``<algo>-<protocol>`` (:func:`protocol_name`; the goal distribution goes
    into the panel name), followed by ``,key=value`` for every other run-defining setting
    whose value differs among the runs of its panel (:func:`panel_name`: the runs a figure
    compares, whichever root they come from) that share its algorithm and protocol, e.g.
    ``herdt-single,herdt.n_recursive=2`` in a sweep over ``herdt.n_recursive=1,2,3`` (seeds and
    tasks never count; nor does a setting that only differs between protocols, such as the
    workers protocol's batch, which the protocol's name says).
    """
    roots = [Path(root)] if isinstance(root, (str, Path)) else [Path(r) for r in root]
    panels: dict[str, list] = {}  # panel name -> its runs' (folder, settings, flat settings)
    for r in roots:
        for config in sorted(r.glob("*/config.yaml")):
            s = OmegaConf.load(config)
            item = (config.parent, s, defining_settings(s))
            panels.setdefault(panel_name(s.task, s), []).append(item)
    runs = []
    for items in panels.values():
        # a setting is named where it varies among the runs of one algorithm and protocol: what
        # differs between protocols (the workers' batch, a test budget) their names already say
        arms: dict[str, list] = {}
        for item in items:
            arms.setdefault("-".join([item[1].algo, protocol_name(item[1])]), []).append(item)
        for arm, arm_items in arms.items():
            keys = sorted({k for _, _, flat in arm_items for k in flat} - _NOT_IN_LABELS)
            varying = [k for k in keys if len({repr(flat[k]) for _, _, flat in arm_items if k in flat}) > 1]
            for folder, s, flat in arm_items:
                label = arm + "".join(f",{k}={flat[k]}" for k in varying if k in flat)
                runs.append({"task": s.task, "goals": s.get("goal_distribution", "standard"), "label": label,
                             "seed": int(s.seed), "out_dir": str(folder)})
    return runs


def publish(run_dirs: Sequence[Path], dest: Path) -> list[Path]:
    """Copies each run's ``metrics.csv`` and ``config.yaml`` (and ``retest.csv`` where it has one)
    to ``dest/<run_name>/``, and a HERDT run's curriculum as one ``curriculum.npz``
    (:mod:`recipes.curriculum_history`): the small files behind a learning figure and a Fig. 3
    analogue, for committing (``benchmarks/learning``). The copy's ``out_dir`` is relative to
    the run's repository; a run folder outside any repository is refused (ValueError)."""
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
        curriculum = read_curriculum(run_dir)
        if curriculum is not None:
            # a run under way may have written its next cycle's goals before its metrics row
            rows = read_metrics(target)
            curriculum.until(int(rows[-1]["cycle"]) if rows else 0).save(target / CURRICULUM_FILE)
        written.append(target)
    return written


#: The test-success levels the table reports cycles and env steps to, unless told others.
LEVELS = (0.5, 0.9)


def _check_levels(levels: Sequence[float]) -> tuple[float, ...]:
    """``levels`` as a tuple, ascending; an empty list, a level outside (0, 1] or a repeated one
    is an error (a table column per level, read as a share of test episodes)."""
    levels = tuple(float(level) for level in levels)
    if not levels or any(not 0.0 < level <= 1.0 for level in levels) or len(set(levels)) != len(levels):
        raise ValueError(f"levels must be distinct test-success rates in (0, 1], at least one; got {list(levels)}.")
    return tuple(sorted(levels))


def first_cycle_at(rows: list[dict], level: float, success: str = "success_rate"):
    """``(cycle, env steps, wall minutes)`` of the first row whose test success (column
    ``success``) reaches ``level`` (wall ``nan`` for runs that predate the ``wall_s`` column),
    or ``None``."""
    for row in rows:
        if row[success] >= level:
            return int(row["cycle"]), int(row["env_steps"]), row.get("wall_s", float("nan")) / 60
    return None


def _keep(runs: list[dict], field: str, wanted: Sequence, missing: str) -> list[dict]:
    """The runs whose ``field`` is one of ``wanted``; a wanted value no run has is an error."""
    have = {r[field] for r in runs}
    unknown = set(wanted) - have
    if unknown:
        raise ValueError(f"{missing} {sorted(unknown)}; it has {sorted(have)}.")
    return [r for r in runs if r[field] in wanted]


def _roots(root: Path | Sequence[Path]) -> list[Path]:
    return [Path(root)] if isinstance(root, (str, Path)) else [Path(r) for r in root]


def _out_folder(roots: list[Path], out: Path | None, what: str) -> Path:
    """``out``, or the root where there is only one (several roots need ``out`` for ``what``)."""
    if out is not None:
        return out
    if len(roots) != 1:
        raise ValueError(f"aggregating {len(roots)} roots needs `out`, the folder for {what}.")
    return roots[0]


def select_runs(
    root: Path | Sequence[Path],
    *,
    labels: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    tasks: Sequence[str] | None = None,
    goals: Sequence[str] | None = None,
) -> list[dict]:
    """The runs of ``root`` (:func:`discover_runs`) that :func:`aggregate`'s selection keeps,
    ordered by task, then ``labels``' order (else alphabetically), then seed. A root without
    runs, or a wanted label, task or goal distribution that no run has, is an error."""
    roots = _roots(root)
    runs = discover_runs(roots)
    found_in = {Path(r["out_dir"]).parent for r in runs}
    for r in roots:
        if r not in found_in:
            raise FileNotFoundError(f"{r} holds no run folders with a config.yaml.")
    where = ", ".join(map(str, roots))
    if labels is not None:
        runs = _keep(runs, "label", labels, f"{where} has no runs labelled")
    if tasks is not None:
        runs = _keep(runs, "task", tasks, f"{where} has no runs of")
    if goals is not None:
        runs = _keep(runs, "goals", goals, f"{where} has no runs on goal distributions")
    if seeds is not None:
        keep = set(seeds)
        runs = [r for r in runs if r["seed"] in keep]
    order = list(labels) if labels is not None else sorted({r["label"] for r in runs})
    return sorted(runs, key=lambda r: (r["task"], order.index(r["label"]), r["seed"]))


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
    levels = _check_levels(levels)
    roots = _roots(root)
    out = _out_folder(roots, out, "the figure and the table")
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
            known = run["task"] in PAPER_CYCLES and (settings is None or settings.get("goal_distribution") != "standard")
            paper[panel] = "{} / {}".format(*PAPER_CYCLES[run["task"]]) if known else "-"
            for column in (metric, success):
                if column not in rows[0]:
                    hint = " (run recipes/retest.py on it)" if column == RETEST_COLUMN else ""
                    raise ValueError(f"{run['out_dir']} logs no {column!r}{hint}; its metrics.csv has {sorted(rows[0])}.")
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
        plots.plot_success_bands(curves, out / f"{name or 'success'}.png", steps=steps, ylabel=METRIC_LABELS.get(metric, metric),
                                 ylim=(-0.02, 1.02) if rate else None)
    to = " / ".join(f"{level:g}" for level in levels)
    header = (["task", "variant", "seeds", "cycles run", "final success (mean)"]
              + [f"{what} to {level:g} (median [range])" for what in ("cycles", "env steps") for level in levels]
              + [f"wall min to {to} (median)", f"HER / this, env steps to {to}", "paper HERDT / HER"])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    hits = {key: {level: [first_cycle_at(r, level, success) for r in seed_rows] for level in levels}
            for key, seed_rows in results.items()}
    budgets = {key: float(min(rows[-1]["env_steps"] for rows in seed_rows)) for key, seed_rows in results.items()}
    for (task, label), seed_rows in results.items():
        n_cycles = min(len(r) for r in seed_rows)
        final = np.mean([_last_tested(r[:n_cycles], success) for r in seed_rows])
        run_hits = hits[(task, label)]
        # cycles to each level, then env steps to each level
        cells = [_median_or_miss(run_hits[level], index, n_cycles) + _spread(run_hits[level], index)
                 for index in (0, 1) for level in levels]
        walls = " / ".join(_median_or_miss(run_hits[level], 2, n_cycles, digits=0) for level in levels)
        ratio = _her_ratio(task, label, arms, hits, budgets, levels)
        lines.append(f"| {task} | {label} | {len(seed_rows)} | {n_cycles} | {final:.2f} | {' | '.join(cells)} | {walls} | {ratio} | {paper[task]} |")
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
    """Median over seeds of entry ``index`` of :func:`first_cycle_at`'s hits; seeds that never
    got there count as later than any that did (``inf`` when most did not)."""
    return float(np.median([h[index] if h is not None else np.inf for h in hits]))


def _median_or_miss(hits, index: int, n_cycles: int, digits: int | None = None) -> str:
    med = _censored_median(hits, index)
    if np.isinf(med):
        return f"not reached in {n_cycles}"
    if np.isnan(med):
        return "-"  # runs that predate the wall_s column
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
        raise ValueError(f"indicator steps must be distinct positive env-step counts and window positive; got {at}, {window}.")
    roots = _roots(root)
    out = _out_folder(roots, out, "the table")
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


# --------------------------------------------------------------------------- the paper's table, over seeds
#: The test-success levels the paper table reports, and those its verdict reads a claim at: the
#: first of them that either arm's median reaches.
PAPER_TABLE_LEVELS = (0.5, 0.8, 0.9)
VERDICT_LEVELS = (0.9, 0.5)
#: The paper's ablation claims (Sect. 4.2), by the curriculum setting a HERDT variant changes:
#: ``(direction, what the paper says)`` per task (``None``: every other task), the direction
#: being that of ``variant / HERDT`` in env steps (:func:`recipes.seed_statistics.verdict`;
#: ``None``: the paper gives none to test).
PAPER_ABLATIONS = {
    "feedback": {None: (1, "Fig. 8: the feedback speeds learning up")},
    "n_recursive": {"FetchPush": (0, "Fig. 7: n does not significantly affect FetchPush"),
                    None: (None, "Fig. 7: n = 1 dwindles late, larger n start lower")},
}


@dataclasses.dataclass
class _PaperArm:
    """One arm of a panel of the paper table: its runs' test success, cut to the panel's cycles."""

    name: str
    settings: object
    seeds: list = dataclasses.field(default_factory=list)
    cycles: list = dataclasses.field(default_factory=list)  # per seed: [cycles] the rows' cycle numbers
    success: list = dataclasses.field(default_factory=list)  # per seed: [cycles] test success
    env_steps: list = dataclasses.field(default_factory=list)  # per seed: [cycles] env steps at each cycle's end
    test_rollouts: set = dataclasses.field(default_factory=set)
    retested: int = 0

    def cut(self, cycles: int) -> None:
        self.cycles = [c[:cycles] for c in self.cycles]
        self.success = [s[:cycles] for s in self.success]
        self.env_steps = [e[:cycles] for e in self.env_steps]

    def to_level(self, level: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(cycles, env steps, censored)`` per seed to the first cycle testing >= ``level``; a seed
        that never did enters at its budget (its last cycle, its env steps), censored."""
        success = np.stack(self.success)
        reached = success >= level  # an untested cycle (NaN) reaches nothing
        first = np.where(reached.any(1), reached.argmax(1), success.shape[1] - 1)
        seeds = np.arange(len(success))
        return np.stack(self.cycles)[seeds, first], np.stack(self.env_steps)[seeds, first], ~reached.any(1)

    def final(self, cycles: int) -> np.ndarray:
        """Each seed's mean test success over its last ``cycles`` cycles (untested ones skipped)."""
        return np.array([np.nanmean(s[-cycles:]) if np.isfinite(s[-cycles:]).any() else np.nan for s in self.success])


def paper_table(
    root: Path | Sequence[Path],
    *,
    out: Path | None = None,
    name: str = "paper_table",
    arms: Sequence[str] | None = None,
    success: str = "success_rate",
    levels: Sequence[float] = PAPER_TABLE_LEVELS,
    verdict_levels: Sequence[float] = VERDICT_LEVELS,
    final_cycles: int = 10,
    reps: int = seed_statistics.REPS,
    seed: int = 0,
    notes: Sequence[str] = (),
) -> str:
    """The paper's table at the paper's scale: per task, each arm's cycles and env steps to the
    test-success ``levels`` and its final success over seeds, the speed-up of the paper's claims
    with bootstrap intervals and a verdict, and the IQM of test success over cycles; writes
    ``<name>.md`` and ``<name>.png`` (the Fig. 6 analogue: HER and HERDT per task, the mean over
    seeds and the inter-quartile band) to ``out`` (default: the one root) and returns the table.

    An arm is an algorithm and protocol (``<algo>-<protocol>`` of :func:`run_name`, e.g.
    ``herdt,feedback=False-single-bufferfeed-xavier-bootclip-energy``), whichever root its seeds
    come from; a panel is a task and goal distribution (:func:`panel_name`). Every run of a panel
    is cut to the panel's shortest run, so that its arms compare at one budget. The claims are
    HERDT against HER of the same protocol (``HER / HERDT``, the paper's numbers from
    :data:`PAPER_CYCLES`) and each HERDT variant against HERDT (``variant / HERDT``, the paper's
    reading from :data:`PAPER_ABLATIONS`). The statistics are :mod:`recipes.seed_statistics`'.

    Args:
        root: one folder of run folders or several.

    Keyword Args:
        out (Path, optional): the folder for the files (needed for several roots).
        name (str): the files' stem. Defaults to ``paper_table``.
        arms (sequence of str, optional): only these arms, in this order (an arm no panel has is an
            error). Defaults to every arm.
        success (str): the ``metrics.csv`` column of test success: ``success_rate``, or
            ``success_rate_retest`` for the 100-episode retests (``recipes/retest.py``; a run without
            retests enters with its training's tests, and the table counts the runs that have them).
        levels (sequence of float): the test-success levels. Defaults to 0.5, 0.8 and 0.9.
        verdict_levels (sequence of float): the levels a verdict is read at, the first that either
            arm's median reaches (each one of ``levels``). Defaults to 0.9, then 0.5.
        final_cycles (int): the last cycles final success averages over. Defaults to 10.
        reps (int): bootstrap replicates of every interval.
        seed (int): the bootstrap's seed (the same runs give the same table).
        notes (sequence of str): lines printed under the title (e.g. the roots not published yet).

    Examples:
        >>> paper_table(["benchmarks/learning/push-interval-reference", "benchmarks/learning/paper-table"],
        ...             out=Path("benchmarks/figures"), success="success_rate_retest")  # doctest: +SKIP
    """
    levels = _check_levels(levels)
    verdict_levels = tuple(float(level) for level in verdict_levels)
    if not verdict_levels or set(verdict_levels) - set(levels):
        raise ValueError(f"verdict_levels must be some of the table's levels {list(levels)}; got {list(verdict_levels)}.")
    if final_cycles < 1:
        raise ValueError(f"final_cycles must be at least 1; got {final_cycles}.")
    roots = _roots(root)
    out = _out_folder(roots, out, "the paper table")
    panels = _paper_arms(roots, arms, success)
    out.mkdir(parents=True, exist_ok=True)
    # the Fig. 6 analogue: HER and HERDT (the recipe's defaults) of each panel
    curves = {panel: {arm.name: arm.success for arm in panel_arms.values() if algo_name(arm.settings) in ("her", "herdt")}
              for panel, panel_arms in panels.items()}
    steps = {panel: {arm.name: arm.env_steps[0] for arm in panel_arms.values()} for panel, panel_arms in panels.items()}
    curves = {panel: drawn for panel, drawn in curves.items() if drawn}
    if curves:
        plots.plot_success_bands(curves, out / f"{name}.png", steps=steps,
                                 title=f"Fig. 6 analogue: mean test success over seeds (line), inter-quartile range (band); {success}")
    interval = f"{100 * seed_statistics.CONFIDENCE:g}%"
    lines = ["# The paper's table: HER vs HERDT per task, over seeds", "", *notes, *([""] if notes else []),
             (f"Test success from `{success}`: the retest's on the cycles a run retested (recipes/retest.py), the "
              "training's test on the others and in the runs without retests." if success == RETEST_COLUMN
              else f"Test success from `{success}`: {METRIC_LABELS.get(success, success)}."),
             f"Intervals: {interval}, percentile bootstrap over {reps} replicates (seed {seed}), each arm's seeds "
             "resampled on their own.", ""]
    for panel, panel_arms in panels.items():
        lines += _paper_panel(panel, panel_arms, levels=levels, verdict_levels=verdict_levels, final_cycles=final_cycles,
                              reps=reps, seed=seed)
    lines += _paper_table_legend(final_cycles, interval, verdict_levels)
    table = "\n".join(lines) + "\n"
    (out / f"{name}.md").write_text(table)
    return table


def _paper_arms(roots: list[Path], arms: Sequence[str] | None, success: str) -> dict[str, dict[str, _PaperArm]]:
    """The runs of ``roots`` by panel and arm (``arms``' order, else the runs'), each panel's runs cut
    to its shortest."""
    panels: dict[str, dict[str, _PaperArm]] = {}
    for run in select_runs(roots):
        settings = run_settings(run)
        arm_name = f"{algo_name(settings)}-{protocol_name(settings)}"
        rows = read_metrics(Path(run["out_dir"]))
        if (arms is not None and arm_name not in arms) or not rows:
            continue
        column = success
        if column not in rows[0]:
            if column != RETEST_COLUMN:
                raise ValueError(f"{run['out_dir']} logs no {column!r}; its metrics.csv has {sorted(rows[0])}.")
            column = "success_rate"  # a run without retests: its training's tests
        arm = panels.setdefault(panel_name(run["task"], settings), {}).setdefault(arm_name, _PaperArm(arm_name, settings))
        arm.seeds.append(run["seed"])
        arm.cycles.append(np.array([r["cycle"] for r in rows]))
        arm.success.append(np.array([r[column] for r in rows]))
        arm.env_steps.append(np.array([r["env_steps"] for r in rows]))
        arm.test_rollouts.add(int(settings.get("test_rollouts", Config.test_rollouts)))
        arm.retested += column == RETEST_COLUMN
    if arms is not None:
        unknown = set(arms) - {name for panel_arms in panels.values() for name in panel_arms}
        if unknown:
            raise ValueError(f"{', '.join(map(str, roots))} has no runs of the arms {sorted(unknown)}.")
        panels = {panel: {name: panel_arms[name] for name in arms if name in panel_arms} for panel, panel_arms in panels.items()}
    # the paper's order of the tasks (Sect. 4), then the others
    order = {task: i for i, task in enumerate(PAPER_CYCLES)}

    def paper_order(item) -> tuple[int, str]:
        task = next(iter(item[1].values())).settings.task
        return order.get(task, len(order)), item[0]

    panels = dict(sorted(panels.items(), key=paper_order))
    for panel_arms in panels.values():
        cycles = min(len(s) for arm in panel_arms.values() for s in arm.success)
        for arm in panel_arms.values():
            arm.cut(cycles)
    return panels


def _paper_claims(panel_arms: dict[str, _PaperArm]) -> list[tuple[_PaperArm, _PaperArm, str, str, int | None]]:
    """``(a, b, what, paper, direction)`` of each claim the panel's arms can test, the ratio being
    ``a / b`` in env steps: HER / HERDT of one protocol, each HERDT variant / HERDT."""
    claims = []
    by_algo = {(algo_name(arm.settings), protocol_name(arm.settings)): arm for arm in panel_arms.values()}
    for arm in panel_arms.values():
        s = arm.settings
        protocol = protocol_name(s)
        if s.algo != "herdt":
            continue
        if algo_name(s) == "herdt":
            her = by_algo.get(("her", protocol))
            if her is None:
                continue
            known = s.task in PAPER_CYCLES and s.get("goal_distribution") != "standard"
            herdt_cycles, her_cycles = PAPER_CYCLES.get(s.task, (None, None))
            paper = f"HER {her_cycles} / HERDT {herdt_cycles} cycles = {her_cycles / herdt_cycles:.2f}" if known else "-"
            claims.append((her, arm, "HER / HERDT", paper, 1 if known else None))
            continue
        herdt = by_algo.get(("herdt", protocol))
        if herdt is None:
            continue
        defaults = dataclasses.asdict(HERDTConfig())
        changed = [k for k, v in s.herdt.items() if k in defaults and v != defaults[k]]
        ablation = PAPER_ABLATIONS.get(changed[0], {}) if len(changed) == 1 else {}
        direction, paper = ablation.get(s.task, ablation.get(None, (None, "-")))
        variant = algo_name(s).split(",", 1)[1]
        claims.append((arm, herdt, f"{variant} / HERDT", paper, direction))
    return claims


def _paper_panel(panel: str, panel_arms: dict[str, _PaperArm], *, levels, verdict_levels, final_cycles: int, reps: int,
                 seed: int) -> list[str]:
    """The paper table's section of one panel: the arms, the claims, the IQM over cycles."""
    cycles = len(next(iter(panel_arms.values())).success[0])
    final_cycles = min(final_cycles, cycles)
    lines = [f"## {panel}", "", f"Every run cut to {cycles} cycles (the panel's shortest run).", ""]
    header = (["variant", "seeds", "test episodes", f"final success, last {final_cycles} cycles (median [IQR])"]
              + [f"{what} to {level:g} (median [IQR])" for what in ("cycles", "env steps") for level in levels]
              + ["paper: cycles to converge"])
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    paper = {"her": 1, "herdt": 0}
    for arm in panel_arms.values():
        final = arm.final(final_cycles)
        final_cell = "-" if np.isnan(final).any() else _quantile_cell(final, np.zeros(final.shape, bool), "{:.2f}")
        reached = [arm.to_level(level) for level in levels]
        cells = [_quantile_cell(r[index], r[2], fmt) for index, fmt in ((0, "{:g}"), (1, "{:.0f}")) for r in reached]
        rollouts = " / ".join(str(n) for n in sorted(arm.test_rollouts))
        tests = f"{rollouts}; retests on {arm.retested} of {len(arm.seeds)}" if arm.retested else rollouts
        known = arm.settings.task in PAPER_CYCLES and arm.settings.get("goal_distribution") != "standard"
        which = paper.get(algo_name(arm.settings))
        paper_cell = str(PAPER_CYCLES[arm.settings.task][which]) if known and which is not None else "-"
        lines.append(f"| {arm.name} | {len(arm.seeds)} ({_seed_list(arm.seeds)}) | {tests} | {final_cell} | "
                     f"{' | '.join(cells)} | {paper_cell} |")
    claims = _paper_claims(panel_arms)
    if claims:
        header = (["A / B", "seeds (A / B)"] + [f"env steps to {level:g}, A / B [CI]" for level in levels]
                  + ["paper", "P(B > A), final success [CI]", "verdict"])
        lines += ["", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for a, b, what, paper_cell, direction in claims:
            ratios = {}
            for level in levels:
                _, a_steps, a_censored = a.to_level(level)
                _, b_steps, b_censored = b.to_level(level)
                ratios[level] = seed_statistics.ratio_of_medians(
                    a_steps, b_steps, numerator_censored=a_censored, denominator_censored=b_censored, reps=reps, seed=seed)
            a_final, b_final = a.final(final_cycles), b.final(final_cycles)
            if np.isnan(a_final).any() or np.isnan(b_final).any():
                improvement = "-"
            else:
                p, low, high = seed_statistics.probability_of_improvement(b_final[:, None], a_final[:, None], reps=reps, seed=seed)
                improvement = f"{p:.2f} [{low:.2f}, {high:.2f}]"
            lines.append(f"| {what} | {len(a.seeds)} / {len(b.seeds)} | "
                         f"{' | '.join(ratios[level].format() for level in levels)} | {paper_cell} | {improvement} | "
                         f"{_claim_verdict(ratios, verdict_levels, direction)} |")
    lines += ["", *_iqm_rows(panel_arms, cycles, final_cycles, reps=reps, seed=seed), ""]
    return lines


def _claim_verdict(ratios: dict, verdict_levels: Sequence[float], direction: int | None) -> str:
    """The verdict at the first of ``verdict_levels`` that either arm's median reaches."""
    if direction is None:
        return "- (no direction to test)"
    for level in verdict_levels:
        if ratios[level].bound != "none":
            return f"{seed_statistics.verdict(ratios[level], direction=direction)} (at {level:g})"
    return f"{seed_statistics.NOT_REACHED} (by either, at {' or '.join(f'{level:g}' for level in verdict_levels)})"


def _iqm_rows(panel_arms: dict[str, _PaperArm], cycles: int, final_cycles: int, *, reps: int, seed: int) -> list[str]:
    """The IQM over seeds of each seed's mean test success in each quarter of the cycles and in
    the last ``final_cycles``, with stratified-bootstrap intervals."""
    edges = np.linspace(0, cycles, 5).round().astype(int)
    blocks = [(lo, hi) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo] + [(cycles - final_cycles, cycles)]
    header = (["variant, IQM of test success [CI]"] + [f"cycles {lo + 1}-{hi}" for lo, hi in blocks[:-1]]
              + [f"last {final_cycles} cycles"])
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for arm in panel_arms.values():
        success = np.stack(arm.success)
        tested = np.isfinite(success)
        # [seeds, blocks]: each seed's mean over the block's tested cycles (NaN where it has none)
        sums = np.stack([np.where(tested, success, 0.0)[:, lo:hi].sum(1) for lo, hi in blocks], 1)
        counts = np.stack([tested[:, lo:hi].sum(1) for lo, hi in blocks], 1)
        means = sums / np.where(counts > 0, counts, np.nan)
        complete = np.isfinite(means).all(0)
        cells = ["-"] * len(blocks)
        if complete.any():
            point, low, high = seed_statistics.iqm_interval(means[:, None, complete], reps=reps, seed=seed)
            for i, column in enumerate(np.flatnonzero(complete)):
                cells[column] = f"{point[i]:.2f} [{low[i]:.2f}, {high[i]:.2f}]"
        lines.append(f"| {arm.name} | {' | '.join(cells)} |")
    return lines


def _quantile_cell(values: np.ndarray, censored: np.ndarray, fmt: str) -> str:
    """``median [q1, q3]`` over seeds (the median alone for one seed), ``> x`` for a censored one."""
    quantiles, flagged = seed_statistics.censored_quantiles(values, censored)
    q1, median, q3 = (f"> {fmt.format(v)}" if flag else fmt.format(v) for v, flag in zip(quantiles, flagged))
    return median if len(values) == 1 else f"{median} [{q1}, {q3}]"


def _seed_list(seeds: Sequence[int]) -> str:
    """``0-2``, ``0-2, 5``: the seeds, consecutive runs as ranges."""
    seeds = sorted(seeds)
    spans: list[list[int]] = []
    for s in seeds:
        if spans and s == spans[-1][1] + 1:
            spans[-1][1] = s
        else:
            spans.append([s, s])
    return ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in spans)


def _paper_table_legend(final_cycles: int, interval: str, verdict_levels: Sequence[float]) -> list[str]:
    first, *rest = verdict_levels
    then = f", else {' or '.join(f'{level:g}' for level in rest)} where no median reaches it" if rest else ""
    return [
        "What the columns say:",
        "",
        "- *cycles / env steps to a level* (per arm): the first cycle whose test success reaches the level; a seed that "
        "never does enters at its budget (censored, not dropped). `> x`: that quantile rests on such a seed, the true one "
        "is later (a median `> x`: at least half the seeds did not get there; x is the budget, or between budgets for an "
        "even count of seeds).",
        f"- *final success*: each seed's mean test success over its last {final_cycles} cycles; median [inter-quartile "
        "range] over seeds.",
        "- *A / B*: a claim of the paper: HER / HERDT of one protocol (HERDT gets there sooner), a HERDT variant / HERDT "
        "(the ablated piece helps, or does not matter).",
        f"- *env steps to a level, A / B [CI]*: median env steps of arm A over arm B's, with its {interval} "
        "percentile-bootstrap interval (each arm's seeds resampled, censored seeds at their budget). `≥`: A's median is "
        "censored, the ratio is a lower bound; `≤`: B's is, an upper bound; `-`: neither median got there.",
        "- *paper*: the paper's cycles to converge (Sect. 4; its HER / HERDT ratio), or what its ablation figure says.",
        "- *P(B > A)*: the probability that a seed of B ends above a seed of A in final success (ties a half; Agarwal et "
        "al. 2021), with its stratified-bootstrap interval (rliable).",
        f"- *verdict*: read at {first:g}{then}: *reproduced* where the ratio's interval lies on the paper's side of 1 (for "
        "a claim of no effect: contains 1), *not reproduced* where it contains 1, *reversed* where it lies on the other "
        "side; a bound counts only the way it bounds.",
        "- *IQM*: the interquartile mean over seeds of each seed's mean test success in the block of cycles, with its "
        "stratified-bootstrap interval (rliable); with fewer than 4 seeds it is the mean.",
    ]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--root", type=Path, nargs="+", required=True,
                        help="folders of run folders (a multirun's out_dir, benchmarks/learning, ...)")
    parser.add_argument("--tasks", nargs="+", default=None, help="only these tasks (default all)")
    parser.add_argument("--seeds", nargs="+", type=int, default=None, help="only these seeds (default all)")
    parser.add_argument("--goals", nargs="+", default=None, help="only these goal distributions (default all)")
    parser.add_argument("--aggregate", action="store_true", help="(the default action; kept for older commands)")
    parser.add_argument("--labels", nargs="+", default=None, help="only these variants, in this order")
    parser.add_argument("--name", default=None, help="figure and table file stem (default success / table)")
    parser.add_argument("--max-cycles", type=int, default=None, help="cut runs to their first cycles")
    parser.add_argument("--metric", default="success_rate",
                        help="the metrics.csv column to plot (the table stays on test success)")
    parser.add_argument("--success", default="success_rate", choices=("success_rate", RETEST_COLUMN),
                        help="the table's test success: the training's tests, or the retest's where recipes/retest.py ran")
    parser.add_argument("--levels", nargs="+", type=float, default=list(LEVELS),
                        help="the test-success rates the table gives cycles and env steps to (default 0.5 0.9)")
    parser.add_argument("--indicators-at", nargs="+", type=int, default=None, metavar="ENV_STEPS",
                        help="instead of the figure: the leading indicators and test success at these env steps, "
                             "averaged over the --window env steps before each")
    parser.add_argument("--window", type=int, default=50_000, help="env steps the indicators average over (default 50000)")
    parser.add_argument("--out", type=Path, default=None,
                        help="folder for the figure and the table (default: the root; required for several roots)")
    parser.add_argument("--publish", type=Path, nargs="+", default=None, metavar="RUN_DIR",
                        help="copy these runs' metrics.csv and config.yaml to <root>/<task>-<goals>-<algo>-<protocol>-seed<k>/")
    parser.add_argument("--paper-table", action="store_true",
                        help="instead of the figure: the paper's table over seeds per task (paper_table: cycles and env "
                             "steps to --levels, ratios with bootstrap intervals and verdicts, IQM), and its Fig. 6 analogue")
    parser.add_argument("--arms", nargs="+", default=None, metavar="ARM",
                        help="with --paper-table: only these arms (<algo>-<protocol>, as in the run folders' names), in this order")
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
        print(indicator_table(args.root, at=args.indicators_at, window=args.window, out=args.out, name=args.name,
                              labels=args.labels, seeds=args.seeds, tasks=args.tasks, goals=args.goals))
        return
    if args.paper_table:
        verdict_levels = [level for level in VERDICT_LEVELS if level in args.levels] or [max(args.levels)]
        print(paper_table(args.root, out=args.out, name=args.name or "paper_table", arms=args.arms, success=args.success,
                          levels=args.levels, verdict_levels=verdict_levels))
        return
    print(aggregate(args.root, out=args.out, labels=args.labels, name=args.name, max_cycles=args.max_cycles,
                    metric=args.metric, success=args.success, seeds=args.seeds, tasks=args.tasks, goals=args.goals,
                    levels=args.levels))


if __name__ == "__main__":
    main()
