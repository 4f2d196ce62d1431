"""Overhead of ``CurriculumGoalTransform`` per env step: reset feedback + per-step reward and success.

Env steps per second, random actions, 50-step episodes, of four envs built the same way:
the bare env (``plain``), a ``TransformedEnv`` with an empty ``Compose()`` (TorchRL's wrapping
cost), and with the curriculum transform (K = 50 tracks of single-leaf +x trees, a 3 x 256
actor and critic for the feedback) with feedback on and off. The four alternate within each
repeat; the table gives medians over repeats and the ratios to ``plain``. ``--num-envs N``
batches N envs (the point env natively, Fetch through ``make_fetch_env(num_envs=N)``), so each
reset hands out N goals at once.

``--per-call`` instead times the transform's own hooks, called directly on the base env's
output (``_reset`` with every env resetting, ``_step``), ``--calls`` times each, and reports the
minimum and the median per call: the minimum is robust to a loaded machine, which makes it the
figure to compare two versions of the transform by (run each version's checkout in turn).

Usage::

    python benchmarks/bench_curriculum_overhead.py --env point --repeats 5
    python benchmarks/bench_curriculum_overhead.py --env FetchPush --num-envs 8 --repeats 3
    python benchmarks/bench_curriculum_overhead.py --env point --num-envs 8 --per-call --calls 2000
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

from torchrl.envs import Compose, TransformedEnv

from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.trees import DecisionTree, GoalGrid

EPISODE = 50
TRACKS = 50


def plus_x_trees(k: int, dim: int) -> DecisionTree:
    """``k`` single-leaf trees that always take +x."""
    z = torch.zeros(k, 1, dtype=torch.long)
    return DecisionTree(
        z, z, z, z - 1, z - 2, torch.zeros(k, 2, dtype=torch.long), torch.zeros(k, dtype=torch.long), input_dim=dim
    )


def make_env(name: str, num_envs: int):
    if name == "point":
        from torchrl_herdt.envs.point import PointGoalEnv

        return PointGoalEnv(2, episode_length=EPISODE, batch_size=(num_envs,) if num_envs > 1 else (), seed=0)
    from torchrl_herdt.envs.fetch import make_fetch_env

    return make_fetch_env(name, seed=0, num_envs=num_envs)


def curriculum(env, name: str, *, feedback: bool) -> CurriculumGoalTransform:
    obs_dim = env.observation_spec["observation"].shape[-1]
    goal_dim = env.observation_spec["desired_goal"].shape[-1]
    act_dim = env.action_spec.shape[-1]
    actor, critic, _ = make_ddpg_actor_critic(obs_dim, goal_dim, act_dim)
    grid = GoalGrid([0.0, 0.0], 0.1) if name == "point" else GoalGrid.authors_preset(2)
    starts = torch.zeros(TRACKS, goal_dim) + 0.5
    return CurriculumGoalTransform(
        TreePolicy(plus_x_trees(TRACKS, 2), grid),
        starts,
        starts + 0.4,
        actor=actor if feedback else None,
        critic=critic if feedback else None,
        feedback=feedback,
    )


def with_curriculum(name: str, num_envs: int, *, feedback: bool):
    env = make_env(name, num_envs)
    # .train(): releases before the freeze switch handed out curriculum goals in training mode only
    return TransformedEnv(env, curriculum(env, name, feedback=feedback)).train()


def steps_per_second(env, episodes: int, num_envs: int) -> float:
    env.rollout(EPISODE, break_when_any_done=False)  # warm
    t0 = time.perf_counter()
    env.rollout(EPISODE * episodes, break_when_any_done=False)
    return EPISODE * episodes * num_envs / (time.perf_counter() - t0)


def per_call_us(name: str, num_envs: int, calls: int, *, feedback: bool) -> dict[str, tuple[float, float]]:
    """``{hook: (min, median)}`` microseconds per call of the transform's ``_reset`` and ``_step``."""
    from tensordict import TensorDict

    base = make_env(name, num_envs)
    transform = curriculum(base, name, feedback=feedback)
    transform.train()  # releases before the freeze switch needed training mode
    batch = base.batch_size
    reset_mask = TensorDict({"_reset": torch.ones(*batch, 1, dtype=torch.bool)}, batch)
    first = base.reset()
    td = transform._reset(reset_mask, first.clone())
    td.set("action", base.action_spec.rand())
    nxt = base.step(td.clone())["next"]
    out = {}
    for hook, call in (
        ("_reset", lambda: transform._reset(reset_mask, first.clone())),
        ("_step", lambda: transform._step(td, nxt.clone())),
    ):
        times = []
        for _ in range(calls):
            t0 = time.perf_counter()
            call()
            times.append(time.perf_counter() - t0)
        out[hook] = (1e6 * min(times), 1e6 * statistics.median(times))
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="point", help="point or a Fetch task (FetchPush, ...)")
    parser.add_argument("--num-envs", type=int, default=1)
    parser.add_argument(
        "--episodes", type=int, default=None, help="episodes per measurement (default: 100 point, 10 Fetch)"
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--per-call", action="store_true", help="time the transform's hooks directly")
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.per_call:
        print(
            f"{args.env}, num_envs {args.num_envs}, {args.calls} calls per hook, 1 torch thread, "
            f"1-min load {os.getloadavg()[0]:.1f}\n"
        )
        print("| env | feedback | _reset min / median (us) | _step min / median (us) |")
        print("|---|---|---|---|")
        for feedback in (True, False):
            t = per_call_us(args.env, args.num_envs, args.calls, feedback=feedback)
            print(
                f"| {args.env} x{args.num_envs} | {'on' if feedback else 'off'} | {t['_reset'][0]:.0f} / {t['_reset'][1]:.0f} "
                f"| {t['_step'][0]:.0f} / {t['_step'][1]:.0f} |"
            )
        return 0
    episodes = args.episodes or (100 if args.env == "point" else 10)
    builders = {
        "plain": lambda: make_env(args.env, args.num_envs),
        "TransformedEnv(Compose())": lambda: TransformedEnv(make_env(args.env, args.num_envs), Compose()),
        "curriculum + feedback": lambda: with_curriculum(args.env, args.num_envs, feedback=True),
        "curriculum, feedback off": lambda: with_curriculum(args.env, args.num_envs, feedback=False),
    }
    rates: dict[str, list[float]] = {name: [] for name in builders}
    for _ in range(args.repeats):
        for name, build in builders.items():
            rates[name].append(steps_per_second(build(), episodes, args.num_envs))
    plain = statistics.median(rates["plain"])
    print(
        f"{args.env}, num_envs {args.num_envs}, {episodes} episodes x {args.repeats} repeats, 1 torch thread, "
        f"1-min load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n"
    )
    print("| env | " + " | ".join(builders) + " |")
    print("|---|" + "---|" * len(builders))
    cells = [f"{statistics.median(r):.0f} ({statistics.median(r) / plain:.2f}x)" for r in rates.values()]
    print(f"| {args.env} x{args.num_envs} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
