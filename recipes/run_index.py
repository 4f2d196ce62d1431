"""The runs a folder of run folders holds, what each is called, and which a table selects.

A run is named by what it is, read off its ``config.yaml``: the panel it belongs to (task and
goal distribution: :func:`panel_name`), its protocol (:func:`protocol_name`: the paper's single
worker or the workers protocol, and the levers it pulls), its algorithm (:func:`algo_name`) and
its seed; :func:`run_name` joins them into the folder its data is committed under, and
:func:`discover_runs` labels the runs of a root the way a figure compares them.
:mod:`recipes.sweep` and :mod:`recipes.paper_table` read runs through this module.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from omegaconf import OmegaConf

from recipes.config import Config, config_dict, run_defining_settings
from recipes.run_folder import CONFIG_FILE, RETEST_COLUMN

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
    defaults = config_dict(Config())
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
    defaults = config_dict(Config())["herdt"]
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
_NOT_IN_LABELS = {
    "seed",
    "task",
    "algo",
    "goal_distribution",
    "num_envs",
    "replay_priority",
    "test_every",
    "normalizer_clip",
    *(key for key, _ in _LEVER_WORDS),
}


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
                runs.append(
                    {
                        "task": s.task,
                        "goals": s.get("goal_distribution", "standard"),
                        "label": label,
                        "seed": int(s.seed),
                        "out_dir": str(folder),
                    }
                )
    return runs


#: The test-success levels the table reports cycles and env steps to, unless told others.
LEVELS = (0.5, 0.9)


def check_levels(levels: Sequence[float]) -> tuple[float, ...]:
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


def as_roots(root: Path | Sequence[Path]) -> list[Path]:
    """One root or several, as a list of folders."""
    return [Path(root)] if isinstance(root, (str, Path)) else [Path(r) for r in root]


def out_folder(roots: list[Path], out: Path | None, what: str) -> Path:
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
    roots = as_roots(root)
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
