"""Configuration of the HER / HERDT recipes: the settings' schema, hydra's config groups, the checks.

The recipe is a hydra app (TorchRL's convention for recipes) over the structured config below
and the config groups of ``recipes/conf``: ``python recipes/train.py preset=FetchPush algo=herdt
seed=1 herdt.n_recursive=2`` composes :class:`Config`, the task's recommended settings
(``settings=recommended|authors|plain``), the protocol (``protocol=single|workers``), the preset
(a YAML file of ``conf/preset``), then the command line's overrides, so a mistyped key or a
value of the wrong type fails before anything runs (an option's values are a :class:`Choice`
that OmegaConf checks). ``--multirun`` sweeps go through hydra's launchers (local, joblib,
submitit for SLURM, Ray); each job's run folder is ``<hydra.sweep.dir>/<its overrides>``,
stable across resubmissions, and ``resume=auto`` continues the jobs that left a checkpoint
(docs/running-at-scale.md).

A run's ``config.yaml`` spells out every setting, so it replays the same whatever the
defaults or the recommendations become. What is kept of our own, because hydra does not do it:
one line naming the bad setting (with a "did you mean"; the command line's checks of its task
and run folder are :mod:`recipes.command_line`'s), the settings' descriptions in ``--help``,
and :func:`parse_config`, the same composition for programmatic callers (the tests).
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
from enum import Enum
from pathlib import Path
from typing import Any, Callable, NoReturn, Optional, Sequence

from omegaconf import OmegaConf

from recipes.task_facts import builtin_task


class Choice(str, Enum):
    """The values of a setting that names an option, as its annotation: OmegaConf checks an
    override against them (by name, which is the value). A :class:`Config` that leaves the
    composition holds each option as its plain string (:func:`config_from_hydra`), what the
    library's components take and a torch checkpoint can store; a member that does reach a
    string's place (an OmegaConf node of a config) reads as its value (``f"{Algo.her}"`` is
    ``her``, ``Algo.her == "her"``)."""

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    def __repr__(self) -> str:  # messages quote a setting's value as they quote a string's
        return repr(self.value)


def _choice(name: str, *values: str) -> type[Choice]:
    return Choice(name, [(v, v) for v in values], module=__name__, qualname=name)


# the library's lists of these values are checked against them by the tests, since importing
# the library here would make every command-line error wait for torch
Algo = _choice("Algo", "her", "herdt", "hgg")
GoalDistribution = _choice("GoalDistribution", "standard", "interval", "obstacle")
Evaluation = _choice("Evaluation", "sync", "async")
Collector = _choice("Collector", "single", "multiprocess", "distributed", "ray")
Collection = _choice("Collection", "sync", "async")
CollectorLauncher = _choice("CollectorLauncher", "mp", "submitit")
Loss = _choice("Loss", "ddpg", "td3", "sac")
HERStrategy = _choice("HERStrategy", "future", "final", "episode")
ReplayPriority = _choice("ReplayPriority", "uniform", "energy")
NormalizerFeed = _choice("NormalizerFeed", "episode", "buffer")
Init = _choice("Init", "torch", "xavier")
ClipPlacement = _choice("ClipPlacement", "target", "bootstrap")
CompileBackend = _choice("CompileBackend", "inductor", "aot_eager")
Logger = _choice("Logger", "none", "csv", "tensorboard", "wandb")
GridKind = _choice("GridKind", "authors", "fit")
GridReward = _choice("GridReward", "negative_distance", "inverse_distance")
Handover = _choice("Handover", "cell", "distance")
Anchor = _choice("Anchor", "track", "episode")
TreeKind = _choice("TreeKind", "per_pair", "goal_conditioned")
EarlyStop = _choice("EarlyStop", "shortest", "greedy", "fitness", "none")


def setting(default: Any, help: str):
    """A config field with its one-line description (printed by ``--help``)."""
    if isinstance(default, type):  # a nested settings dataclass
        return field(default_factory=default, metadata={"help": help})
    return field(default=default, metadata={"help": help})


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
    grid: Optional[GridKind] = setting(
        None,
        "goal grid: authors (10 cm world cells) or fit (None: authors on Fetch, fit on Point)",
    )
    grid_cells: int = setting(20, "cells per axis of a fit grid")
    grid_padding: float = setting(0.1, "a fit grid's margin, as a share of the start/target box")
    # -||s - g|| is what the authors' code uses without obstacles; it evolves trees that
    # reach far more targets than Eq. 5 (benchmarks/studies/warm-up.md)
    grid_reward: GridReward = setting(
        "negative_distance",
        "grid reward during evolution: -||s - g|| or Eq. 5",
    )
    # with the authors' 10 cm cells most tracks circle their target forever under "distance"
    handover: Handover = setting(
        "cell",
        "a track is done when its point is in the target's cell (cell) or within the threshold (distance)",
    )
    anchor: Anchor = setting(
        "track",
        "hand out the track's point (track) or its progress added to the episode's start (episode)",
    )
    tree: TreeKind = setting(
        "per_pair",
        "one tree per track (per_pair, the paper's) or one goal-conditioned tree for every track (goal_conditioned)",
    )
    population: int = setting(50, "grammatical-evolution population per track")
    # beyond the paper (all random, stop at the maximum return): measured in benchmarks/studies/warm-up.md
    bracket_share: float = setting(
        0.5, "share of each initial population seeded with a bracket tree around the target (paper: 0)"
    )
    early_stop: EarlyStop = setting(
        "shortest",
        "a track's evolution stops once a tree walks a shortest path (shortest) or attains the maximum return (greedy)",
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
    algo: Algo = setting(
        "her",
        "her (DDPG + HER), herdt (adds the warm-up and the curriculum) or hgg (HER with Hindsight Goal "
        "Generation's goals: achieved goals matched to each cycle's episodes, Ren et al. 2019)",
    )
    goal_distribution: GoalDistribution = setting(
        "standard",
        "standard (the env's), interval (the HGG protocol the paper uses) or obstacle (the interval setting "
        "with a fixed box between the object and its goals; FetchPush, FetchPickAndPlace)",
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
    evaluation: Evaluation = setting(
        "sync",
        "sync (a cycle's test episodes are played here before the next cycle starts) or async (a process of "
        "its own plays them from a copy of the cycle's weights while training goes on: the same success rate, "
        "known a cycle or so later; the test episodes leave the learner's critical path on two cores)",
    )
    num_envs: int = setting(1, "episodes played side by side per round in one batched env")
    # where those episodes are played; every round waits for all of them, so the protocol (and
    # the learning curve, up to the exploration's random streams) is the same whichever is used
    collector: Collector = setting(
        "single",
        "who steps the training envs: single (this process), multiprocess (collector_workers processes on "
        "this machine), distributed (collector_workers torch.distributed nodes started by collector_launcher) "
        "or ray (collector_workers Ray actors on the cluster collector_ray_address names), "
        "each stepping num_envs / collector_workers envs; algo=her only",
    )
    collector_workers: int = setting(2, "processes, nodes or Ray actors of collector=multiprocess|distributed|ray")
    collection: Collection = setting(
        "sync",
        "sync (each round is played by the policy of the last updates) or async (one process beside the "
        "learner plays the next round while the learner trains on the last: collection and updates overlap, "
        "the policy lags by at most one round); async needs collector=single and algo=her",
    )
    collector_launcher: CollectorLauncher = setting(
        "mp",
        "collector=distributed: mp (processes on this machine) or submitit (SLURM jobs)",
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
    loss: Loss = setting(
        "ddpg",
        "the off-policy loss HER (and HERDT's curriculum feedback) trains with: ddpg (the HER paper's), td3 "
        "(twin Q heads, target policy smoothing, an actor update every second update, the action penalty) or "
        "sac (a TanhNormal actor, twin Q heads, TorchRL's learned temperature; explores by sampling, so "
        "random_action_prob and noise_std are unused); all with the clipped target",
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
    her_strategy: HERStrategy = setting("future", "HER relabelling")
    replay_priority: ReplayPriority = setting(
        "uniform",
        "uniform, or energy (episodes drawn by the energy the object gained, HGG's default)",
    )
    # The reference-faithful switches: the authors' HGG-based code does the second of each, and every
    # Fetch task preset sets it (AUTHORS_SETTINGS)
    normalizer_feed: NormalizerFeed = setting(
        "episode",
        "normaliser fed every new transition (episode) or one HER-relabelled buffer sample per round (buffer)",
    )
    init: Init = setting(
        "torch",
        "linear-layer initialisation: torch (PyTorch's default) or xavier (zero biases)",
    )
    clip_placement: ClipPlacement = setting(
        "target",
        "clip the whole target, clip(r + gamma Q') (target), or Q' alone (bootstrap)",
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
    parallel_update: bool = setting(
        False,
        "loss=ddpg: each update's actor loss and backward pass in a thread of their own beside the critic's "
        "(the same gradients bit for bit; faster where a core is free, e.g. collection=async on 2 cores)",
    )
    compile: bool = setting(
        False,
        "torch.compile the DDPG loss (its forward and backward), as TorchRL's sota recipes' compile option; "
        "the first update runs eager, the second compiles (minutes on a CPU)",
    )
    compile_backend: CompileBackend = setting(
        "inductor",
        "compile=true: torch.compile's backend: inductor (generated kernels; a C++ compiler on a CPU) or "
        "aot_eager (traced forward and backward run by eager kernels: compiles in seconds, for checks)",
    )
    logger: Logger = setting(
        "none",
        "TorchRL's logger the metrics rows also go to (metrics.csv is always written): none, csv (TorchRL's "
        "CSVLogger, a file per metric under logs/), tensorboard or wandb (pip install 'torchrl_herdt[tensorboard]' / "
        "'[wandb]'; WANDB_MODE=offline needs no account)",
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


def _choices_of(cls, name: str) -> Optional[tuple[str, ...]]:
    """The values a setting that names an option takes (``None``: not such a setting)."""
    kind = typing.get_type_hints(cls).get(name)
    kind = next((a for a in typing.get_args(kind) if a is not type(None)), kind)  # Optional[X] -> X
    return tuple(c.value for c in kind) if isinstance(kind, type) and issubclass(kind, Choice) else None


def help_text() -> str:
    """Every setting with its default and description: ``python recipes/train.py --help``
    prints it through hydra's help template (:func:`register_hydra_configs`), after the
    config groups."""
    lines = ["settings (key=value; nested as herdt.key=value):"]

    def walk(cls, prefix: str) -> None:
        for f in dataclasses.fields(cls):
            if f.name == "herdt":
                walk(HERDTConfig, f"{prefix}{f.name}.")
                continue
            default = f.default if f.default is not dataclasses.MISSING else None
            description = f.metadata.get("help", "")
            if choices := _choices_of(cls, f.name):
                description += f" {{{'|'.join(choices)}}}"
            if cls is Config and f.name in AUTHORS_SETTINGS:
                description += f" (settings=recommended: {AUTHORS_SETTINGS[f.name]} on a goal with a height, Fetch's)"
            lines.append(f"  {prefix + f.name:<30} {default!s:<20} {description}")

    walk(Config, "")
    return "\n".join(lines)


def setting_names() -> list[str]:
    """Every valid ``key`` of a ``key=value`` override, nested ones dotted."""
    top = [f.name for f in dataclasses.fields(Config) if f.name != "herdt"]
    return top + [f"herdt.{f.name}" for f in dataclasses.fields(HERDTConfig)]


# --------------------------------------------------------------------------- config groups
#: The recipe's hydra config folder: the ``preset`` and ``protocol`` groups, one YAML file per
#: option (a preset of one's own is a file there: no Python).
CONF_DIR = Path(__file__).resolve().parent / "conf"

# The settings of the authors' HGG-based code where they differ from Config's defaults (DESIGN
# 4.8-4.9): energy-prioritised replay, the normaliser fed one HER-relabelled buffer sample per
# episode, Xavier-uniform weights, the clip on the bootstrapped value. Under the paper's
# protocol they are what learns the object tasks (benchmarks/studies/object-task-levers.md:
# standard Push 0.9 at 132.5k / 135k env steps, where the plain settings are still at the base
# rate at 370k-425k; interval Push 0.9 on 3 seeds, where the plain ones stay at 0.0 for 80
# cycles), so they are the recommended settings of every task whose goal has a height axis
# (the Fetch tasks). Config's own field defaults stay the plain ones: the energy score assumes
# a goal in metres with a height axis, which a goal env in general has not.
AUTHORS_SETTINGS: dict[str, Any] = {
    "replay_priority": "energy",
    "normalizer_feed": "buffer",
    "init": "xavier",
    "clip_placement": "bootstrap",
}

#: The ``settings`` group: ``recommended`` (the default: the task's recommended settings, see
#: :func:`recommended_setting`), ``authors`` (:data:`AUTHORS_SETTINGS`, whatever the task) and
#: ``plain`` (Config's field defaults, whatever the task). Each sets only the four keys of
#: :data:`AUTHORS_SETTINGS`, and a preset or the command line still has the last word on them.
SETTINGS = ("recommended", "authors", "plain")
#: The config groups a command line chooses from (``group=option``).
CONFIG_GROUPS = ("preset", "protocol", "settings")


def group_options(group: str) -> list[str]:
    """The options of a config group (``preset``: one per YAML file of ``conf/preset``).

    Examples:
        >>> group_options("protocol")
        ['single', 'workers']
        >>> "FetchPush-workers" in group_options("preset")
        True
    """
    if group == "settings":
        return list(SETTINGS)
    return sorted(p.stem for p in (CONF_DIR / group).glob("*.yaml"))


def preset_task(name: str) -> Optional[str]:
    """The task preset ``name`` sets (``None``: none), read from its YAML file and those of the
    presets its defaults list names, without composing it (a composition costs tens of ms)."""
    preset = OmegaConf.load(CONF_DIR / "preset" / f"{name}.yaml")
    if "task" in preset:
        return preset.task
    included = [d for d in preset.get("defaults", []) if isinstance(d, str) and d != "_self_"]
    return next((task for d in reversed(included) if (task := preset_task(d)) is not None), None)


def recommended_setting(task: str, key: str) -> Any:
    """The value of one of :data:`AUTHORS_SETTINGS`'s keys that ``settings=recommended`` gives
    ``task``: the authors' where the task's goal has a height axis (the Fetch tasks, the only
    ones on which they were measured), else Config's plain default.

    Examples:
        >>> recommended_setting("FetchPush", "replay_priority"), recommended_setting("Point2D", "replay_priority")
        ('energy', 'uniform')
    """
    facts = builtin_task(task)
    if facts is not None and facts.height_dim is not None:
        return AUTHORS_SETTINGS[key]
    return str(_default_of(key))


# One home for the default run folder: default_out_dir and hydra's run dir are both this.
RUN_DIR_PATTERN = "runs/{task}-{algo}-{goal_distribution}-seed{seed}"
#: hydra's multirun folder when ``out_dir`` is not given; each job is a sub-folder of it
SWEEP_DIR = "runs/multirun"
#: the name of the composed config in hydra's config store (``@hydra.main(config_name=...)``)
HYDRA_CONFIG_NAME = "train"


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


USAGE = """usage: python recipes/train.py [group=option ...] [key=value ...]
       python recipes/train.py --multirun [hydra/launcher=joblib|submitit_local|submitit_slurm|ray] key=a,b ...
       (a hydra app: --hydra-help lists hydra's own flags and settings)"""


def _help_template() -> str:
    """hydra's ``--help`` page: the usage, the config groups (hydra fills in their options) and
    every setting (:func:`help_text`), escaped for hydra's template and OmegaConf."""
    settings = help_text().replace("$", "$$").replace("${", "\\${")
    groups = (
        "config groups (group=option):\n"
        "  preset: a task under the paper's protocol (its cycles and goals), or the README's demo\n"
        "  protocol: single (the default: one episode per round) or workers (8 side by side, batches of 8 x 256)\n"
        "  settings: recommended (the default: the task's measured best, the authors' four on the Fetch tasks),\n"
        "            authors (those four on any task) or plain (the settings' own defaults)\n\n"
        "$APP_CONFIG_GROUPS"
    )
    return f"{USAGE}\n\n{groups}\n{settings}\n"


def register_hydra_configs() -> None:
    """Puts the recipe's configs into hydra's config store (idempotent); the ``preset`` and
    ``protocol`` groups are the YAML files of :data:`CONF_DIR`.

    - ``train_schema``: :class:`Config`, the typed schema every override is checked against
      (an option's values by its :class:`Choice`);
    - group ``settings``: :data:`SETTINGS`; ``recommended`` resolves each key by
      :func:`recommended_setting` once the task is known, so a preset's or the command
      line's value of that key wins;
    - ``train``: the composed config: the schema, ``settings=recommended``,
      ``protocol=single``, an optional preset, then the command line; and hydra's own
      settings: the run folder is ``out_dir`` (default :data:`RUN_DIR_PATTERN`), a multirun's
      jobs are ``<out_dir or SWEEP_DIR>/<the job's overrides>`` (stable across resubmissions,
      so ``resume=auto`` finds each job's checkpoint; the settings that may change on a resume
      are left out of the name; :func:`job_dir_name` shortens a name too long for a folder),
      no working-directory change, no job log files or ``.hydra`` copies in the run folder
      (``config.yaml`` is the run's record), and ``--help`` from :func:`_help_template`.
    """
    from hydra.core.config_store import ConfigStore

    if not OmegaConf.has_resolver("herdt_run_dir"):
        # the given out_dir, else the default folder (an interpolation cannot say "or")
        OmegaConf.register_new_resolver("herdt_run_dir", lambda out_dir, default: out_dir if out_dir else default)
    if not OmegaConf.has_resolver("herdt_job_dir"):
        OmegaConf.register_new_resolver("herdt_job_dir", job_dir_name)
    if not OmegaConf.has_resolver("herdt_recommended"):
        OmegaConf.register_new_resolver("herdt_recommended", recommended_setting)
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=Config)
    settings = {
        "recommended": {key: "${herdt_recommended:${task},%s}" % key for key in AUTHORS_SETTINGS},
        "authors": dict(AUTHORS_SETTINGS),
        "plain": {},  # the schema's defaults
    }
    for name in SETTINGS:
        cs.store(group="settings", name=name, node=settings[name], package="_global_")
    default_dir = RUN_DIR_PATTERN.format(**{k: "${%s}" % k for k in ("task", "algo", "goal_distribution", "seed")})
    defaults = [
        "train_schema",
        {"settings": "recommended"},
        {"protocol": "single"},
        {"preset": None},
        {"override hydra/job_logging": "none"},
        "_self_",
    ]
    cs.store(
        name=HYDRA_CONFIG_NAME,
        node={
            "defaults": defaults,
            "hydra": {
                "run": {"dir": "${herdt_run_dir:${out_dir},%s}" % default_dir},
                "sweep": {
                    "dir": "${herdt_run_dir:${out_dir},%s}" % SWEEP_DIR,
                    "subdir": "${herdt_job_dir:${hydra.job.override_dirname}}",
                },
                "job": {"chdir": False, "config": {"override_dirname": {"exclude_keys": list(_RESUMABLE)}}},
                "output_subdir": None,
                "help": {"app_name": "train", "template": _help_template()},
            },
        },
    )


