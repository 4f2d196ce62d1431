"""Time HER sampling (batch 256) from 1e5 and 1e6 Fetch-like transitions.

Compares, on the same data in the same run, the buffer of
:func:`torchrl_herdt.data.make_her_replay_buffer` (exact ``future`` goals,
``ag_{t+1..T}``) with ``torchrl.data.HERReplayBuffer`` (``future`` on the root achieved goal)
and a plain ``TensorDictReplayBuffer`` sample (no relabelling) as the floor. Data: episodes
of 50 steps, observation 25, goals 3, action 4, ``her_ratio`` 0.8, torch threads pinned to 1.

Usage::

    python benchmarks/bench_her_sampling.py [--sizes 100000 1000000] [--repeats 7] [--calls 200]

Prints a Markdown table of per-sample medians (ms) and the ratio peer / ours, then whether
each HER buffer still samples after its circular storage wrapped.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time

import tensordict
import torch
import torchrl
from tensordict import TensorDict
from torchrl.data import HERReplayBuffer, LazyTensorStorage, TensorDictReplayBuffer

from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.transforms.her import HERRelabelTransform

T = 50
OBS, GOAL, ACT = 25, 3, 4


def fetch_like_chunk(episodes: int, first_traj: int, generator: torch.Generator) -> TensorDict:
    """``episodes`` whole episodes of ``T`` steps, flat ``[episodes * T]`` like a collector batch."""
    n = episodes * T
    steps = 0.01 * torch.randn(episodes, T + 1, GOAL, generator=generator)
    ag_all = (torch.rand(episodes, 1, GOAL, generator=generator) + steps.cumsum(1)).float()
    ag, next_ag = ag_all[:, :-1].reshape(n, GOAL), ag_all[:, 1:].reshape(n, GOAL)
    goal = torch.rand(episodes, 1, GOAL, generator=generator).expand(episodes, T, GOAL).reshape(n, GOAL)
    done = torch.zeros(episodes, T, 1, dtype=torch.bool)
    done[:, -1] = True
    done = done.reshape(n, 1)
    reward = SparseGoalReward(0.05)(next_ag, goal).unsqueeze(-1)
    traj = (first_traj + torch.arange(episodes)).repeat_interleave(T)
    return TensorDict(
        {
            "observation": torch.randn(n, OBS, generator=generator),
            "achieved_goal": ag,
            "desired_goal": goal.clone(),
            "action": torch.rand(n, ACT, generator=generator) * 2 - 1,
            "done": torch.zeros(n, 1, dtype=torch.bool),
            "terminated": torch.zeros(n, 1, dtype=torch.bool),
            "truncated": torch.zeros(n, 1, dtype=torch.bool),
            ("collector", "traj_ids"): traj,
            "next": {
                "observation": torch.randn(n, OBS, generator=generator),
                "achieved_goal": next_ag,
                "desired_goal": goal.clone(),
                "reward": reward,
                "done": done,
                "terminated": torch.zeros(n, 1, dtype=torch.bool),
                "truncated": done.clone(),
            },
        },
        batch_size=[n],
    )


def peer_reward(td):
    return SparseGoalReward(0.05)(td["next", "achieved_goal"], td["desired_goal"]).unsqueeze(-1)


def time_calls(fn, calls: int) -> float:
    """Median wall time of one call, in ms."""
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def bench(size: int, repeats: int, calls: int, seed: int) -> dict[str, float]:
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    ours = make_her_replay_buffer(HERRelabelTransform(her_ratio=0.8), capacity=size, batch_size=256)
    peer = HERReplayBuffer(
        reward_fn=peer_reward,
        her_ratio=0.8,
        strategy="future",
        storage=LazyTensorStorage(size),
        batch_size=256,
    )
    plain = TensorDictReplayBuffer(storage=LazyTensorStorage(size), batch_size=256)
    chunk_eps = 200
    t_ext = {"ours": 0.0, "peer": 0.0}
    for first in range(0, size // T, chunk_eps):
        chunk = fetch_like_chunk(min(chunk_eps, size // T - first), first, gen)
        t0 = time.perf_counter()
        ours.extend(chunk)
        t_ext["ours"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        peer.extend(chunk)
        t_ext["peer"] += time.perf_counter() - t0
        plain.extend(chunk)
    assert len(ours) == len(peer) == len(plain) == size
    fns = {"ours": ours.sample, "peer": peer.sample, "plain": plain.sample}
    for name, fn in fns.items():  # warm-up; also builds the peer's episode cache
        try:
            for _ in range(10):
                fn()
        except RuntimeError as err:  # torchrl 0.14.1: first sample after filling the storage
            print(f"  [{name} warm-up at size {size}: RuntimeError: {str(err)[:120]}]")
            for _ in range(10):
                fn()
    res = {name: [] for name in fns}
    for _ in range(repeats):  # interleaved so that machine noise hits all alike
        for name, fn in fns.items():
            res[name].append(time_calls(fn, calls))
    out = {name: statistics.median(v) for name, v in res.items()}
    out["extend_ours_s"], out["extend_peer_s"] = t_ext["ours"], t_ext["peer"]
    return out


def wrap_check(seed: int) -> str:
    """Sample after writing into a full storage (wrap-around): which buffer keeps working."""
    gen = torch.Generator().manual_seed(seed)
    ours = make_her_replay_buffer(HERRelabelTransform(), capacity=1000, batch_size=256)
    peer = HERReplayBuffer(reward_fn=peer_reward, storage=LazyTensorStorage(1000), batch_size=256)
    status = {}
    for i in range(3):  # 3 x 500 transitions into 1000 slots
        chunk = fetch_like_chunk(10, 10 * i, gen)
        for name, rb in (("ours", ours), ("torchrl HERReplayBuffer", peer)):
            rb.extend(chunk.clone())
            try:
                rb.sample()
                status.setdefault(name, "ok")
            except RuntimeError as err:
                status[name] = f"RuntimeError after wrap ({str(err)[:60]})"
    return "; ".join(f"{k}: {v}" for k, v in status.items())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[100_000, 1_000_000])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--calls", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(
        f"torch {torch.__version__}, torchrl {torchrl.__version__}, tensordict "
        f"{tensordict.__version__}, python {platform.python_version()}, threads 1, "
        f"seed {args.seed}, repeats {args.repeats} x {args.calls} calls\n"
    )
    print(
        "| transitions | ours (ms) | torchrl HERReplayBuffer (ms) | plain sample (ms) "
        "| peer / ours | extend all, ours / peer (s) |"
    )
    print("|---|---|---|---|---|---|")
    for size in args.sizes:
        r = bench(size, args.repeats, args.calls, args.seed)
        print(
            f"| {size:.0e} | {r['ours']:.3f} | {r['peer']:.3f} | {r['plain']:.3f} | "
            f"{r['peer'] / r['ours']:.2f} | {r['extend_ours_s']:.1f} / {r['extend_peer_s']:.1f} |",
            flush=True,
        )
    print(f"\nwrap-around (capacity 1000, 1500 transitions written): {wrap_check(args.seed)}")


if __name__ == "__main__":
    main()
