"""Times HGG's plan for one cycle (its known bottleneck) against the cycle's updates.

Before each cycle, ``algo=hgg`` (``recipes.goal_setting.plan_hgg_cycle``) resets a planning env for
the cycle's 50 episodes, evaluates the trained critic's value at every state of every pool
trajectory (1000 x 51 rows in one call), builds the matching cost ``[P, N]`` and solves the
min-cost bipartite matching (``scipy.optimize.linear_sum_assignment``). This script times each
part with a full pool on interval FetchPush and, in the same process, the cycle's 1000 updates
(20 per episode, batch 256, the recipe's ``make_update`` on ``HERDDPGLoss``) that the plan
precedes: the plan's share of a cycle is at most plan / (plan + updates), the env steps and the
tests of the cycle left out.

The networks and the transform are the recipe's (``recipes.utils.make_networks``, ``make_loss``
and ``recipes.goal_setting.make_hgg`` under ``preset=FetchPush algo=hgg``, sized by the real
env); the pool holds 1000 random walks of 51 achieved goals from the env's own starts, so the
value and the matching see Fetch-sized inputs. Medians over ``--repeats``; one torch thread; this process's CPU time (a loaded
machine's other processes left out) and the wall time.

Usage::

    python benchmarks/bench_hgg_plan.py --repeats 5
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict

from recipes.config import parse_config
from recipes.goal_setting import hgg_round_seeds, make_hgg, seeded_resets
from recipes.utils import make_base_env, make_loss, make_networks, make_optimizers, make_update
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.transforms.hgg import hgg_matching_cost, min_cost_matching

EPISODE_STEPS = 50


def random_walk_pool(initial: torch.Tensor, observation_dim: int, size: int, gen: torch.Generator):
    """``size`` trajectories of ``EPISODE_STEPS + 1`` achieved goals on the table: random walks of
    ~2 cm steps with a drift, from the env's own starts."""
    starts = initial[torch.randint(initial.shape[0], (size,), generator=gen)]
    steps = torch.randn(size, EPISODE_STEPS, initial.shape[-1], generator=gen) * 0.02
    drift = torch.nn.functional.normalize(torch.randn(size, 1, initial.shape[-1], generator=gen), dim=-1) * 0.003
    steps = steps + drift  # 15 cm in a direction of its own: far past the pool's 1 cm entry bar
    steps[..., 2:] = 0.0  # on the table, as a pushed object
    trajectories = torch.cat([starts[:, None], starts[:, None] + steps.cumsum(1)], dim=1)
    observations = torch.randn(size, observation_dim, generator=gen) * 0.1
    return trajectories, observations


def timed(fn, repeats: int) -> tuple[float, float, object]:
    """Median CPU and wall seconds of ``fn()`` over ``repeats`` calls, and its last result."""
    cpu, wall = [], []
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        out = fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return statistics.median(cpu), statistics.median(wall), out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--updates", type=int, default=100, help="updates timed; scaled to the cycle's 1000")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)

    cfg = parse_config(["preset=FetchPush", "algo=hgg"])
    planning_env = make_base_env(cfg.task, cfg.goal_distribution)
    actor, critic, _ = make_networks(cfg, planning_env)
    loss_module, _ = make_loss(cfg, actor, critic)
    hgg = make_hgg(cfg, get_task(cfg.task), planning_env, loss_module)  # the recipe's: its pool size, c, L, value

    seeds = hgg_round_seeds(cfg, 0)
    resets = lambda: seeded_resets(planning_env, seeds)
    reset_cpu, reset_wall, (initial, desired) = timed(resets, args.repeats)
    gen = torch.Generator().manual_seed(0)
    observation_dim = planning_env.observation_spec["observation"].shape[-1]
    size = hgg.pool.pool_size
    trajectories, observations = random_walk_pool(initial, observation_dim, size + size // 10, gen)
    hgg.pool.extend(trajectories, observations)
    assert len(hgg.pool) == size, "the pool is full (a walk that ends within 1 cm of its start stays out)"

    held = hgg.pool.achieved_goals
    p, t1, _ = held.shape
    values_of_pool = lambda: hgg.trajectory_values(hgg.pool.initial_observations, held)  # the plan's value call
    value_cpu, value_wall, values = timed(values_of_pool, args.repeats)
    cost_cpu, cost_wall, (cost, _) = timed(
        lambda: hgg_matching_cost(held, values, initial, desired, c=hgg.c, value_scale=hgg.value_scale), args.repeats
    )
    match_cpu, match_wall, _ = timed(lambda: min_cost_matching(cost), args.repeats)
    plan_cpu, plan_wall, _ = timed(lambda: hgg.plan(initial, desired), args.repeats)

    # the cycle's updates, on batches of the recipe's keys (the sampling is bench_recipe_update.py's)
    update = make_update(loss_module, *make_optimizers(cfg, loss_module).values(), compile=False)
    b = cfg.batch_size
    batch = TensorDict(
        observation=torch.randn(b, observation_dim),
        desired_goal=torch.randn(b, 3),
        action=torch.rand(b, 4) * 2 - 1,
        next=TensorDict(
            observation=torch.randn(b, observation_dim),
            desired_goal=torch.randn(b, 3),
            reward=-torch.ones(b, 1),
            done=torch.zeros(b, 1, dtype=torch.bool),
            terminated=torch.zeros(b, 1, dtype=torch.bool),
            batch_size=[b],
        ),
        batch_size=[b],
    )
    scale = cfg.updates_per_episode * cfg.episodes_per_cycle / args.updates

    def updates():
        for _ in range(args.updates):
            update(batch.clone())

    upd_cpu, upd_wall, _ = timed(updates, max(1, args.repeats // 2))
    upd_cpu, upd_wall = upd_cpu * scale, upd_wall * scale
    n = desired.shape[0]
    print(f"HGG plan, FetchPush interval: pool {size} x {held.shape[1]} states, {n} episodes; 1 thread")
    print("| part | CPU s | wall s |")
    print("|---|---:|---:|")
    table = [
        (f"planning env: {n} seeded resets", reset_cpu, reset_wall),
        (f"critic's value at {p * t1} (state, goal) rows", value_cpu, value_wall),
        (f"matching cost [{cost.shape[0]}, {cost.shape[1]}]", cost_cpu, cost_wall),
        ("min-cost matching (linear_sum_assignment)", match_cpu, match_wall),
        ("plan() whole (value + cost + matching + noise)", plan_cpu, plan_wall),
        (f"the cycle's {int(args.updates * scale)} updates, batch {b}", upd_cpu, upd_wall),
    ]
    for name, c, w in table:
        print(f"| {name} | {c:.3f} | {w:.3f} |")
    share = (plan_cpu + reset_cpu) / (plan_cpu + reset_cpu + upd_cpu)
    print(f"plan + resets / (plan + resets + updates), CPU time: {share:.3f}")


if __name__ == "__main__":
    main()
