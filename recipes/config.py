"""Configuration of the HER / HERDT recipes: dataclasses, per-task presets, ``key=value`` overrides.

The command line follows hydra's override syntax (``python recipes/train.py task=FetchPush
algo=herdt seed=1 herdt.n_recursive=2``), parsed by OmegaConf against the structured config
below, so a mistyped key or a value of the wrong type fails before anything runs. We do not
use hydra itself: it would change the working directory and own the output folder, while
this recipe keeps one explicit ``out_dir`` per run that ``resume=true`` continues.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

from omegaconf import OmegaConf

FETCH_TASK_NAMES = ("FetchReach", "FetchPush", "FetchSlide", "FetchPickAndPlace")
POINT_TASK_NAMES = ("Point2D", "Point3D")


@dataclass
class HERDTConfig:
    """Curriculum settings (used when ``algo=herdt``)."""

    num_tracks: int = 50
    step: Optional[float] = None  # metres; None = the task's preset (0.01, Slide 0.015)
    c: float = -1.0
    q_scale: Optional[float] = None  # None = 1 / (1 - gamma)
    n_recursive: int = 1
    feedback: bool = True
    # "authors": cell = ceil(10 x) (10 cm cells in world coordinates, the authors' mapping);
    # "fit": grid_cells cells over the start/target box, widened by grid_padding of its
    # extent. None = "authors" on Fetch (world coordinates 0..2 m), "fit" on the point env.
    grid: Optional[str] = None
    grid_cells: int = 20
    grid_padding: float = 0.1
    # grid reward during evolution: "negative_distance" (-||s - g||, what the authors' code
    # uses without obstacles; it evolves trees that reach far more targets than Eq. 5, see
    # benchmarks/RESULTS.md) or "inverse_distance" (Eq. 5 as DESIGN 4.3 reads it)
    grid_reward: str = "negative_distance"
    # "cell": a track is done once its point is in the target's grid cell (else, with the
    # authors' 10 cm cells, most tracks circle their target forever: benchmarks/RESULTS.md);
    # "distance": only once within the success threshold (DESIGN 4.7 literally)
    handover: str = "cell"
    # "track": hand out the track's point p (DESIGN 4.7); "episode": hand out p - start added
    # to the episode's own achieved goal at reset (the track's progress from this episode's
    # object position; an ablation, see the transform's docstring)
    anchor: str = "track"
    population: int = 50
    generations: Optional[int] = None  # None = 40 for 2-D grids, 50 for 3-D
    episodes_per_evaluation: int = 50


@dataclass
class Config:
    """Everything a run depends on; ``out_dir`` holds its logs, checkpoint and figures."""

    task: str = "FetchReach"
    algo: str = "her"  # "her" or "herdt"
    goal_distribution: str = "standard"  # "standard" or "interval" (the HGG protocol)
    seed: int = 0
    # protocol (DESIGN 4.10): a cycle = episodes_per_cycle episodes, updates after each
    cycles: int = 15
    episodes_per_cycle: int = 50
    updates_per_episode: int = 20
    batch_size: int = 256
    warmup_steps: int = 10_000
    test_rollouts: int = 100
    num_envs: int = 1
    # DDPG + HER (DESIGN 4.9)
    buffer_size: int = 1_000_000
    gamma: float = 0.98
    polyak: float = 0.95
    lr_actor: float = 1e-3
    lr_critic: float = 1e-3
    action_l2: float = 1.0
    random_action_prob: float = 0.3
    noise_std: float = 0.2
    her_ratio: float = 0.8
    her_strategy: str = "future"
    # "uniform", or "energy": episodes drawn in proportion to the energy the object gained
    # (energy-based prioritisation, on by default in the HGG codebase the authors forked)
    replay_priority: str = "uniform"
    # The reference-faithful switches (the authors' HGG-based code does the second of each):
    # what feeds the normaliser after each round: "episode", every transition of the new
    # episodes (the HER baselines), or "buffer", one HER-relabelled batch_size sample drawn
    # from the buffer (observations and next observations with the relabelled goal)
    normalizer_feed: str = "episode"
    init: str = "torch"  # "torch" (PyTorch's default) or "xavier" (Xavier-uniform, zero biases)
    clip_placement: str = "target"  # "target": clip(r + gamma Q'); "bootstrap": r + gamma clip(Q')
    hidden_size: int = 256
    # machinery
    device: str = "cpu"
    threads: int = 1
    logger: str = "csv"  # "csv" or "tensorboard"
    out_dir: Optional[str] = None  # None = runs/<task>-<algo>-<goal_distribution>-seed<seed>
    resume: bool = False
    checkpoint_buffer: bool = True
    progress: bool = True
    herdt: HERDTConfig = field(default_factory=HERDTConfig)


# Per-task protocol presets: the paper's cycle counts, and the goal distribution its
# experiments use. ``demo`` is the README's quick start: a short HERDT run on FetchReach.
PRESETS: dict[str, dict[str, Any]] = {
    "FetchReach": {"task": "FetchReach", "cycles": 15},
    "FetchPush": {"task": "FetchPush", "goal_distribution": "interval", "cycles": 80},
    "FetchSlide": {"task": "FetchSlide", "goal_distribution": "interval", "cycles": 100},
    "FetchPickAndPlace": {"task": "FetchPickAndPlace", "goal_distribution": "interval", "cycles": 100},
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
# is the task's preset under it, over a budget of ~500k env steps for Push.
WORKERS = 8
_WORKERS_PROTOCOL = {"num_envs": WORKERS, "episodes_per_cycle": 6 * WORKERS, "batch_size": WORKERS * 256}
_WORKERS_CYCLES = {"FetchReach": 15, "FetchPush": 210, "FetchSlide": 420, "FetchPickAndPlace": 420}
PRESETS.update(
    {f"{task}-workers": {**PRESETS[task], **_WORKERS_PROTOCOL, "cycles": cycles} for task, cycles in _WORKERS_CYCLES.items()}
)


def parse_config(argv: Sequence[str] = ()) -> Config:
    """Builds a :class:`Config` from ``key=value`` overrides; ``preset=NAME`` applies a preset first.

    Raises:
        ValueError: an unknown key, preset or value, or an override of the wrong type.
    """
    overrides = [a for a in argv if not a.startswith("preset=")]
    presets = [a.split("=", 1)[1] for a in argv if a.startswith("preset=")]
    bad = [a for a in overrides if "=" not in a]
    if bad:
        raise ValueError(f"arguments must be key=value overrides, got {bad}.")
    cfg = OmegaConf.structured(Config)
    for name in presets:
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}.")
        cfg = OmegaConf.merge(cfg, PRESETS[name])
    try:
        cfg = OmegaConf.merge(cfg, OmegaConf.from_dotlist(list(overrides)))
    except Exception as err:  # omegaconf's own errors name the key; re-raise as ValueError
        raise ValueError(f"bad override: {err}") from err
    config: Config = OmegaConf.to_object(cfg)
    validate_config(config)
    return config


def validate_config(cfg: Config) -> None:
    """Raises ``ValueError`` naming the first setting that cannot work."""
    if cfg.task not in FETCH_TASK_NAMES + POINT_TASK_NAMES:
        raise ValueError(f"unknown task {cfg.task!r}; choose one of {FETCH_TASK_NAMES + POINT_TASK_NAMES}.")
    if cfg.algo not in ("her", "herdt"):
        raise ValueError(f"algo must be 'her' or 'herdt', got {cfg.algo!r}.")
    if cfg.goal_distribution not in ("standard", "interval"):
        raise ValueError(f"goal_distribution must be 'standard' or 'interval', got {cfg.goal_distribution!r}.")
    positive = ("cycles", "episodes_per_cycle", "batch_size", "test_rollouts", "num_envs", "buffer_size", "hidden_size", "threads")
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
        raise ValueError(f"episodes_per_cycle ({cfg.episodes_per_cycle}) must be a multiple of num_envs ({cfg.num_envs}).")
    if cfg.replay_priority not in ("uniform", "energy"):
        raise ValueError(f"replay_priority must be 'uniform' or 'energy', got {cfg.replay_priority!r}.")
    for name, valid in (
        ("normalizer_feed", ("episode", "buffer")),
        ("init", ("torch", "xavier")),
        ("clip_placement", ("target", "bootstrap")),
    ):
        if getattr(cfg, name) not in valid:
            raise ValueError(f"{name} must be one of {valid}, got {getattr(cfg, name)!r}.")
    if cfg.logger not in ("csv", "tensorboard"):
        raise ValueError(f"logger must be 'csv' or 'tensorboard', got {cfg.logger!r}.")
    h = cfg.herdt
    if h.num_tracks <= 0 or h.n_recursive < 1 or h.grid_cells < 2 or h.population < 2:
        raise ValueError(f"herdt settings out of range: {h}.")
    if h.grid not in (None, "authors", "fit"):
        raise ValueError(f"herdt.grid must be 'authors' or 'fit', got {h.grid!r}.")
    if h.grid_reward not in ("negative_distance", "inverse_distance"):
        raise ValueError(f"herdt.grid_reward must be 'negative_distance' or 'inverse_distance', got {h.grid_reward!r}.")
    if h.anchor not in ("track", "episode"):
        raise ValueError(f"herdt.anchor must be 'track' or 'episode', got {h.anchor!r}.")
    if h.handover not in ("cell", "distance"):
        raise ValueError(f"herdt.handover must be 'cell' or 'distance', got {h.handover!r}.")
    if h.step is not None and h.step <= 0:
        raise ValueError(f"herdt.step must be positive, got {h.step}.")
    if h.q_scale is not None and h.q_scale <= 0:
        raise ValueError(f"herdt.q_scale must be positive, got {h.q_scale}.")


# Settings that may change between a run and its resumption without changing its results.
_RESUMABLE = ("resume", "progress", "cycles", "out_dir", "logger", "device", "threads")


def _run_defining(d: dict[str, Any]) -> dict[str, Any]:
    """The flattened settings of a config dict that define a run's results."""
    d = {k: v for k, v in d.items() if k not in _RESUMABLE}
    if d.get("algo") == "her":  # curriculum settings do not touch a HER run
        d.pop("herdt", None)
    flat = {}
    for key, value in d.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        else:
            flat[key] = value
    return flat