def hydra_app(task_function: Callable[[Any], None]) -> Callable[[], None]:
    """``task_function`` as the recipe's hydra app (``hydra.main`` over :data:`CONF_DIR` and
    the ``train`` config); calling it reads ``sys.argv`` as hydra does."""
    import hydra

    register_hydra_configs()
    return hydra.main(version_base=None, config_path=str(CONF_DIR), config_name=HYDRA_CONFIG_NAME)(task_function)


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
    keys = [k for k in keys if not k.startswith(("hydra.", "hydra/")) and k not in CONFIG_GROUPS]
    valid = setting_names()
    unknown = [k for k in keys if k not in valid and k != "herdt"]
    if unknown:
        hints = [
            f"{k!r} (did you mean {_either(close)}?)" if (close := closest_settings(k)) else repr(k) for k in unknown
        ]
        raise ValueError(f"unknown setting {', '.join(hints)}; python recipes/train.py --help lists every setting.")
    for group in CONFIG_GROUPS:
        # a --multirun sweeps a group's options as it sweeps values: preset=FetchReach,FetchPush
        chosen = [o for a in overrides if a.startswith(f"{group}=") for o in a.split("=", 1)[1].split(",")]
        unknown_options = [o for o in chosen if o not in group_options(group)]
        if unknown_options:
            raise ValueError(f"unknown {group} {unknown_options[0]!r}; choose one of {group_options(group)}.")


