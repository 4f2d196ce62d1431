"""What energy-based prioritisation costs the training loop: one episode's buffer work, uniform vs energy.

The recipe writes one 50-step episode and then draws 20 batches of 256 (``updates_per_episode``)
before the next. This times exactly that unit on a full buffer of Fetch-like transitions, for
:func:`~torchrl_herdt.data.make_her_replay_buffer` with uniform sampling and with
``energy=EpisodeEnergyTransform()`` (the energy scored on ``extend``, draws through
:class:`~torchrl_herdt.data.ProportionalSampler`), interleaved block by block in one process.

Usage::

    python benchmarks/bench_energy_replay.py [--size 1000000] [--blocks 7] [--episodes 30]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch

from bench_her_sampling import T, fetch_like_chunk
from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.transforms.her import HERRelabelTransform

UPDATES_PER_EPISODE = 20


def filled_buffer(size: int, energy: bool, seed: int):
    gen = torch.Generator().manual_seed(seed)
    rb = make_her_replay_buffer(
        HERRelabelTransform(her_ratio=0.8),
        capacity=size,
        batch_size=256,
        energy=EpisodeEnergyTransform() if energy else None,
    )
    for first in range(0, size // T, 200):
        rb.extend(fetch_like_chunk(min(200, size // T - first), first, gen))
    return rb, gen


def episode_unit_ms(rb, gen, first_traj: int, episodes: int) -> float:
    """Median ms of: extend one episode, then draw UPDATES_PER_EPISODE batches."""
    times = []
    for i in range(episodes):
        chunk = fetch_like_chunk(1, first_traj + i, gen)
        t0 = time.perf_counter()
        rb.extend(chunk)
        for _ in range(UPDATES_PER_EPISODE):
            rb.sample()
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=1_000_000)
    parser.add_argument("--blocks", type=int, default=7)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    buffers = {name: filled_buffer(args.size, name == "energy", args.seed) for name in ("uniform", "energy")}
    for rb, _ in buffers.values():  # warm-up
        for _ in range(10):
            rb.sample()
    load_before = os.getloadavg()
    res = {name: [] for name in buffers}
    traj = args.size // T
    for _ in range(args.blocks):  # interleaved: machine noise hits both alike
        for name, (rb, gen) in buffers.items():
            res[name].append(episode_unit_ms(rb, gen, traj, args.episodes))
            traj += args.episodes
    load_after = os.getloadavg()
    uniform, energy = (statistics.median(res[n]) for n in ("uniform", "energy"))
    print(
        f"torch {torch.__version__}, 1 thread; buffer {args.size:.0e} transitions (full); "
        f"medians of {args.blocks} interleaved blocks of {args.episodes} episodes; "
        f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f}\n"
    )
    print(f"| per episode: extend 50 rows + {UPDATES_PER_EPISODE} samples of 256 | ms |")
    print("|---|---:|")
    print(f"| uniform (make_her_replay_buffer) | {uniform:.2f} |")
    print(f"| energy (energy=EpisodeEnergyTransform()) | {energy:.2f} |")
    print(f"| energy / uniform | {energy / uniform:.2f} |")
    print(f"| extra per update | {(energy - uniform) / UPDATES_PER_EPISODE:.3f} |")


if __name__ == "__main__":
    main()
