"""Configuration of the HER / HERDT recipes: dataclasses, per-task presets, hydra's config store.

The recipe is a hydra app (TorchRL's convention for recipes) over the structured config below:
``python recipes/train.py task=FetchPush algo=herdt seed=1 herdt.n_recursive=2`` composes
:class:`Config`, then the ``preset`` group (``preset=FetchPush-workers``: a :data:`PRESETS`
entry applied over the defaults), then the command line's overrides, so a mistyped key or a
value of the wrong type fails before anything runs. ``--multirun`` sweeps go through hydra's
launchers (local, joblib, submitit for SLURM, Ray); each job's run folder is
``<hydra.sweep.dir>/<its overrides>``, stable across resubmissions, and ``resume=auto``
continues the jobs that left a checkpoint (docs/running-at-scale.md).

What is kept of our own, because hydra does not do it: one line naming the bad setting (with
a "did you mean"; the command line's checks of its task and run folder are
:mod:`recipes.command_line`'s), ``--help`` listing every setting with its choices, and
:func:`parse_config`, the same composition for programmatic callers (the tests).
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib.util
import json
import sys
import typing
from dataclasses import dataclass, field
from typing import Any, NoReturn, Optional, Sequence

from omegaconf import OmegaConf


def setting(default: Any, help: str, *, choices: Optional[tuple] = None):
    """A config field with its one-line description (printed by ``--help``) and, for a field
    that names an option, the values it accepts (checked by :func:`validate_config`; the
    library's own lists of them are checked against these by the tests, since importing the
    library here would make every command-line error wait for torch)."""
    metadata = {"help": help} if choices is None else {"help": help, "choices": tuple(choices)}
    if isinstance(default, type):  # a nested settings dataclass
        return field(default_factory=default, metadata=metadata)
    return field(default=default, metadata=metadata)


@dataclass
class HERDTConfig:
    """Curriculum settings (used when ``algo=herdt``)."""

    num_tracks: int = setting(50, "curriculum tracks: start/target pairs, one evolved tree each")
    step: Optional[float] = setting(None, "curriculum goal increment in metres (None: the task's, 0.01; Slide 0.015)")
    c: float = setting(-1.0, "Q-value feedback offset of Eq. 7")
    q_scale: Optional[float] = setting(None, "Q normalisation of Eq. 7 (None: 1 / (1 - gamma))")
    n_recursive: int = setting(1, "tree steps per curriculum update (the paper's recursive goals n)")
    feedback: bool = setting(True, "scale each step by the critic's Q at the goal (Eq. 7); false: fixed steps")
    # "authors": cell = ceil(10 x) (10 cm cells in world coordinates, the authors' mapping);
    # "fit": grid_cells cells over the start/target box, widened by grid_padding of its extent
    grid: Optional[str] = setting(
        None,
        "goal grid: authors (10 cm world cells) or fit (None: authors on Fetch, fit on Point)",
        choices=("authors", "fit"),
    )
    grid_cells: int = setting(20, "cells per axis of a fit grid")
    grid_padding: float = setting(0.1, "a fit grid's margin, as a share of the start/target box")
    # -||s - g|| is what the authors' code uses without obstacles; it evolves trees that
    # reach far more targets than Eq. 5 (benchmarks/studies/warm-up.md)
    grid_reward: str = setting(
        "negative_distance",
        "grid reward during evolution: -||s - g|| or Eq. 5",
        choices=("negative_distance", "inverse_distance"),
    )
    # with the authors' 10 cm cells most tracks circle their target forever under "distance"
    handover: str = setting(
        "cell",
        "a track is done when its point is in the target's cell (cell) or within the threshold (distance)",
        choices=("cell", "distance"),
    )
    anchor: str = setting(
        "track",
        "hand out the track's point (track) or its progress added to the episode's start (episode)",
        choices=("track", "episode"),
    )
    tree: str = setting(
        "per_pair",
        "one tree per track (per_pair, the paper's) or one goal-conditioned tree for every track (goal_conditioned)",
        choices=("per_pair", "goal_conditioned"),
    )
    population: int = setting(50, "grammatical-evolution population per track")
    # beyond the paper (all random, stop at the maximum return): measured in benchmarks/studies/warm-up.md
    bracket_share: float = setting(
        0.5, "share of each initial population seeded with a bracket tree around the target (paper: 0)"
    )
    early_stop: str = setting(
        "shortest",
        "a track's evolution stops once a tree walks a shortest path (shortest) or attains the maximum return (greedy)",
        choices=("shortest", "greedy", "fitness", "none"),
    )
    generations: Optional[int] = setting(None, "generations (None: 40 for 2-D grids, 50 for 3-D)")
    episodes_per_evaluation: int = setting(50, "leaf Q-learning episodes per individual")


@dataclass
class Config:
    """Everything a run depends on; ``out_dir`` holds its logs, checkpoint and figures."""

    task: str = setting(
        "FetchReach",
        "a registered task (FetchReach/Push/Slide/PickAndPlace, Point2D/3D, PointMaze_UMaze-v3, "
        "AntMaze_UMaze-v5) or any gymnasium goal env id",
    )
    algo: str = setting(
        "her",
        "her (DDPG + HER), herdt (adds the warm-up and the curriculum) or hgg (HER with Hindsight Goal "
        "Generation's goals: achieved goals matched to each cycle's episodes, Ren et al. 2019)",
        choices=("her", "herdt", "hgg"),
    )
    goal_distribution: str = setting(
        "standard",
        "standard (the env's), interval (the HGG protocol the paper uses) or obstacle (the interval setting "
        "with a fixed box between the object and its goals; FetchPush, FetchPickAndPlace)",
        choices=("standard", "interval", "obstacle"),
    )
    seed: int = setting(0, "seed of the networks, the buffer's sampling and the env")
    # a cycle (the paper's epoch) = episodes_per_cycle episodes, updates after each round
    cycles: int = setting(15, "training cycles (the paper's epochs)")
    episodes_per_cycle: int = setting(50, "training episodes per cycle")
    updates_per_episode: int = setting(20, "DDPG updates after each round of num_envs episodes")
    batch_size: int = setting(256, "transitions per update")
    warmup_steps: int = setting(10_000, "random-action steps that fill the buffer before any update")
    test_rollouts: int = setting(100, "deterministic test episodes on the env's goals after each tested cycle")
    test_every: int = setting(1, "test after every k-th cycle and the last (untested cycles log success_rate nan)")
    evaluation: str = setting(
        "sync",
        "sync (a cycle's test episodes are played here before the next cycle starts) or async (a process of "
        "its own plays them from a copy of the cycle's weights while training goes on: the same success rate, "
        "known a cycle or so later; the test episodes leave the learner's critical path on two cores)",
        choices=("sync", "async"),
    )
    num_envs: int = setting(1, "episodes played side by side per round in one batched env")
    # where those episodes are played; every round waits for all of them, so the protocol (and
    # the learning curve, up to the exploration's random streams) is the same whichever is used
    collector: str = setting(
        "single",
        "who steps the training envs: single (this process), multiprocess (collector_workers processes on "
        "this machine), distributed (collector_workers torch.distributed nodes started by collector_launcher) "
        "or ray (collector_workers Ray actors on the cluster collector_ray_address names), "
        "each stepping num_envs / collector_workers envs; algo=her only",
        choices=("single", "multiprocess", "distributed", "ray"),
    )
    collector_workers: int = setting(2, "processes, nodes or Ray actors of collector=multiprocess|distributed|ray")
    collection: str = setting(
        "sync",
        "sync (each round is played by the policy of the last updates) or async (one process beside the "
        "learner plays the next round while the learner trains on the last: collection and updates overlap, "
        "the policy lags by at most one round); async needs collector=single and algo=her",
        choices=("sync", "async"),
    )
    collector_launcher: str = setting(
        "mp",
        "collector=distributed: mp (processes on this machine) or submitit (SLURM jobs)",
        choices=("mp", "submitit"),
    )
    collector_slurm_partition: str = setting(
        "cpu", "collector_launcher=submitit: the SLURM partition of the collector jobs"
    )
    collector_slurm_timeout_min: int = setting(
        720, "collector_launcher=submitit: the collector jobs' time limit (minutes)"
    )
    collector_ray_address: Optional[str] = setting(
        None,
        "collector=ray: the Ray cluster to join (auto: the one this node belongs to; None: start a local instance)",
    )
    # the learner; a run that predates this setting read as ddpg (what every run did then)
    loss: str = setting(
        "ddpg",
        "the off-policy loss HER (and HERDT's curriculum feedback) trains with: ddpg (the HER paper's), td3 "
        "(twin Q heads, target policy smoothing, an actor update every second update, the action penalty) or "
        "sac (a TanhNormal actor, twin Q heads, TorchRL's learned temperature; explores by sampling, so "
        "random_action_prob and noise_std are unused); all with the clipped target",
        choices=("ddpg", "td3", "sac"),
    )
    # DDPG + HER, the HER paper's values
    buffer_size: int = setting(1_000_000, "replay capacity in transitions")
    gamma: float = setting(0.98, "discount")
    polyak: float = setting(0.95, "target networks: target <- polyak * target + (1 - polyak) * online, once per round")
    lr_actor: float = setting(1e-3, "actor Adam learning rate")
    lr_critic: float = setting(1e-3, "critic Adam learning rate")
    action_l2: float = setting(1.0, "weight of the actor's action penalty")
    random_action_prob: float = setting(0.3, "share of uniformly random actions while training")
    noise_std: float = setting(0.2, "Gaussian action noise while training")
    her_ratio: float = setting(0.8, "share of sampled transitions whose goal is relabelled")
    her_strategy: str = setting("future", "HER relabelling", choices=("future", "final", "episode"))
    replay_priority: str = setting(
        "uniform",
        "uniform, or energy (episodes drawn by the energy the object gained, HGG's default)",
        choices=("uniform", "energy"),
    )
    # The reference-faithful switches: the authors' HGG-based code does the second of each, and every
    # Fetch task preset sets it (AUTHORS_SETTINGS)
    normalizer_feed: str = setting(
        "episode",
        "normaliser fed every new transition (episode) or one HER-relabelled buffer sample per round (buffer)",
        choices=("episode", "buffer"),
    )
    init: str = setting(
        "torch",
        "linear-layer initialisation: torch (PyTorch's default) or xavier (zero biases)",
        choices=("torch", "xavier"),
    )
    clip_placement: str = setting(
        "target",
        "clip the whole target, clip(r + gamma Q') (target), or Q' alone (bootstrap)",
        choices=("target", "bootstrap"),
    )
    # 5 hides every push beyond ~5 cm while the object's scale is at its floor: interval FetchPush
    # learns only at 100 (benchmarks/studies/interval-push-levers.md)
    normalizer_clip: float = setting(
        5.0, "clip range of the normalised observations and goals, in running standard deviations (the HER paper's 5)"
    )
    hidden_size: int = setting(256, "width of the 3 hidden layers of both networks")
    # machinery
    device: str = setting("cpu", "torch device of the networks and the buffer")
    threads: int = setting(1, "torch threads")
    compile: bool = setting(
        False,
        "torch.compile the DDPG loss (its forward and backward), as TorchRL's sota recipes' compile option; "
        "the first update runs eager, the second compiles (minutes on a CPU)",
    )
    compile_backend: str = setting(
        "inductor",
        "compile=true: torch.compile's backend: inductor (generated kernels; a C++ compiler on a CPU) or "
        "aot_eager (traced forward and backward run by eager kernels: compiles in seconds, for checks)",
        choices=("inductor", "aot_eager"),
    )
    logger: str = setting(
        "none",
        "TorchRL's logger the metrics rows also go to (metrics.csv is always written): none, csv (TorchRL's "
        "CSVLogger, a file per metric under logs/), tensorboard or wandb (pip install 'torchrl_herdt[tensorboard]' / "
        "'[wandb]'; WANDB_MODE=offline needs no account)",
        choices=("none", "csv", "tensorboard", "wandb"),
    )
    wandb_project: str = setting(
        "torchrl_herdt", "W&B project of logger=wandb (one W&B run per out_dir; a resume continues it)"
    )
    out_dir: Optional[str] = setting(
        None, "run folder (None: runs/<task>-<algo>-<goal_distribution>-seed<seed>); with --multirun the sweep's folder"
    )
    # Any: hydra parses `true` as a bool and `auto` as a string; validate_config checks the value
    resume: Any = setting(
        False,
        "continue the run in out_dir from its checkpoint (true), or continue it if it has one and start it "
        "otherwise (auto: resubmitting a sweep) {false|true|auto}",
    )
    checkpoint_buffer: bool = setting(True, "save the replay buffer with each checkpoint (exact resume)")
    keep_policies: bool = setting(
        False,
        "keep each tested cycle's policy weights under policies/ (recipes/retest.py tests them again with more episodes)",
    )
    progress: bool = setting(True, "show a progress bar")
    herdt: HERDTConfig = setting(HERDTConfig, "curriculum settings")


def help_text() -> str:
    """Every setting with its default and description, as ``python recipes/train.py --help`` prints it."""
    lines = [
        "usage: python recipes/train.py [preset=NAME] [key=value ...]",
        "       python recipes/train.py --multirun [hydra/launcher=joblib|submitit_local|submitit_slurm|ray] key=a,b ...",
        "       (a hydra app: --hydra-help lists hydra's own flags and settings)",
        "",
        f"presets: {', '.join(PRESETS)}",
        "",
        "settings (key=value; nested as herdt.key=value):",
    ]

    def walk(cls, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            if f.name == "herdt":
                walk(HERDTConfig, f"{prefix}{f.name}.")
                continue
            default = f.default if f.default is not dataclasses.MISSING else None
            description = f.metadata.get("help", "")
            if "choices" in f.metadata:
                description += f" {{{'|'.join(f.metadata['choices'])}}}"
            lines.append(f"  {prefix + f.name:<30} {default!s:<20} {description}")

    walk(Config, "")
    return "\n".join(lines)


def setting_names() -> list[str]:
    """Every valid ``key`` of a ``key=value`` override, nested ones dotted."""
    top = [f.name for f in dataclasses.fields(Config) if f.name != "herdt"]
    return top + [f"herdt.{f.name}" for f in dataclasses.fields(HERDTConfig)]


# The settings of the authors' HGG-based code where they differ from Config's defaults (DESIGN
# 4.8-4.9): energy-prioritised replay, the normaliser fed one HER-relabelled buffer sample per
# episode, Xavier-uniform weights, the clip on the bootstrapped value. Every Fetch task preset
# carries them, because under the paper's protocol they are what learns the object tasks
# (benchmarks/studies/object-task-levers.md: standard Push 0.9 at 132.5k / 135k env steps, where
# Config's defaults are still at the base rate at 370k-425k; interval Push 0.9 on 3 seeds, where
# the defaults stay at 0.0 for 80 cycles). Config's own defaults stay the plain ones because the
# energy score assumes a goal in metres with a height axis, which a goal env in general has not.
AUTHORS_SETTINGS: dict[str, Any] = {
    "replay_priority": "energy",
    "normalizer_feed": "buffer",
    "init": "xavier",
    "clip_placement": "bootstrap",
}

# Per-task presets: the paper's protocol (its cycle counts and the goal distribution its
# experiments use) with the authors' settings. ``demo`` is the README's quick start: a short
# HERDT run on FetchReach, where every setting learns (within 1-2 cycles).
PRESETS: dict[str, dict[str, Any]] = {
    "FetchReach": {"task": "FetchReach", "cycles": 15, **AUTHORS_SETTINGS},
    "FetchPush": {"task": "FetchPush", "goal_distribution": "interval", "cycles": 80, **AUTHORS_SETTINGS},
    "FetchSlide": {"task": "FetchSlide", "goal_distribution": "interval", "cycles": 100, **AUTHORS_SETTINGS},
    "FetchPickAndPlace": {
        "task": "FetchPickAndPlace",
        "goal_distribution": "interval",
        "cycles": 100,
        **AUTHORS_SETTINGS,
    },
    "demo": {
        "task": "FetchReach",
        "algo": "herdt",
        "cycles": 4,
        "episodes_per_cycle": 25,
        "warmup_steps": 1000,
        "test_rollouts": 20,
        "buffer_size": 100_000,
        "herdt": {"num_tracks": 25, "population": 20, "generations": 10, "episodes_per_evaluation": 10},
    },
}


# The workers-equivalent protocol: WORKERS episodes side by side per round in one batched
# env, then updates_per_episode updates of batch WORKERS x 256 (what averaging the
# gradients of WORKERS HER workers amounts to), one target update per round. The samples
# per env step equal the single-worker protocol's (20 x 256 per episode); published
# DDPG+HER curves on the object tasks come from 8-19 such workers. ``preset=FetchPush-workers``
# is the task's preset under it, over a budget of ~500k env steps for Push, with the authors'
# settings as every task preset (under it too they learn standard Push sooner than the plain
# settings: 0.9 at 322k env steps against 456k-464k, benchmarks/studies/object-task-levers.md).
WORKERS = 8
_WORKERS_PROTOCOL = {"num_envs": WORKERS, "episodes_per_cycle": 6 * WORKERS, "batch_size": WORKERS * 256}
_WORKERS_CYCLES = {"FetchReach": 15, "FetchPush": 210, "FetchSlide": 420, "FetchPickAndPlace": 420}
PRESETS.update(
    {
        f"{task}-workers": {**PRESETS[task], **_WORKERS_PROTOCOL, "cycles": cycles}
        for task, cycles in _WORKERS_CYCLES.items()
    }
)


# One home for the default run folder: default_out_dir and hydra's run dir are both this.
RUN_DIR_PATTERN = "runs/{task}-{algo}-{goal_distribution}-seed{seed}"
#: hydra's multirun folder when ``out_dir`` is not given; each job is a sub-folder of it
SWEEP_DIR = "runs/multirun"
#: the name of the composed config in hydra's config store (``@hydra.main(config_name=...)``)
HYDRA_CONFIG_NAME = "train"
# hydra's command-line flags that take a value (``--cfg job``), and those that do not


#: A folder name's limit on the common filesystems is 255 bytes; a job's name longer than this
#: (a sweep with many fixed overrides) keeps its start and a digest of the whole name.
MAX_JOB_DIR_BYTES = 200


def job_dir_name(override_dirname: str) -> str:
    """A multirun job's folder name: its overrides, shortened (stably) when too long for a folder.

    Examples:
        >>> job_dir_name("algo=her,seed=0")
        'algo=her,seed=0'
        >>> name = job_dir_name(",".join(f"herdt.population={i}" for i in range(40)))
        >>> len(name.encode()) <= MAX_JOB_DIR_BYTES, name == job_dir_name(",".join(f"herdt.population={i}" for i in range(40)))
        (True, True)
    """
    if len(override_dirname.encode()) <= MAX_JOB_DIR_BYTES:
        return override_dirname
    digest = hashlib.sha1(override_dirname.encode()).hexdigest()[:12]
    head = override_dirname.encode()[: MAX_JOB_DIR_BYTES - len(digest) - 1].decode(errors="ignore")
    return f"{head}-{digest}"


def register_hydra_configs() -> None:
    """Puts the recipe's configs into hydra's config store (idempotent).

    - ``train_schema``: :class:`Config`, the typed schema every override is checked against;
    - group ``preset``: one entry per :data:`PRESETS` name, applied at the top level over the
      defaults (``preset=FetchPush-workers``);
    - ``train``: the composed config: schema, optional preset, then the command line; and
      hydra's own settings: the run folder is ``out_dir`` (default :data:`RUN_DIR_PATTERN`),
      a multirun's jobs are ``<out_dir or SWEEP_DIR>/<the job's overrides>`` (stable across
      resubmissions, so ``resume=auto`` finds each job's checkpoint; the settings that may
      change on a resume are left out of the name; :func:`job_dir_name` shortens a name too
      long for a folder), no working-directory change, no job log
      files or ``.hydra`` copies in the run folder (``config.yaml`` is the run's record).
    """
    from hydra.core.config_store import ConfigStore

    if not OmegaConf.has_resolver("herdt_run_dir"):
        # the given out_dir, else the default folder (an interpolation cannot say "or")
        OmegaConf.register_new_resolver("herdt_run_dir", lambda out_dir, default: out_dir if out_dir else default)
    if not OmegaConf.has_resolver("herdt_job_dir"):
        OmegaConf.register_new_resolver("herdt_job_dir", job_dir_name)
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=Config)
    for name, preset in PRESETS.items():
        cs.store(group="preset", name=name, node=preset, package="_global_")
    default_dir = RUN_DIR_PATTERN.format(**{k: "${%s}" % k for k in ("task", "algo", "goal_distribution", "seed")})
    cs.store(
        name=HYDRA_CONFIG_NAME,
        node={
            "defaults": ["train_schema", {"preset": None}, {"override hydra/job_logging": "none"}, "_self_"],
            "hydra": {
                "run": {"dir": "${herdt_run_dir:${out_dir},%s}" % default_dir},
                "sweep": {
                    "dir": "${herdt_run_dir:${out_dir},%s}" % SWEEP_DIR,
                    "subdir": "${herdt_job_dir:${hydra.job.override_dirname}}",
                },
                "job": {"chdir": False, "config": {"override_dirname": {"exclude_keys": list(_RESUMABLE)}}},
                "output_subdir": None,
            },
        },
    )


def _setting_helps() -> dict[str, str]:
    """Every setting's one-line description, by its dotted name."""
    helps = {f.name: f.metadata.get("help", "") for f in dataclasses.fields(Config) if f.name != "herdt"}
    helps.update({f"herdt.{f.name}": f.metadata.get("help", "") for f in dataclasses.fields(HERDTConfig)})
    return helps


def closest_settings(key: str, *, limit: int = 4) -> list[str]:
    """The settings a mistyped ``key`` most likely means, best first: names that contain it or
    that it contains (``population`` -> ``herdt.population``, ``max_cycles`` -> ``cycles``),
    similar names (``cycels`` -> ``cycles``), then settings whose description says it
    (``learning_rate`` -> ``lr_actor``, ``lr_critic``: "actor Adam learning rate").

    Examples:
        >>> closest_settings("learning_rate")
        ['lr_actor', 'lr_critic']
        >>> closest_settings("cycels")
        ['cycles']
    """
    import re

    helps = _setting_helps()
    leaf = key.rpartition(".")[2]
    leaves = {name: name.rpartition(".")[2] for name in helps}
    names = []
    if len(leaf) >= 2:  # one letter is in too many names to say anything
        names += [n for n, short in leaves.items() if leaf in short or len(short) >= 3 and short in leaf]
    # compared without the herdt. prefix, which would make every curriculum setting look alike
    similar = difflib.get_close_matches(leaf, list(leaves.values()), n=limit, cutoff=0.7)
    names += [n for short in similar for n, s in leaves.items() if s == short]
    if len(leaf) >= 3:
        phrase = re.compile(rf"\b{re.escape(leaf.replace('_', ' '))}\b", re.IGNORECASE)
        names += [n for n, text in helps.items() if phrase.search(text)]
    return list(dict.fromkeys(names))[:limit]


def _either(names: Sequence[str]) -> str:
    quoted = [repr(n) for n in names]
    return quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"


def _check_keys(overrides: Sequence[str]) -> None:
    """Unknown keys name the closest valid ones (hydra's own message lists none)."""
    bad = [a for a in overrides if "=" not in a]
    if bad:
        raise ValueError(f"arguments must be key=value overrides, got {bad} (--help lists the settings).")
    # hydra's "++key=value" (add or override) sets a setting as "key=value" does
    keys = [a.split("=", 1)[0].removeprefix("++") for a in overrides]
    keys = [k for k in keys if not k.startswith(("hydra.", "hydra/")) and k != "preset"]
    valid = setting_names()
    unknown = [k for k in keys if k not in valid and k != "herdt"]
    if unknown:
        hints = [
            f"{k!r} (did you mean {_either(close)}?)" if (close := closest_settings(k)) else repr(k) for k in unknown
        ]
        raise ValueError(f"unknown setting {', '.join(hints)}; python recipes/train.py --help lists every setting.")
    # a --multirun sweeps presets as it sweeps values: preset=FetchReach,FetchPush
    presets = [p for a in overrides if a.startswith("preset=") for p in a.split("=", 1)[1].split(",")]
    unknown_presets = [p for p in presets if p not in PRESETS]
    if unknown_presets:
        raise ValueError(f"unknown preset {unknown_presets[0]!r}; choose one of {sorted(PRESETS)}.")


def _accepted_values(name: str) -> str:
    """What a setting's values are, in words (``seed`` -> ``"an integer"``)."""
    owner, _, key = name.rpartition(".")
    hints = typing.get_type_hints(HERDTConfig if owner == "herdt" else Config)
    kind = hints.get(key)
    if kind is HERDTConfig:
        return "no value of its own: set its fields one by one (herdt.population=20)"
    args = typing.get_args(kind)
    optional = type(None) in args
    if optional:
        kind = next(a for a in args if a is not type(None))
    words = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(kind, "another value")
    return f"{words} or null" if optional else words


def _bad_value(err: BaseException, overrides: Sequence[str]) -> str | None:
    """Hydra's "could not be converted" error, said in the recipe's words: the override, what
    its setting takes, what it got; ``None`` for any other error."""
    from omegaconf.errors import ValidationError

    cause = err.__cause__
    key = getattr(cause, "full_key", None)
    if not isinstance(cause, ValidationError) or key not in [*setting_names(), "herdt"]:
        return None
    given = [a for a in overrides if a.split("=", 1)[0] == key]
    override = given[-1] if given else f"{key}={cause.value}"
    return f"{override}: {key} takes {_accepted_values(key)} (got {cause.value!r}); see python recipes/train.py --help"


def saved_config(saved: dict[str, Any]) -> Config:
    """The :class:`Config` a run recorded (its ``config.yaml`` or its checkpoint's ``config``): a
    setting it predates takes its default, one no longer in :class:`Config` is dropped."""
    herdt = {k: v for k, v in (saved.get("herdt") or {}).items() if k in HERDTConfig.__dataclass_fields__}
    top = {k: v for k, v in saved.items() if k in Config.__dataclass_fields__ and k != "herdt"}
    return Config(**top, herdt=HERDTConfig(**herdt))


def config_from_hydra(composed) -> Config:
    """The validated :class:`Config` of a config hydra composed (the ``hydra`` node dropped)."""
    composed = (
        OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]) if "hydra" in composed else composed
    )
    config: Config = OmegaConf.to_object(composed)
    validate_config(config)
    return config