def _owner(name: str) -> tuple[type, str]:
    """The settings dataclass a dotted setting name belongs to, and its field there."""
    owner, _, key = name.rpartition(".")
    return (HERDTConfig if owner == "herdt" else Config), key


def _accepted_values(name: str) -> str:
    """What a setting's values are, in words (``seed`` -> ``"an integer"``)."""
    cls, key = _owner(name)
    kind = typing.get_type_hints(cls).get(key)
    if kind is HERDTConfig:
        return "no value of its own: set its fields one by one (herdt.population=20)"
    args = typing.get_args(kind)
    optional = type(None) in args
    if optional:
        kind = next(a for a in args if a is not type(None))
    if choices := _choices_of(cls, key):
        words = f"one of {', '.join(map(repr, choices))}"
    else:
        words = {int: "an integer", float: "a number", bool: "true or false", str: "a string"}.get(
            kind, "another value"
        )
    return f"{words} or null" if optional else words


def _bad_value(err: BaseException, overrides: Sequence[str]) -> str | None:
    """Hydra's "could not be converted" error, said in the recipe's words: the override, what
    its setting takes, what it got; ``None`` for any other error."""
    from omegaconf.errors import ValidationError

    cause = err.__cause__
    key = getattr(cause, "full_key", None)
    if not isinstance(cause, ValidationError) or key not in [*setting_names(), "herdt"]:
        return None
    given = [a for a in overrides if a.split("=", 1)[0].removeprefix("++") == key]
    override = given[-1] if given else f"{key}={cause.value}"
    close = difflib.get_close_matches(str(cause.value), _choices_of(*_owner(key)) or (), n=1)
    hint = f"did you mean {close[0]!r}? " if close else ""
    return f"{override}: {key} takes {_accepted_values(key)} (got {cause.value!r}); {hint}see python recipes/train.py --help"