def config_hash(cfg: Config) -> str:
    """A short hash of the settings that define a run (a label; resumption checks :func:`config_differences`)."""
    d = _run_defining(dataclasses.asdict(cfg))
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def config_differences(stored: dict[str, Any], cfg: Config) -> list[str]:
    """The run-defining settings in which ``cfg`` differs from a checkpoint's stored config.

    A setting missing from ``stored`` was added to :class:`Config` after the checkpoint was
    written; it counts as equal when ``cfg`` keeps its default, because a new setting's
    default reproduces what the recipe did before it existed (the rule for adding one).
    """
    old = _run_defining(stored)
    new = _run_defining(dataclasses.asdict(cfg))
    default = _run_defining(dataclasses.asdict(Config(algo=cfg.algo)))
    diffs = []
    for key in sorted(set(old) | set(new)):
        if key not in new:
            diffs.append(f"{key} (no longer a setting; checkpoint has {old[key]!r})")
        elif key not in old:
            if new[key] != default.get(key):
                diffs.append(f"{key}: checkpoint predates it (default {default.get(key)!r}), this run has {new[key]!r}")
        elif old[key] != new[key]:
            diffs.append(f"{key}: checkpoint has {old[key]!r}, this run has {new[key]!r}")
    return diffs


def default_out_dir(cfg: Config) -> str:
    return f"runs/{cfg.task}-{cfg.algo}-{cfg.goal_distribution}-seed{cfg.seed}"