def parse_config(argv: Sequence[str] = ()) -> Config:
    """Builds a :class:`Config` from ``key=value`` overrides, composed by hydra as the command
    line is: the defaults, then ``preset=NAME`` (a :data:`PRESETS` entry), then the overrides.

    A key given twice takes its last value (a sweep's shared overrides after a variant's).

    Raises:
        ValueError: an unknown key, preset or value, or an override of the wrong type.
    """
    from hydra import compose, initialize
    from hydra.errors import HydraException

    argv = list(argv)
    _check_keys(argv)
    presets = [a for a in argv if a.startswith("preset=")]
    # hydra takes one option per group: the last preset given is the one
    argv = [a for a in argv if not a.startswith("preset=")] + presets[-1:]
    register_hydra_configs()
    try:
        with initialize(version_base=None, config_path=None):
            composed = compose(config_name=HYDRA_CONFIG_NAME, overrides=argv)
    except HydraException as err:  # hydra names the override; its cause says what is wrong with it
        cause = f": {err.__cause__}" if err.__cause__ else ""
        raise ValueError(_bad_value(err, argv) or f"bad override: {err}{cause}") from err
    return config_from_hydra(composed)


def exit_with_error(err: BaseException) -> NoReturn:
    """Prints ``error: <message>`` on one line to stderr and exits with status 2 (bad usage)."""
    print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
    raise SystemExit(2)