def saved_config(saved: dict[str, Any]) -> Config:
    """The :class:`Config` a run recorded (its ``config.yaml`` or its checkpoint's ``config``),
    checked by the schema as a command line is: a setting it predates takes its field default
    (the plain one: what the recipe did before the setting existed, whatever the task
    recommends now), one no longer in :class:`Config` is dropped."""
    herdt = {k: v for k, v in (saved.get("herdt") or {}).items() if k in HERDTConfig.__dataclass_fields__}
    top = {k: v for k, v in saved.items() if k in Config.__dataclass_fields__ and k != "herdt"}
    return _plain_options(OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(Config), {**top, "herdt": herdt})))


def config_dict(cfg: Config) -> dict[str, Any]:
    """``cfg`` as nested dicts of plain values (each option as its string): what a checkpoint,
    a logger and a comparison with a stored config hold.

    Examples:
        >>> config_dict(Config(algo="herdt"))["algo"], type(config_dict(Config())["algo"])
        ('herdt', <class 'str'>)
    """
    return OmegaConf.to_container(OmegaConf.structured(cfg), enum_to_str=True)


def _plain_options(settings):
    """``settings`` (a :class:`Config` or :class:`HERDTConfig`) with each option as its plain
    string: torch's ``weights_only`` checkpoint loading refuses any other class."""
    changes = {}
    for f in dataclasses.fields(settings):
        value = getattr(settings, f.name)
        if isinstance(value, Choice):
            changes[f.name] = value.value
        elif dataclasses.is_dataclass(value):
            changes[f.name] = _plain_options(value)
    return dataclasses.replace(settings, **changes)


