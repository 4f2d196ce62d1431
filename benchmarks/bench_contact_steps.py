"""The simulator's cost per step under a policy that moves the object against one that does not.

The loop-overhead floor (``bench_cycle_overhead.py``) is timed with random actions, which in
FetchPush seldom touch the block. A trained policy pushes it on every episode: MuJoCo then
solves gripper-block and block-table contacts on each of its substeps. This script plays two
kept policies of one run (``keep_policies=true``) and the floor's uniform random actions on
the run's task, one env, and times only the gymnasium ``step`` calls on the thread's CPU clock
(the actor's forward and TorchRL's wrapping are outside it, and so is the time other
processes take the core), with the mean number of active contacts per step beside it. The
three are played in alternating rounds on the same episodes, so a load change on the machine
reaches all alike; the ratios to the random actions, per round, are the result::

    python benchmarks/bench_contact_steps.py benchmarks/runs/push-interval-reference/FetchPush-interval-herdt-n2-reference-seed3 --early 1 --late 80

Prints a markdown row per policy and the ratio.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import sys
import time
from pathlib import Path

import torch
from tensordict.nn import TensorDictModule

from recipes.run_folder import kept_cycles, policy_path, read_config
from recipes.utils import make_networks
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.evaluation import success_rate


class TimedSteps:
    """Wraps a gymnasium env's ``step``: the seconds spent in it and the active contacts after each call."""

    def __init__(self, gym_env) -> None:
        self.step = gym_env.step
        self.data = gym_env.unwrapped.data
        self.seconds, self.steps, self.contacts = 0.0, 0, 0
        gym_env.step = self

    def __call__(self, action):
        t0 = time.thread_time()
        out = self.step(action)
        self.seconds += time.thread_time() - t0
        self.steps += 1
        self.contacts += int(self.data.ncon)
        return out

    def take(self) -> tuple[float, int, int]:
        """The totals since the last call, and zeroes them."""
        totals = (self.seconds, self.steps, self.contacts)
        self.seconds, self.steps, self.contacts = 0.0, 0, 0
        return totals


def gym_goal_env(env) -> GymGoalEnv:
    """The :class:`GymGoalEnv` at the bottom of a (possibly transformed) task env."""
    while not isinstance(env, GymGoalEnv):
        env = env.base_env
    return env


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a run folder with kept policies")
    parser.add_argument("--early", type=int, required=True, help="the kept cycle of the policy that moves little")
    parser.add_argument("--late", type=int, required=True, help="the kept cycle of the policy that pushes")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per policy per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--seed", type=int, default=12345)
    args = parser.parse_args(argv)

    torch.set_num_threads(1)
    cfg = read_config(args.run)
    missing = sorted({args.early, args.late} - set(kept_cycles(args.run)))
    if missing:
        print(f"bench_contact_steps.py: {args.run} keeps no policy of cycle(s) {missing}", file=sys.stderr)
        raise SystemExit(2)
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution, num_envs=1)
    timer = TimedSteps(gym_goal_env(env).gym_env)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    actors = {
        "random": TensorDictModule(lambda obs: low + (high - low) * torch.rand_like(low), ["observation"], ["action"])
    }
    for name, cycle in (("early", args.early), ("late", args.late)):
        actor, _, _ = make_networks(cfg, env)
        actor.load_state_dict(load_checkpoint(policy_path(args.run, cycle))["weights"])
        actors[name] = actor
    per_step = {name: [] for name in actors}
    contacts = {name: [] for name in actors}
    success = {name: [] for name in actors}
    for round_index in range(args.rounds):
        for name, actor in actors.items():
            timer.take()
            success[name].append(
                success_rate(env, actor, args.episodes, task.episode_length, seed=args.seed + round_index)
            )
            seconds, steps, ncon = timer.take()
            per_step[name].append(1e6 * seconds / steps)
            contacts[name].append(ncon / steps)
    env.close()

    print(
        f"torch {torch.__version__}, {platform.processor() or platform.machine()}, {cfg.task} ({cfg.goal_distribution}), "
        f"{args.episodes} episodes x {args.rounds} rounds per policy"
    )
    print(
        "| actions | cycle | success | contacts per step | raw step CPU (us), median [min, max] over rounds "
        "| / random, same round |"
    )
    print("|---|---|---|---|---|---|")
    for name, cycle in (("random", "-"), ("early", args.early), ("late", args.late)):
        times = per_step[name]
        ratios = [t / r for t, r in zip(times, per_step["random"])]
        print(
            f"| {name} | {cycle} | {statistics.fmean(success[name]):.2f} | {statistics.fmean(contacts[name]):.2f} | "
            f"{statistics.median(times):.0f} [{min(times):.0f}, {max(times):.0f}] | "
            f"{statistics.median(ratios):.2f} [{min(ratios):.2f}, {max(ratios):.2f}] |"
        )


if __name__ == "__main__":
    main()
