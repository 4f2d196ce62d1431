"""Steps per second of the torchrl_herdt envs and of their peers, measured in one run.

- ``PointGoalEnv`` at batch 1 and 64 (env steps/s and frames/s) through ``env.rollout``,
  vs TorchRL's pure-torch ``PendulumEnv`` at batch 1;
- ``make_fetch_env("FetchPush")`` (:class:`~torchrl_herdt.envs.GymGoalEnv`)
  through ``env.rollout`` vs the raw gymnasium ``FetchPush-v4`` loop (``step`` + ``reset``
  at episode end), both with uniform random actions and auto-reset every 50 steps.

Usage::

    python benchmarks/bench_env_overhead.py [--fetch-steps 1000] [--point-steps 3000] [--repeats 5]

Prints a markdown table of medians over ``--repeats`` runs (the two Fetch loops are
interleaved run by run, and their ratio is the median of the per-pair ratios).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch


def _median_rate(fn, steps: int, repeats: int) -> float:
    fn(min(steps, 100))  # warm-up
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn(steps)
        rates.append(steps / (time.perf_counter() - start))
    return statistics.median(rates)


def bench_point(batch: int, steps: int, repeats: int) -> float:
    from torchrl_herdt.envs.point import PointGoalEnv

    env = PointGoalEnv(2, batch_size=(batch,) if batch > 1 else (), seed=0)
    shape = env.action_spec.shape

    def policy(td):
        return td.set("action", torch.rand(shape) * 2 - 1)

    return _median_rate(lambda n: env.rollout(n, policy, break_when_any_done=False), steps, repeats)


def bench_pendulum(steps: int, repeats: int) -> float:
    # TorchRL's own pure-torch env: the peer of PointGoalEnv at batch 1.
    from torchrl.envs import PendulumEnv

    env = PendulumEnv(seed=0)

    def policy(td):
        return td.set("action", torch.rand(1) * 4 - 2)

    return _median_rate(lambda n: env.rollout(n, policy, break_when_any_done=False), steps, repeats)


def bench_fetch_pair(steps: int, repeats: int) -> tuple[float, float, float]:
    """Raw gymnasium vs ``make_fetch_env`` FetchPush, interleaved run by run.

    Returns the median raw rate, the median TorchRL rate and the median of the per-pair
    ratios (TorchRL / raw): interleaving keeps load drift on a shared machine out of the ratio.
    """
    import gymnasium as gym
    import gymnasium_robotics

    from torchrl_herdt.envs.fetch import make_fetch_env

    gym.register_envs(gymnasium_robotics)
    raw_env = gym.make("FetchPush-v4")
    raw_env.reset(seed=0)
    rng = np.random.default_rng(0)
    env = make_fetch_env("FetchPush", seed=0)

    def run_raw(n):
        for _ in range(n):
            action = rng.uniform(-1, 1, 4).astype(np.float32)
            _, _, terminated, truncated, _ = raw_env.step(action)
            if terminated or truncated:
                raw_env.reset()

    def policy(td):
        return td.set("action", torch.rand(4) * 2 - 1)

    def run_torchrl(n):
        env.rollout(n, policy, break_when_any_done=False)

    run_raw(100)
    run_torchrl(100)
    raw_rates, trl_rates = [], []
    for _ in range(repeats):
        for fn, rates in ((run_raw, raw_rates), (run_torchrl, trl_rates)):
            start = time.perf_counter()
            fn(steps)
            rates.append(steps / (time.perf_counter() - start))
    ratios = [t / r for t, r in zip(trl_rates, raw_rates)]
    return statistics.median(raw_rates), statistics.median(trl_rates), statistics.median(ratios)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fetch-steps", type=int, default=1000)
    parser.add_argument("--point-steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.set_num_threads(1)
    import torchrl

    pend = bench_pendulum(args.point_steps, args.repeats)
    p1 = bench_point(1, args.point_steps, args.repeats)
    p64 = bench_point(64, args.point_steps, args.repeats)
    raw, trl, ratio = bench_fetch_pair(args.fetch_steps, args.repeats)
    print(f"torch {torch.__version__}, torchrl {torchrl.__version__}, 1 torch thread, medians of {args.repeats}")
    print("| env | env steps/s | frames/s | ratio |")
    print("|---|---|---|---|")
    print(f"| torchrl PendulumEnv batch 1 (rollout) | {pend:.0f} | {pend:.0f} | 1.00 |")
    print(f"| PointGoalEnv batch 1 (rollout) | {p1:.0f} | {p1:.0f} | {p1 / pend:.2f} of Pendulum |")
    print(f"| PointGoalEnv batch 64 (rollout) | {p64:.0f} | {64 * p64:.0f} | {64 * p64 / p1:.1f}x frames of batch 1 |")
    print(f"| raw gymnasium FetchPush-v4 (step loop) | {raw:.0f} | {raw:.0f} | 1.00 |")
    print(
        f"| make_fetch_env('FetchPush') (rollout) | {trl:.0f} | {trl:.0f} | "
        f"{ratio:.2f} of raw (median of interleaved pairs); "
        f"+{1e3 / trl - 1e3 / raw:.2f} ms/step |"
    )


if __name__ == "__main__":
    main()
