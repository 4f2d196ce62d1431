"""Overlapping collection with the updates: TorchRL's ``AsyncCollector`` against a hand-rolled thread.

The paper protocol's inner loop, ``--rounds`` times: play one episode (FetchPush, interval
goals, the recipe's exploration policy), add it to the HER replay buffer, then
``--updates`` DDPG updates of batch 256 through ``HERDDPGLoss`` (the recipe's own pieces,
``recipes/train.py``). Three ways to play the episodes, interleaved block by block in one
process, 1 torch thread in the learner:

- ``sync``: the recipe's ``Collector`` in this process; collection and updates take turns;
- ``thread``: the same ``Collector`` driven by a Python thread that plays the next episode
  while this thread updates (a queue of one round; the policy is the live one, so the lag is
  at most one round, as with ``AsyncCollector``);
- ``async``: TorchRL's ``AsyncCollector`` (what ``collection=async`` uses): a process of its
  own on the other core, weights through shared memory.

Usage::

    python benchmarks/bench_async_collection.py --rounds 50 --blocks 2
"""

from __future__ import annotations

import argparse
import logging
import platform
import queue
import statistics
import threading
import time

import torch

from recipes.collectors import make_worker_env
from recipes.utils import make_update, store
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration
from torchrl_herdt.objectives import ForeachSoftUpdate, HERDDPGLoss
from torchrl_herdt.transforms.her import HERRelabelTransform

TASK = "FetchPush"
EPISODE = 50


def learner():
    """The recipe's networks, loss, optimisers, target update and HER buffer for FetchPush."""
    task = get_task(TASK)
    actor, critic, normalizer = make_ddpg_actor_critic(25, 3, 4)
    loss = HERDDPGLoss(actor, critic, action_l2=1.0)
    loss.make_value_estimator(gamma=0.98)
    targets = ForeachSoftUpdate(loss, eps=0.95)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=1e-3, fused=True)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=1e-3, fused=True)
    update = make_update(loss, actor_opt, critic_opt, compile=False)
    rb = make_her_replay_buffer(HERRelabelTransform(SparseGoalReward(task.threshold)), capacity=200_000, batch_size=256)
    return actor, normalizer, update, targets, rb


def make_env():
    return make_worker_env(get_task(TASK), "interval", 1, seed=0)


def episodes(kind: str, policy):
    """An iterator of episodes ``[1, 50]`` and a function that stops what plays them."""
    from torchrl.collectors import AsyncCollector, Collector

    if kind == "async":
        collector = AsyncCollector(
            make_env,
            policy,
            frames_per_batch=EPISODE,
            total_frames=-1,
            device="cpu",
            auto_register_policy_transforms=False,
            num_threads=1,
        )
        it = iter(collector)

        def next_episode():
            collector.update_policy_weights_()
            return next(it).reshape(1, EPISODE)

        return next_episode, collector.shutdown
    collector = Collector(
        make_env(),
        policy,
        frames_per_batch=EPISODE,
        total_frames=-1,
        auto_register_policy_transforms=False,
        env_device="cpu",
        policy_device="cpu",
        storing_device="cpu",
    )
    it = iter(collector)
    if kind == "sync":
        return (lambda: next(it).reshape(1, EPISODE)), collector.shutdown
    ready: queue.Queue = queue.Queue(maxsize=1)  # the thread plays one round ahead, no more
    stop = threading.Event()

    def play():
        while not stop.is_set():
            ready.put(next(it).reshape(1, EPISODE))

    worker = threading.Thread(target=play, daemon=True)
    worker.start()

    def shutdown():
        stop.set()
        while worker.is_alive():  # unblock its put
            try:
                ready.get(timeout=0.1)
            except queue.Empty:
                pass
        collector.shutdown()

    return ready.get, shutdown


def time_rounds(kind: str, rounds: int, updates: int) -> float:
    torch.manual_seed(0)
    actor, normalizer, update, targets, rb = learner()
    next_episode, shutdown = episodes(kind, HERExploration(actor))
    for _ in range(4):  # a warm buffer before the clock starts
        store(next_episode(), rb, normalizer, "episode")
    start = time.perf_counter()
    for _ in range(rounds):
        store(next_episode(), rb, normalizer, "episode")
        for _ in range(updates):
            update(rb.sample())
        targets.step()
    elapsed = time.perf_counter() - start
    shutdown()
    torch.set_num_threads(1)  # TorchRL's process collector hands its worker's thread back on shutdown
    return elapsed


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rounds", type=int, default=50, help="episodes (and rounds of updates) per timing")
    parser.add_argument("--updates", type=int, default=20)
    parser.add_argument("--blocks", type=int, default=2)
    parser.add_argument("--kinds", nargs="+", default=["sync", "thread", "async"], choices=("sync", "thread", "async"))
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    times = {k: [] for k in args.kinds}
    for block in range(args.blocks):
        for kind in args.kinds:
            times[kind].append(time_rounds(kind, args.rounds, args.updates))
            print(f"block {block}: {kind} {times[kind][-1]:.2f} s", flush=True)
    print(
        f"machine: {platform.machine()}, 1 learner thread; torch {torch.__version__}; "
        f"{args.rounds} episodes x {args.updates} updates of 256 per timing, {args.blocks} blocks"
    )
    print("| collection | seconds per timing (median) | ratio to sync |")
    print("|---|---|---|")
    sync = statistics.median(times["sync"]) if "sync" in times else float("nan")
    for kind, values in times.items():
        m = statistics.median(values)
        print(f"| {kind} | {m:.2f} | {m / sync:.2f} |")


if __name__ == "__main__":
    main()
