"""What a cycle's test costs: 20 vs 100 deterministic test episodes on a Fetch task.

Plays the recipe's test (``torchrl_herdt.evaluation.success_rate`` on the training's batched
test env of ``TEST_BATCH`` episodes side by side, the recipe's actor) with 20 and with 100
episodes, interleaved, and prints the median seconds of each and their ratio: the price of
the paper's 100 test episodes per cycle against the 20 the long runs here use (DESIGN 4.10,
``recipes/retest.py``).

Usage::

    python benchmarks/bench_test_rollouts.py [--task FetchPush] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch


from recipes.utils import TEST_BATCH
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.evaluation import success_rate
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    task = get_task(args.task)
    env = task.make("interval" if args.task != "FetchReach" else "standard", num_envs=TEST_BATCH)
    actor, _, _ = make_ddpg_actor_critic(
        env.observation_spec["observation"].shape[-1],
        env.observation_spec["desired_goal"].shape[-1],
        env.action_spec.shape[-1],
    )
    success_rate(env, actor, TEST_BATCH, task.episode_length)  # warm-up
    seconds = {20: [], 100: []}
    for repeat in range(args.repeats):
        for episodes in seconds:
            start = time.perf_counter()
            success_rate(env, actor, episodes, task.episode_length, seed=repeat)
            seconds[episodes].append(time.perf_counter() - start)
    env.close()
    few, many = statistics.median(seconds[20]), statistics.median(seconds[100])
    print(
        f"| task | 20 episodes (s) | 100 episodes (s) | 100 / 20 |\n|---|---|---|---|\n"
        f"| {args.task} | {few:.2f} | {many:.2f} | {many / few:.2f} |"
    )


if __name__ == "__main__":
    main()
