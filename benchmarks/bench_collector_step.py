"""Per-step cost of the recipe's collection path: env wrapper x collector device settings.

Four collectors over FetchPush (interval goals) with the recipe's exploration policy, timed
in one process, interleaved block by block (medians): the env as ``GymEnv`` + info reader +
``DoubleToFloat`` (what ``make_fetch_env`` built before) or as ``GymGoalEnv`` (what it builds
now), each with the collector's devices left unset or named (``env_device`` /
``policy_device`` / ``storing_device``, as ``recipes/train.py`` does). The peer is the raw
gymnasium step with random actions, timed in the same blocks.

Usage::

    python benchmarks/bench_collector_step.py --blocks 5 --episodes 4
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from torchrl_herdt.envs.fetch import make_fetch_env
from torchrl_herdt.envs.gym_goal_env import GOAL_KEYS
from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration

EPISODE = 50


def gymenv_path(env_id: str):
    from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv
    from torchrl.envs.libs.gym import default_info_dict_reader

    base = GymEnv(env_id)
    base.set_info_dict_reader(default_info_dict_reader(["is_success"]))
    return TransformedEnv(base, DoubleToFloat(in_keys=list(GOAL_KEYS)))


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--blocks", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=4, help="episodes per block and collector")
    args = parser.parse_args(argv)
    import gymnasium as gym
    from torchrl.collectors import Collector

    torch.set_num_threads(1)
    register_interval_envs()
    env_id = interval_env_id("FetchPush-v4")
    actor, _, _ = make_ddpg_actor_critic(25, 3, 4)
    policy = HERExploration(actor)
    named = {"env_device": "cpu", "policy_device": "cpu", "storing_device": "cpu"}
    collectors = {}
    for env_name, make in (
        ("GymEnv + DoubleToFloat", lambda: gymenv_path(env_id)),
        ("GymGoalEnv", lambda: make_fetch_env("FetchPush", goal_distribution="interval")),
    ):
        for dev_name, kw in (("devices unset", {}), ("devices named", named)):
            env = make()
            env.set_seed(0)
            col = Collector(
                env, policy, frames_per_batch=EPISODE, total_frames=-1, auto_register_policy_transforms=False, **kw
            )
            collectors[f"{env_name}, {dev_name}"] = iter(col)
    raw = gym.make(env_id)
    raw.reset(seed=0)
    times = {name: [] for name in [*collectors, "raw gymnasium step"]}
    load_before = os.getloadavg()
    for block in range(args.blocks + 1):  # block 0 warms up
        for name, it in collectors.items():
            t0 = time.perf_counter()
            for _ in range(args.episodes):
                next(it)
            if block:
                times[name].append((time.perf_counter() - t0) / (args.episodes * EPISODE) * 1e3)
        t0 = time.perf_counter()
        for _ in range(args.episodes):
            for _ in range(EPISODE):
                raw.step(raw.action_space.sample())
            raw.reset()
        if block:
            times["raw gymnasium step"].append((time.perf_counter() - t0) / (args.episodes * EPISODE) * 1e3)
    print(
        f"load average before {load_before[0]:.2f}, after {os.getloadavg()[0]:.2f}; torch {torch.__version__}, 1 thread"
    )
    print("| path | ms per env step (median) |\n|---|---:|")
    for name, values in times.items():
        print(f"| {name} | {statistics.median(values):.2f} |")


if __name__ == "__main__":
    main()
