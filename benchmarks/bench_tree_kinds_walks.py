"""Do the per-pair trees and the goal-conditioned tree hand a task's curriculum tracks the same walks?

The recipe's warm-up (``recipes/train.py``, ``run_warmup``) is run twice on one task's tracks, with
``herdt.tree=per_pair`` (one tree per track, the paper's) and ``herdt.tree=goal_conditioned``
(one tree for every track); each is then walked, cell by cell through ``TreePolicy`` (as the
curriculum moves its goals), from every track's start until its target or the step limit, all
tracks at once. Reported per task: tracks reached, walks as short as the Manhattan distance, tracks
whose two walks visit the same cells (then the curriculum hands out the same goals), and tracks
whose two trees act alike in every grid cell.

Usage::

    python benchmarks/bench_tree_kinds_walks.py --tasks FetchPush FetchSlide FetchPickAndPlace --seed 0
"""

from __future__ import annotations

import argparse
import itertools
import sys

import torch

from recipes.config import parse_config
from recipes.goal_setting import run_warmup
from torchrl_herdt.modules.tree_policy import TreePolicy

KINDS = ("per_pair", "goal_conditioned")


def walk(policy: TreePolicy, grid, starts: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Cells ``[T + 1, K, D]`` of every track's walk (a track stays on its target once there)."""
    k = starts.shape[0]
    cell, goal = grid.to_cell(starts[:, : grid.dim]), grid.to_cell(targets[:, : grid.dim])
    tracks = torch.arange(k)
    cells = [cell]
    for _ in range(grid.dim * grid.cells * 2):
        position = torch.zeros_like(starts)
        position[:, : grid.dim] = grid.to_position(cell)
        _, direction = policy.act(position, tracks if policy.target_key is None else None, targets)
        arrived = (cell == goal).all(-1, keepdim=True)
        cell = torch.where(arrived, cell, cell + direction[:, : grid.dim].round().long())
        cells.append(cell)
    return torch.stack(cells)


def compare(task: str, seed: int) -> str:
    policies = {}
    for kind in KINDS:
        cfg = parse_config(
            [f"task={task}", "goal_distribution=interval", "algo=herdt", f"seed={seed}", f"herdt.tree={kind}"]
        )
        grid, trees, starts, targets, _, _ = run_warmup(cfg)
        policies[kind] = TreePolicy(trees, grid, target_key="target" if kind == "goal_conditioned" else None)
    goal = grid.to_cell(targets[:, : grid.dim])
    walks = {kind: walk(policies[kind], grid, starts, targets) for kind in KINDS}
    manhattan = (goal - grid.to_cell(starts[:, : grid.dim])).abs().sum(-1)
    lines = []
    for kind in KINDS:
        reached = (walks[kind][-1] == goal).all(-1)
        # steps taken = cells entered before arriving
        steps = (walks[kind][1:] != walks[kind][:-1]).any(-1).sum(0)
        lines.append(f"{int(reached.sum())} / {int((reached & (steps == manhattan)).sum())}")
    same_walk = (walks[KINDS[0]] == walks[KINDS[1]]).all(-1).all(0)
    # every cell of the grid, against every track's target
    every = torch.tensor(list(itertools.product(range(grid.cells), repeat=grid.dim)))
    position = torch.zeros(every.shape[0], starts.shape[1])
    position[:, : grid.dim] = grid.to_position(every)
    alike = []
    for track in range(starts.shape[0]):  # one track at a time: all its cells batched
        a, _ = policies["per_pair"].act(position, torch.full((every.shape[0],), track))
        b, _ = policies["goal_conditioned"].act(position, None, targets[track].expand(every.shape[0], -1))
        alike.append(bool((a == b).all()))
    k = starts.shape[0]
    return f"| {task} | {k} | {lines[0]} | {lines[1]} | {int(same_walk.sum())} of {k} | {sum(alike)} of {k} |"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=["FetchPush", "FetchSlide", "FetchPickAndPlace"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(
        "| task | tracks | per-pair: reached / shortest | goal-conditioned: reached / shortest | same walk | same action in every cell |"
    )
    print("|---|---|---|---|---|---|")
    for task in args.tasks:
        print(compare(task, args.seed), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
