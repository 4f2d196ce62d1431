"""Tiny recipe runs for the tests: the budget (seconds per run, every component exercised), a
helper that trains one into a folder and one that reads its metrics back; and the overrides
that put the plain settings back under a task preset."""

from __future__ import annotations

import csv

from recipes.config import AUTHORS_SETTINGS, Config

# the plain settings (Config's defaults) over a preset's authors' settings: a run named by its protocol alone
PLAIN = [f"{key}={getattr(Config, key)}" for key in AUTHORS_SETTINGS]

TINY = [
    "cycles=2",
    "episodes_per_cycle=2",
    "updates_per_episode=2",
    "batch_size=32",
    "warmup_steps=100",
    "test_rollouts=2",
    "buffer_size=2000",
    "hidden_size=32",
    "progress=false",
    "herdt.num_tracks=4",
    "herdt.population=4",
    "herdt.generations=2",
    "herdt.episodes_per_evaluation=2",
]


def run_tiny(tmp_path, *overrides, name="run"):
    """Trains the tiny budget with ``overrides`` into ``tmp_path / name``: ``(result, folder)``."""
    from recipes.config import parse_config
    from recipes.train import train

    cfg = parse_config([*TINY, f"out_dir={tmp_path / name}", *overrides])
    return train(cfg), tmp_path / name


def read_rows(out_dir):
    """The rows of a run folder's ``metrics.csv``, as dicts of strings."""
    with open(out_dir / "metrics.csv") as f:
        return list(csv.DictReader(f))


def _make_wide_point(goal_distribution, num_envs, device):
    from torchrl_herdt import PointGoalEnv

    return PointGoalEnv(2, threshold=0.4, batch_size=() if num_envs == 1 else (num_envs,), device=device)


def register_wide_point():
    """Registers ``WidePoint``, a point task whose goals a barely trained policy reaches now and
    then (test rates that differ between cycles), in this process only: worker and evaluator
    processes get it with the task object."""
    from torchrl_herdt.envs.tasks import GoalTask, register_task

    register_task(
        GoalTask(
            name="WidePoint", factory=_make_wide_point, goal_dim=2, grid_dims=2, curriculum_step=0.1, threshold=0.4
        ),
        replace=True,
    )