def config_from_hydra(composed) -> Config:
    """The validated :class:`Config` of a config hydra composed (the ``hydra`` node dropped),
    its options as plain strings."""
    composed = (
        OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]) if "hydra" in composed else composed
    )
    config: Config = _plain_options(OmegaConf.to_object(composed))
    validate_config(config)
    return config


def parse_config(argv: Sequence[str] = ()) -> Config:
    """Builds a :class:`Config` from ``key=value`` and ``group=option`` overrides, composed by
    hydra as the command line is (:func:`register_hydra_configs`): the settings' defaults, the
    task's recommended settings (``settings=``), the protocol, the preset (``preset=NAME``: a
    YAML file of ``conf/preset``), then the overrides.

    A key given twice takes its last value (a sweep's shared overrides after a variant's), as
    does a group.

    Raises:
        ValueError: an unknown key, preset or value, or an override of the wrong type.
    """
    from hydra import compose, initialize_config_dir
    from hydra.errors import HydraException

    argv = list(argv)
    _check_keys(argv)
    for group in CONFIG_GROUPS:  # hydra takes one option per group: the last one given is the one
        chosen = [a for a in argv if a.startswith(f"{group}=")]
        argv = [a for a in argv if not a.startswith(f"{group}=")] + chosen[-1:]
    register_hydra_configs()
    try:
        with initialize_config_dir(version_base=None, config_dir=str(CONF_DIR)):
            composed = compose(config_name=HYDRA_CONFIG_NAME, overrides=argv)
    except HydraException as err:  # hydra names the override; its cause says what is wrong with it
        cause = f": {err.__cause__}" if err.__cause__ else ""
        raise ValueError(_bad_value(err, argv) or f"bad override: {err}{cause}") from err
    return config_from_hydra(composed)