def _option_fields(cfg: Config):
    """``(dotted name, choices, value)`` of every setting that names an option."""
    for owner, prefix in ((cfg, ""), (cfg.herdt, "herdt.")):
        for f in dataclasses.fields(owner):
            if "choices" in f.metadata:
                yield prefix + f.name, f.metadata["choices"], getattr(owner, f.name)


def _default_of(name: str) -> Any:
    owner, _, key = name.rpartition(".")
    cls = HERDTConfig if owner == "herdt" else Config
    return next(f.default for f in dataclasses.fields(cls) if f.name == key)


def validate_config(cfg: Config) -> None:
    """Raises ``ValueError`` naming the first setting that cannot work."""
    # the task itself is looked up in the task registry when the run starts (it may be any
    # gymnasium id, which needs gymnasium to check)
    if not cfg.task:
        raise ValueError("task must name a task.")
    if cfg.resume not in RESUME_MODES or isinstance(cfg.resume, (int, float)) and not isinstance(cfg.resume, bool):
        raise ValueError(f"resume must be one of false, true, auto; got {cfg.resume!r}.")
    for name, choices, value in _option_fields(cfg):
        if value not in choices and not (value is None and _default_of(name) is None):
            raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}; got {value!r}.")
    positive = (
        "cycles",
        "episodes_per_cycle",
        "batch_size",
        "test_rollouts",
        "test_every",
        "num_envs",
        "buffer_size",
        "hidden_size",
        "threads",
        "normalizer_clip",
    )
    for name in positive:
        if getattr(cfg, name) <= 0:
            raise ValueError(f"{name} must be positive, got {getattr(cfg, name)}.")
    for name in ("updates_per_episode", "warmup_steps", "action_l2", "noise_std"):
        if getattr(cfg, name) < 0:
            raise ValueError(f"{name} must be non-negative, got {getattr(cfg, name)}.")
    for name in ("her_ratio", "random_action_prob"):
        if not 0.0 <= getattr(cfg, name) <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {getattr(cfg, name)}.")
    if not 0.0 < cfg.gamma < 1.0:
        raise ValueError(f"gamma must lie in (0, 1), got {cfg.gamma}.")
    if not 0.0 <= cfg.polyak < 1.0:
        raise ValueError(f"polyak must lie in [0, 1), got {cfg.polyak}.")
    if cfg.episodes_per_cycle % cfg.num_envs:
        raise ValueError(
            f"episodes_per_cycle ({cfg.episodes_per_cycle}) must be a multiple of num_envs ({cfg.num_envs})."
        )
    if cfg.collection == "async" and cfg.collector != "single":
        raise ValueError(
            f"collection=async plays the rounds in one process of its own; it needs collector=single, got {cfg.collector}."
        )
    if cfg.algo in ("herdt", "hgg") and not envs_in_learner(cfg):
        # HERDT's tracks and HGG's pool live in the learner, with the critic that scores their goals
        where = f"collector={cfg.collector}" if cfg.collector != "single" else f"collection={cfg.collection}"
        name = {"herdt": "HERDT's curriculum", "hgg": "HGG's goal generation"}[cfg.algo]
        raise ValueError(
            f"{where} runs algo=her only: {name} steps with the env in this process (collector=single collection=sync)."
        )
    if cfg.collector != "single":
        if cfg.collector_workers < 1 or cfg.num_envs % cfg.collector_workers:
            raise ValueError(
                f"collector={cfg.collector} splits num_envs ({cfg.num_envs}) evenly among collector_workers "
                f"({cfg.collector_workers}): make num_envs a multiple of it."
            )
        if (
            cfg.collector == "distributed"
            and cfg.collector_launcher == "submitit"
            and importlib.util.find_spec("submitit") is None
        ):
            raise ValueError("collector_launcher=submitit needs the submitit package: pip install -e '.[launchers]'.")
        if cfg.collector == "ray" and importlib.util.find_spec("ray") is None:
            raise ValueError("collector=ray needs the ray package: pip install -e '.[ray]'.")
    if cfg.logger in ("tensorboard", "wandb") and importlib.util.find_spec(cfg.logger) is None:
        raise ValueError(f"logger={cfg.logger} needs the {cfg.logger} package: pip install -e '.[{cfg.logger}]'.")
    h = cfg.herdt
    if h.num_tracks <= 0 or h.n_recursive < 1 or h.grid_cells < 2 or h.population < 2 or not 0 <= h.bracket_share <= 1:
        raise ValueError(f"herdt settings out of range: {h}.")
    if h.step is not None and h.step <= 0:
        raise ValueError(f"herdt.step must be positive, got {h.step}.")
    if h.q_scale is not None and h.q_scale <= 0:
        raise ValueError(f"herdt.q_scale must be positive, got {h.q_scale}.")


