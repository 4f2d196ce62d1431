"""Loop overhead: one recipe training cycle vs its floor (raw simulator steps + plain DDPG updates).

The recipe's cycle (collector + exploration policy + HER buffer + ``HERDDPGLoss`` updates +
test rollouts) is timed inside ``recipes/train.py`` (``cycle_time_s`` of the second cycle, so
the buffer is warm). Its floor is measured in the same process right after: the same number
of raw gymnasium steps (random actions, resets included) and the same number of plain-PyTorch
DDPG updates (``bench_ddpg_update.PlainUpdate``) timed alone. Peak resident memory of the
process is reported too.

Usage::

    python benchmarks/bench_cycle_overhead.py --task FetchPush --episodes 50 --test-rollouts 100
    python benchmarks/bench_cycle_overhead.py --collection async  # collection beside the updates
    python benchmarks/bench_cycle_overhead.py --collection async --evaluation async  # and the tests

With ``--collection async`` the recipe plays the next episode in a process of its own while
the learner updates, so the cycle can beat the sequential floor (at most by the collection's
share of it: the test rollouts and the updates stay in the learner's process). With
``--evaluation async`` the test rollouts are played in a process of their own as well, from
a copy of the cycle's weights: the second cycle's time then holds the updates, with the
first cycle's test and the next round's collection played beside them (the second cycle's
own test runs after its row is written, beside the cycle that would come next).

Where the learner's part of the cycle goes: the recipe's update calls and its waits for the
collector's rounds are timed inside the same run (``recipes.train``'s ``make_update`` and
``next_round`` wrapped), the rest of the cycle being HER sampling, storing the rounds and the
bookkeeping. ``--learner-threads N`` runs the updates on ``N`` torch threads while the
collector's and the evaluator's processes keep 1 (with ``--collection sync`` the learner's
process collects too)::

    python benchmarks/bench_cycle_overhead.py --collection async --evaluation async --learner-threads 2

``--parallel-update`` runs the recipe with ``parallel_update=true``: each update's actor branch
in a thread of its own beside the critic's (one torch thread each)::

    python benchmarks/bench_cycle_overhead.py --collection async --evaluation async --parallel-update
"""

from __future__ import annotations

import argparse
import platform
import resource
import tempfile
import time

import numpy as np
import torch


from bench_ddpg_update import PlainUpdate, make_batch
from recipes.config import parse_config
from recipes.train import train
from torchrl_herdt.envs.tasks import get_task


def raw_sim_seconds(task: str, goal_distribution: str, steps: int) -> float:
    import gymnasium as gym
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    if goal_distribution == "interval":
        from torchrl_herdt.envs.interval_goals import make_interval_fetch_env

        env = make_interval_fetch_env(task)
    else:
        env = gym.make(f"{task}-v4")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(steps, env.action_space.shape[0])).astype(np.float32)
    start = time.perf_counter()
    episode_length = get_task(task).episode_length
    for t in range(steps):
        env.step(actions[t])
        if (t + 1) % episode_length == 0:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return elapsed


def plain_update_seconds(updates: int) -> float:
    update = PlainUpdate()
    td = make_batch()
    update(td)  # first call allocates Adam state
    start = time.perf_counter()
    for _ in range(updates):
        update(td)
    return time.perf_counter() - start


class LearnerTimes:
    """Times the recipe's update calls and its waits for rounds inside ``recipes.train.train``,
    by wrapping the two names the training loop calls; the first update sets the learner's
    torch threads (the collector's and evaluator's processes are started with the run's 1)."""

    def __init__(self, *, learner_threads: int):
        self.learner_threads = learner_threads
        self.updates: list[float] = []
        self.waits: list[float] = []

    def install(self) -> None:
        import recipes.train as train_module

        make_update, next_round = train_module.make_update, train_module.next_round

        def timed_make_update(*args, **kwargs):
            update = make_update(*args, **kwargs)

            def timed_update(sample):
                if not self.updates:
                    torch.set_num_threads(self.learner_threads)
                start = time.perf_counter()
                out = update(sample)
                self.updates.append(time.perf_counter() - start)
                return out

            return timed_update

        def timed_next_round(*args, **kwargs):
            start = time.perf_counter()
            out = next_round(*args, **kwargs)
            self.waits.append(time.perf_counter() - start)
            return out

        train_module.make_update, train_module.next_round = timed_make_update, timed_next_round

    def last(self, updates: int, rounds: int) -> tuple[float, float]:
        """Seconds in the last ``updates`` update calls and the last ``rounds`` waits."""
        return sum(self.updates[-updates:]), sum(self.waits[-rounds:])


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="FetchPush")
    parser.add_argument("--goal-distribution", default="interval")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--test-rollouts", type=int, default=100)
    parser.add_argument("--algo", default="her")
    parser.add_argument("--collection", default="sync", choices=("sync", "async"))
    parser.add_argument("--evaluation", default="sync", choices=("sync", "async"))
    parser.add_argument("--learner-threads", type=int, default=1, help="torch threads of the learner's updates")
    parser.add_argument(
        "--parallel-update", action="store_true", help="parallel_update=true: the actor's branch in a thread of its own"
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    learner = LearnerTimes(learner_threads=args.learner_threads)
    learner.install()

    with tempfile.TemporaryDirectory() as out:
        cfg = parse_config(
            [
                f"task={args.task}",
                f"goal_distribution={args.goal_distribution}",
                f"algo={args.algo}",
                "cycles=2",
                f"episodes_per_cycle={args.episodes}",
                f"updates_per_episode={args.updates}",
                f"test_rollouts={args.test_rollouts}",
                f"collection={args.collection}",
                f"evaluation={args.evaluation}",
                f"parallel_update={str(args.parallel_update).lower()}",
                "warmup_steps=1000",
                "buffer_size=200000",
                "progress=false",
                "checkpoint_buffer=false",
                f"out_dir={out}/run",
            ]
        )
        history = train(cfg)["history"]
    # TorchRL's process-based collectors hand their workers' threads back to this process when
    # they shut down (collection=async leaves it at 2): the floor is timed on 1 thread, as the
    # recipe's learner was
    torch.set_num_threads(1)
    cycle = history[-1]
    episode_length = get_task(args.task).episode_length
    train_steps = args.episodes * episode_length
    test_steps = args.test_rollouts * episode_length
    updates = args.episodes * args.updates
    sim = raw_sim_seconds(args.task, args.goal_distribution, train_steps + test_steps)
    upd = plain_update_seconds(updates)
    floor = sim + upd
    # the second cycle's rounds: one per num_envs episodes
    in_cycle_updates, waits = learner.last(updates, cfg.episodes_per_cycle // cfg.num_envs)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"machine: {platform.machine()}, {torch.get_num_threads()} torch thread; torch {torch.__version__}")
    print(
        "| task | collection | evaluation | learner threads | parallel update | env steps (train + test) | updates | recipe cycle (s) | its updates (s) | its waits for rounds (s) | raw sim (s) | plain updates (s) | floor (s) | cycle / floor | plain updates / floor | peak RSS (MB) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.task} ({args.goal_distribution}) | {args.collection} | {args.evaluation} | {args.learner_threads} | {'yes' if args.parallel_update else 'no'} | {train_steps} + {test_steps} | {updates} | {cycle['cycle_time_s']:.2f} | "
        f"{in_cycle_updates:.2f} | {waits:.2f} | {sim:.2f} | {upd:.2f} | {floor:.2f} | {cycle['cycle_time_s'] / floor:.2f} | {upd / floor:.2f} | {peak_mb:.0f} |"
    )


if __name__ == "__main__":
    main()
