"""Per-env-step cost of batched collection: the recipe's collector vs raw gymnasium vector stepping.

With N FetchPush copies in one batched env (``make_fetch_env(num_envs=N)``, what the
workers-equivalent protocol collects with), the TorchRL overhead per env step should approach
the simulator's own cost. Measured in one process, interleaved run by run:

- **raw**: gymnasium's ``SyncVectorEnv`` of N ``FetchPush-v4`` copies (autoreset off), uniform
  random actions, a reset of all copies every 50 steps;
- **collector**: ``torchrl.collectors.Collector`` over ``make_fetch_env("FetchPush",
  num_envs=N)`` with the recipe's exploration policy (the DDPG actor, 30% random actions,
  Gaussian noise), ``frames_per_batch = 50 N``, as ``recipes/train.py`` collects.

It prints ms per env step (one copy's step) and the ratio collector / raw per N, medians of
``--repeats`` interleaved pairs.

Usage::

    python benchmarks/bench_batched_collection.py --steps 2000 --repeats 3 --envs 1 8 16
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

EPISODE = 50


def raw_seconds(num_envs: int, frames: int, seed: int = 0) -> float:
    from torchrl_herdt.envs.robotics import robotics_gym

    gym = robotics_gym()
    env = gym.vector.SyncVectorEnv(
        [lambda: gym.make("FetchPush-v4")] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rounds = frames // (EPISODE * num_envs)
    actions = rng.uniform(-1, 1, size=(EPISODE, num_envs, 4)).astype(np.float32)
    start = time.perf_counter()
    for _ in range(rounds):
        for t in range(EPISODE):
            env.step(actions[t])
        env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed / (rounds * EPISODE * num_envs)


def collector_seconds(num_envs: int, frames: int, seed: int = 0) -> float:
    from torchrl.collectors import Collector

    from torchrl_herdt.envs.fetch import make_fetch_env
    from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
    from torchrl_herdt.modules.exploration import HERExploration

    env = make_fetch_env("FetchPush", num_envs=num_envs, seed=seed)
    actor, _, _ = make_ddpg_actor_critic(25, 3, 4)
    per_batch = EPISODE * num_envs
    collector = Collector(
        env,
        HERExploration(actor, random_action_prob=0.3, noise_std=0.2),
        frames_per_batch=per_batch,
        total_frames=-1,
        auto_register_policy_transforms=False,
        env_device=env.device,
        policy_device="cpu",
        storing_device=env.device,
    )
    batches = iter(collector)
    next(batches)  # first batch: construction-time work
    rounds = frames // per_batch
    start = time.perf_counter()
    for _ in range(rounds):
        next(batches)
    elapsed = time.perf_counter() - start
    collector.shutdown()
    return elapsed / (rounds * per_batch)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=2000, help="env steps (all copies) per measurement")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 16])
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print("| copies N | raw SyncVectorEnv, ms per env step | collector, ms per env step | collector / raw |")
    print("|---|---|---|---|")
    for n in args.envs:
        frames = max(args.steps // (EPISODE * n), 1) * EPISODE * n
        raw, ours, ratios = [], [], []
        for _ in range(args.repeats):
            r, c = raw_seconds(n, frames), collector_seconds(n, frames)
            raw.append(r)
            ours.append(c)
            ratios.append(c / r)
        print(
            f"| {n} | {1e3 * statistics.median(raw):.3f} | {1e3 * statistics.median(ours):.3f} | {statistics.median(ratios):.2f} |"
        )


if __name__ == "__main__":
    main()