RESUME_MODES = (False, True, "auto")


def envs_in_learner(cfg: Config) -> bool:
    """Whether the training envs step in the learner's process (otherwise worker processes or
    nodes build and step their own)."""
    return cfg.collector == "single" and cfg.collection == "sync"


# Settings that may change between a run and its resumption without changing its results.
_RESUMABLE = (
    "resume",
    "progress",
    "cycles",
    "out_dir",
    "logger",
    "wandb_project",
    "device",
    "threads",
    "compile",
    "compile_backend",
    # where the test episodes are played, not what they measure; which cycles' weights are kept for a retest
    "evaluation",
    "keep_policies",
    # where the distributed or Ray collector's workers run, not what they play
    "collector_launcher",
    "collector_slurm_partition",
    "collector_slurm_timeout_min",
    "collector_ray_address",
)


#: The algorithms the ``herdt.*`` settings do not touch (HGG's goals come from its pool, not from trees).
_ALGOS_WITHOUT_CURRICULUM = ("her", "hgg")


def run_defining_settings(d: dict[str, Any]) -> dict[str, Any]:
    """The flattened settings of a config dict that define a run's results."""
    d = {k: v for k, v in d.items() if k not in _RESUMABLE}
    if d.get("algo") in _ALGOS_WITHOUT_CURRICULUM:  # the herdt.* settings touch a HERDT run only
        d.pop("herdt", None)
    flat = {}
    for key, value in d.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    return flat