def exit_with_error(err: BaseException) -> NoReturn:
    """Prints ``error: <message>`` on one line to stderr and exits with status 2 (bad usage)."""
    print(f"error: {' '.join(str(err).split())}", file=sys.stderr)
    raise SystemExit(2)


def _default_of(name: str) -> Any:
    cls, key = _owner(name)
    return next(f.default for f in dataclasses.fields(cls) if f.name == key)


def validate_config(cfg: Config) -> None:
    """Raises ``ValueError`` naming the first setting that cannot work."""
    # the task itself is looked up in the task registry when the run starts (it may be any
    # gymnasium id, which needs gymnasium to check)
    if not cfg.task:
        raise ValueError("task must name a task.")
    if cfg.resume not in RESUME_MODES or isinstance(cfg.resume, (int, float)) and not isinstance(cfg.resume, bool):
        raise ValueError(f"resume must be one of false, true, auto; got {cfg.resume!r}.")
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
    if cfg.parallel_update and (cfg.loss != "ddpg" or cfg.compile):
        raise ValueError(
            "parallel_update=true splits the eager DDPG update: it needs loss=ddpg and compile=false, "
            f"got loss={cfg.loss} compile={str(cfg.compile).lower()}."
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
    "parallel_update",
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
    default = run_defining_settings(config_dict(Config(algo=cfg.algo)))
    d = {k: v for k, v in run_defining_settings(config_dict(cfg)).items() if k not in default or default[k] != v}
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def _setting_differences(stored: dict[str, Any], cfg: Config) -> list[tuple[str, str, Any, Any]]:
    """``(key, kind, stored value, cfg's value)`` of each run-defining setting in which ``cfg``
    differs from a stored config; ``kind`` is ``"changed"``, ``"added"`` (``stored`` predates
    the setting and ``cfg`` leaves its default) or ``"removed"`` (no longer a setting).

    The curriculum settings of a side whose ``algo`` is not ``herdt`` are not compared: they do
    not touch a HER or HGG run, and ``algo`` itself is the difference there.
    """
    old = run_defining_settings(stored)
    new = run_defining_settings(config_dict(cfg))
    default = run_defining_settings(config_dict(Config(algo=cfg.algo)))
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
