"""How many curriculum tracks complete under each hand-over rule (no learning involved).

Trees are evolved for the 50 FetchPush-interval (start, target) pairs on the authors' grid
(10 cm cells); then ``CurriculumGoalTransform`` hands out goals with feedback off (every
episode moves its track a full 1 cm step) for ``--cycles`` cycles of 50 episodes, under the
``distance`` rule (hand over once within 5 cm of the target, DESIGN 4.7) and the ``cell`` rule
(also once in the target's grid cell). The env under the transform is a point mass: only the
resets matter here.

Usage::

    python benchmarks/bench_curriculum_handover.py --cycles 80
"""

from __future__ import annotations

import argparse

import torch
from torchrl.envs import TransformedEnv

from torchrl_herdt.envs.fetch import make_fetch_env
from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.trees import EvolutionConfig
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.warmup import sample_start_target_pairs, warm_up


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--cycles", type=int, default=80)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    starts, targets = sample_start_target_pairs(
        make_fetch_env("FetchPush", goal_distribution="interval", seed=args.seed), 50
    )
    grid = GoalGrid.authors_preset(2)
    result = warm_up(
        starts[:, :2], targets[:, :2], grid, config=EvolutionConfig.authors(reward="negative_distance"), seed=args.seed
    )
    print(f"trees whose grid walk reaches the target: {int(result.reached.sum())}/50")
    print("| hand-over rule | tracks done after " + " | ".join(str(c) for c in (20, 40, args.cycles)) + " cycles |")
    print("|---|" + "---|" * 3)
    for rule in ("distance", "cell"):
        transform = CurriculumGoalTransform(
            TreePolicy(result.trees, grid), starts, targets, feedback=False, step=0.01, handover=rule
        )
        env = TransformedEnv(PointGoalEnv(3, low=-5.0, high=5.0, seed=0), transform)
        done = {}
        for cycle in range(1, args.cycles + 1):
            for _ in range(50):
                env.reset()
            done[cycle] = int(transform.track_done.sum())
        print(f"| {rule} | " + " | ".join(f"{done[c]}/50" for c in (20, 40, args.cycles)) + " |")


if __name__ == "__main__":
    main()