def config_hash(cfg: Config) -> str:
    """A short hash of the settings that define a run (a label; resumption checks :func:`config_differences`).

    Settings at their default are left out: a setting added to the recipe later leaves the hash
    of a run that keeps its default (what the run did before the setting existed) as it was."""
    default = run_defining_settings(dataclasses.asdict(Config(algo=cfg.algo)))
    d = {k: v for k, v in run_defining_settings(dataclasses.asdict(cfg)).items() if k not in default or default[k] != v}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _setting_differences(stored: dict[str, Any], cfg: Config) -> list[tuple[str, str, Any, Any]]:
    """``(key, kind, stored value, cfg's value)`` of each run-defining setting in which ``cfg``
    differs from a stored config; ``kind`` is ``"changed"``, ``"added"`` (``stored`` predates
    the setting and ``cfg`` leaves its default) or ``"removed"`` (no longer a setting).

    The curriculum settings of a side whose ``algo`` is not ``herdt`` are not compared: they do
    not touch a HER or HGG run, and ``algo`` itself is the difference there.
    """
    old = run_defining_settings(stored)
    new = run_defining_settings(dataclasses.asdict(cfg))
    default = run_defining_settings(dataclasses.asdict(Config(algo=cfg.algo)))
    valid = set(setting_names())
    diffs = []
    for key in sorted(set(old) | set(new)):
        if key not in new:
            if key not in valid and not (key.startswith("herdt.") and cfg.algo in _ALGOS_WITHOUT_CURRICULUM):
                diffs.append((key, "removed", old[key], None))
        elif key not in old:
            dropped_for_algo = key.startswith("herdt.") and stored.get("algo") in _ALGOS_WITHOUT_CURRICULUM
            if not dropped_for_algo and new[key] != default.get(key):
                diffs.append((key, "added", default.get(key), new[key]))
        elif old[key] != new[key]:
            diffs.append((key, "changed", old[key], new[key]))
    return diffs


def config_differences(stored: dict[str, Any], cfg: Config) -> list[str]:
    """The run-defining settings in which ``cfg`` differs from a checkpoint's stored config.

    A setting missing from ``stored`` was added to :class:`Config` after the checkpoint was
    written; it counts as equal when ``cfg`` keeps its default, because a new setting's
    default reproduces what the recipe did before it existed (the rule for adding one).
    The curriculum settings are compared only when both sides run ``algo=herdt``.
    """
    words = {
        "removed": "{key} (no longer a setting; checkpoint has {old!r})",
        "added": "{key}: checkpoint predates it (default {old!r}), this run has {new!r}",
        "changed": "{key}: checkpoint has {old!r}, this run has {new!r}",
    }
    return [words[kind].format(key=key, old=old, new=new) for key, kind, old, new in _setting_differences(stored, cfg)]


def default_out_dir(cfg: Config) -> str:
    return RUN_DIR_PATTERN.format(task=cfg.task, algo=cfg.algo, goal_distribution=cfg.goal_distribution, seed=cfg.seed)
