"""Collection through TorchRL per env step against its floor: the raw simulator plus the actor.

For N = 1, 8 and 16 FetchPush copies (interval goals, 50-step episodes) one round of whole
episodes is timed two ways, interleaved in one process, 1 torch thread:

- **floor**: the raw gymnasium env (``gym.make`` for N = 1, ``SyncVectorEnv`` with auto-reset
  off for N > 1) stepped with the recipe's actor network called on the step's observations
  (``torch.from_numpy`` of the observation and the goal, the ``nn.Module`` forward, the action
  back to numpy), a reset every 50 steps: what any collection has to pay;
- **collection**: the recipe's single-process collector (``recipes.collectors.EpisodeCollector``,
  TorchRL's ``Collector`` without trajectory ids, over
  ``make_fetch_env("FetchPush", goal_distribution="interval", num_envs=N)``, the devices named as
  ``recipes/collectors.py`` names them, HER's exploration around the same actor), one
  ``frames_per_batch = 50 N`` batch per round.

It prints, per N, the CPU time (``time.process_time``: fairer than the wall clock on a loaded
machine) per env step of each and their ratio "collection / floor", medians over ``--repeats``
interleaved pairs. ``--traj-ids`` adds TorchRL's ``Collector`` with its default trajectory ids
(what the recipe collected with before) as a third path in the same rounds. With ``--profile`` it also prints where a collection round's time goes
(``cProfile``, grouped by the code that spends it).

Usage::

    python benchmarks/bench_collection_floor.py --repeats 7 --envs 1 8 16 [--profile] [--traj-ids]
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import time

import numpy as np
import torch

EPISODE = 50
TASK = "FetchPush"


def make_actor(obs_dim: int, goal_dim: int, act_dim: int, hidden: int):
    from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic

    actor, _, _ = make_ddpg_actor_critic(obs_dim, goal_dim, act_dim, hidden_sizes=(hidden,) * 3)
    return actor


class Floor:
    """The raw gymnasium env of ``num_envs`` copies stepped by the actor network, round by round."""

    def __init__(self, num_envs: int, net: torch.nn.Module, seed: int) -> None:
        from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs
        from torchrl_herdt.envs.robotics import robotics_gym

        gym = robotics_gym()
        register_interval_envs()
        env_id = interval_env_id(TASK)
        if num_envs == 1:
            self.env = gym.make(env_id)
        else:
            self.env = gym.vector.SyncVectorEnv(
                [lambda: gym.make(env_id)] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
            )
        self.net = net
        self.obs, _ = self.env.reset(seed=seed)

    @torch.no_grad()
    def round(self) -> None:
        obs = self.obs
        for _ in range(EPISODE):
            o = torch.from_numpy(np.asarray(obs["observation"], dtype=np.float32))
            g = torch.from_numpy(np.asarray(obs["desired_goal"], dtype=np.float32))
            action = self.net(o, g).numpy()
            obs, *_ = self.env.step(action)
        self.obs, _ = self.env.reset()


def make_wrapper_env(num_envs: int, seed: int):
    """The batched env ``make_fetch_env`` built before GymGoalEnv took vector envs: GymWrapper around
    the ``SyncVectorEnv``, an info reader for ``is_success``, ``DoubleToFloat`` on the goal keys."""
    from torchrl.data import Unbounded
    from torchrl.envs import DoubleToFloat, GymWrapper, TransformedEnv
    from torchrl.envs.libs.gym import default_info_dict_reader

    from torchrl_herdt.envs.gym_goal_env import GOAL_KEYS
    from torchrl_herdt.envs.interval_goals import interval_env_id
    from torchrl_herdt.envs.robotics import robotics_gym

    gym = robotics_gym()
    env_id = interval_env_id(TASK)
    vector = gym.vector.SyncVectorEnv(
        [lambda: gym.make(env_id)] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED
    )
    base = GymWrapper(vector, device="cpu")
    spec = {"is_success": Unbounded(shape=(num_envs,), dtype=torch.float32)}
    base.set_info_dict_reader(default_info_dict_reader(["is_success"], spec=spec))
    env = TransformedEnv(base, DoubleToFloat(in_keys=list(GOAL_KEYS)))
    env.set_seed(seed)
    return env


def make_collection(num_envs: int, actor, seed: int, *, wrapper: bool = False, traj_ids: bool = False):
    """The recipe's single collector over ``num_envs`` batched copies; an iterator of rounds.
    ``wrapper``: over :func:`make_wrapper_env` instead of ``make_fetch_env``; ``traj_ids``:
    TorchRL's ``Collector`` with its trajectory ids instead of the recipe's ``EpisodeCollector``."""
    from torchrl.collectors import Collector

    from recipes.collectors import EpisodeCollector
    from torchrl_herdt.envs.fetch import make_fetch_env
    from torchrl_herdt.modules.exploration import HERExploration

    if wrapper:
        env = make_wrapper_env(num_envs, seed)
    else:
        env = make_fetch_env(TASK, goal_distribution="interval", num_envs=num_envs, seed=seed)
    collector = (Collector if traj_ids else EpisodeCollector)(
        env,
        HERExploration(actor),
        frames_per_batch=EPISODE * num_envs,
        total_frames=-1,
        auto_register_policy_transforms=False,
        env_device=env.device,
        policy_device="cpu",
        storing_device=env.device,
    )
    return iter(collector)


def cpu_ms_per_step(fn, num_envs: int) -> float:
    start = time.process_time()
    fn()
    return (time.process_time() - start) / (EPISODE * num_envs) * 1e3


def _cumulative(stats: dict, file_part: str, func: str) -> float:
    """The largest inclusive time of a function ``func`` in a file whose path has ``file_part``
    (the outermost of nested wrappers of one name, e.g. gymnasium's ``step`` wrappers)."""
    times = [v[3] for (file, _, name), v in stats.items() if name == func and file_part in file]
    return max(times, default=0.0)


def profile_rounds(it, rounds: int, num_envs: int) -> None:
    """Where a collection round's time goes (``cProfile`` inclusive times, process time).

    The profiler's own cost falls on Python calls, so the TorchRL rows read larger here than
    they cost unprofiled (and the simulator's share smaller): the shares rank the parts.
    """
    profiler = cProfile.Profile(time.process_time)
    profiler.enable()
    for _ in range(rounds):
        next(it)
    profiler.disable()
    stats = pstats.Stats(profiler).stats
    total = _cumulative(stats, "collectors/_single.py", "rollout")
    simulator = max(
        _cumulative(stats, "gymnasium/vector/sync_vector_env.py", "step"),
        _cumulative(stats, "gymnasium/wrappers/common.py", "step"),
    )
    wrapper_step = max(
        _cumulative(stats, "gym_goal_env.py", "_step"),
        _cumulative(stats, "envs/gym_like.py", "_step"),
        _cumulative(stats, "transforms/_base.py", "_step"),
    )
    env_step = _cumulative(stats, "envs/common.py", "step")
    step_and_reset = _cumulative(stats, "envs/common.py", "_step_and_maybe_reset")
    policy = _cumulative(stats, "exploration.py", "forward")
    net = _cumulative(stats, "actor_critic.py", "forward")
    explore = _cumulative(stats, "exploration.py", "explore")
    type_checks = _cumulative(stats, "data/tensor_specs.py", "type_check")
    parts = (
        ("gymnasium / MuJoCo step (the floor's)", simulator),
        ("actor network forward (the floor's)", net),
        ("obs dict -> TensorDict (the env wrapper's _step, transforms)", wrapper_step - simulator),
        ("EnvBase.step: reward / done completion (spec type checks: off)", env_step - wrapper_step),
        ("step_and_maybe_reset: step_mdp, done check, resets", step_and_reset - env_step),
        ("exploration draws (HERExploration.explore)", explore),
        ("policy call around the network (module call, exploration type, set)", policy - net - explore),
        ("collector bookkeeping (carrier, traj ids, stacking the batch)", total - step_and_reset - policy),
    )
    steps = rounds * EPISODE * num_envs
    print(f"\nN = {num_envs}: profiled {total / steps * 1e3:.3f} ms per env step (cProfile inflates Python)")
    print("| part | ms per env step (profiled) | share |\n|---|---:|---:|")
    for name, value in parts:
        print(f"| {name} | {value / steps * 1e3:.3f} | {value / total:.0%} |")
    if type_checks:
        print(f"| (spec type checks inside the above) | {type_checks / steps * 1e3:.3f} | {type_checks / total:.0%} |")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[1, 8, 16])
    parser.add_argument("--repeats", type=int, default=7, help="interleaved pairs per N (rounds of 50 steps)")
    parser.add_argument("--hidden", type=int, default=256, help="the actor's hidden size (the recipe's: 256)")
    parser.add_argument("--profile", action="store_true", help="also print a grouped profile per N")
    parser.add_argument(
        "--wrapper", action="store_true", help="also time the old batched env (GymWrapper + DoubleToFloat), N > 1"
    )
    parser.add_argument("--traj-ids", action="store_true", help="also time TorchRL's Collector with its trajectory ids")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(0)
    load = os.getloadavg()
    actor = make_actor(25, 3, 4, args.hidden)
    rows = []
    for n in args.envs:
        floor = Floor(n, actor.module, seed=0)
        paths = {"collection": make_collection(n, actor, seed=0)}
        if args.traj_ids:
            paths["Collector with traj ids"] = make_collection(n, actor, seed=0, traj_ids=True)
        if args.wrapper and n > 1:
            paths["GymWrapper + DoubleToFloat"] = make_collection(n, actor, seed=0, wrapper=True)
        floor.round()  # warm-up
        for it in paths.values():
            next(it)
        floor_ms, ms, ratios = [], {p: [] for p in paths}, {p: [] for p in paths}
        for _ in range(args.repeats):
            f = cpu_ms_per_step(floor.round, n)
            floor_ms.append(f)
            for name, it in paths.items():
                c = cpu_ms_per_step(lambda it=it: next(it), n)
                ms[name].append(c)
                ratios[name].append(c / f)
        for name in paths:
            rows.append(
                (n, name, statistics.median(floor_ms), statistics.median(ms[name]), statistics.median(ratios[name]))
            )
        if args.profile:
            profile_rounds(paths["collection"], max(2, args.repeats // 2), n)
    print(
        f"\nload average {load[0]:.2f} before, {os.getloadavg()[0]:.2f} after; torch {torch.__version__}, "
        f"1 thread, CPU ms per env step, medians of {args.repeats} interleaved pairs"
    )
    print("| N | path | floor: raw step + actor | collection | collection / floor |\n|---:|---|---:|---:|---:|")
    for n, name, f, c, r in rows:
        print(f"| {n} | {name} | {f:.3f} | {c:.3f} | {r:.2f} |")


if __name__ == "__main__":
    main()
