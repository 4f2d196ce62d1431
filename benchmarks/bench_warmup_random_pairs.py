"""Warm-up quality on random start/target pairs: how many trees reach their targets, how directly, how fast.

For each grid dimension (2-D, 3-D), ``--pairs`` start/target pairs uniform in the unit square /
cube (``torch.Generator().manual_seed(--pairs-seed)``; the defaults were tuned on seed 0, so
seed 1 is held out), a fit grid of 20 cells per axis (``grid_for_pairs(..., cells=20,
pad=0.0)``), and ``warm_up(..., seed=0)`` under each evolution setting:

- ``authors``: ``EvolutionConfig.authors()``, the paper's all-random initial population,
  stopping a pair at a walk of maximum return (population 50, 40 / 50 generations);
- ``shortest stop``: the same population, stopping a pair at a walk of Manhattan length;
- ``default``: ``EvolutionConfig()``, half of each population seeded with a bracket tree
  around the target, and the shortest-walk stop.

``--goal-conditioned`` instead evolves one goal-conditioned tree
(:mod:`torchrl_herdt.trees.goal_conditioned`) on the pairs of seed ``--pairs-seed - 1`` and walks it,
with no further evolution, on the held-out pairs of ``--pairs-seed``.

Columns: share of trees whose deterministic walk reaches the target, mean walk length over the
Manhattan distance (trees that reach), wall time for all pairs (one process; numba with
``NUMBA_NUM_THREADS`` threads, set it to 1 for the one-core figure), the most generations a
pair ran. Prints the Markdown table for benchmarks/studies/warm-up.md.

Usage::

    NUMBA_NUM_THREADS=1 python benchmarks/bench_warmup_random_pairs.py --pairs 50 --pairs-seed 1
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import torch

from torchrl_herdt.trees import (
    EvolutionConfig,
    evolve_goal_conditioned_tree,
    grid_for_pairs,
    walk_goal_conditioned,
    warm_up,
)

SETTINGS = {
    "authors": EvolutionConfig.authors(),
    "shortest stop": EvolutionConfig.authors(early_stop="shortest"),
    "default (half seeded, shortest stop)": EvolutionConfig(),
}


def measure(dim: int, pairs: int, pairs_seed: int, config: EvolutionConfig) -> dict:
    generator = torch.Generator().manual_seed(pairs_seed)
    starts = torch.rand(pairs, dim, generator=generator)
    targets = torch.rand(pairs, dim, generator=generator)
    grid = grid_for_pairs(starts, targets, cells=20, pad=0.0)
    manhattan = (grid.to_cell(starts) - grid.to_cell(targets)).abs().sum(-1).clamp_min(1)
    t0 = time.perf_counter()
    result = warm_up(starts, targets, grid, config=config, seed=0)
    seconds = time.perf_counter() - t0
    reached = result.reached
    ratio = (result.path_length[reached].float() / manhattan[reached]).mean().item() if reached.any() else float("nan")
    return {
        "reach": reached.float().mean().item(),
        "ratio": ratio,
        "seconds": seconds,
        "generations": result.generations_run,
    }


def cell_pairs(dim: int, pairs: int, pairs_seed: int):
    generator = torch.Generator().manual_seed(pairs_seed)
    starts = torch.rand(pairs, dim, generator=generator)
    targets = torch.rand(pairs, dim, generator=generator)
    grid = grid_for_pairs(starts, targets, cells=20, pad=0.0)
    return grid.to_cell(starts), grid.to_cell(targets)


def measure_goal_conditioned(
    dim: int, pairs: int, pairs_seed: int, config: EvolutionConfig, *, figures: str | None = None, tag: str = ""
) -> dict:
    train_starts, train_targets = cell_pairs(dim, pairs, pairs_seed - 1)
    starts, targets = cell_pairs(dim, pairs, pairs_seed)
    t0 = time.perf_counter()
    result = evolve_goal_conditioned_tree(train_starts, train_targets, config=config, seed=0)
    seconds = time.perf_counter() - t0
    reached, steps = walk_goal_conditioned(result.tree, starts, targets)
    manhattan = (starts - targets).abs().sum(-1).clamp_min(1)
    ratio = (steps[reached].float() / manhattan[reached]).mean().item() if reached.any() else float("nan")
    if figures is not None:  # the Fig. 4 analogue: the tree, and its best mean fitness per generation
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        stem = f"{figures}/goal_conditioned_tree_{dim}d_{tag}"
        result.tree.plot(f"{stem}.png", title=f"goal-conditioned tree, {dim}-D ({tag}); it reads cell - target + 19")
        fig, ax = plt.subplots(figsize=(5, 3.5))
        ax.plot(result.history[0].numpy(), marker="o")
        ax.set_xlabel("generation")
        ax.set_ylabel("best mean fitness over the pairs")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        fig.savefig(f"{stem}_convergence.png", dpi=110)
        plt.close(fig)
    return {
        "train": result.reached.float().mean().item(),
        "reach": reached.float().mean().item(),
        "ratio": ratio,
        "seconds": seconds,
        "generations": result.history.shape[-1] - 1,
        "nodes": int(result.tree.num_nodes[0]),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--pairs-seed", type=int, default=1)
    parser.add_argument("--dims", type=int, nargs="+", default=[2, 3])
    parser.add_argument(
        "--goal-conditioned", action="store_true", help="one goal-conditioned tree, walked on held-out pairs"
    )
    parser.add_argument(
        "--figures", default=None, help="with --goal-conditioned: save each tree and its convergence here"
    )
    args = parser.parse_args(argv)
    if args.goal_conditioned:
        print(
            "| grid | evolution | training pairs reached | held-out pairs reached | walk / Manhattan (held out) "
            "| internal nodes | evolution time | generations |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for dim in args.dims:
            for name, tag, config in (
                ("default (seeded bracket)", "seeded", EvolutionConfig()),
                ("all-random population", "random", EvolutionConfig.authors(early_stop="shortest")),
            ):
                m = measure_goal_conditioned(dim, args.pairs, args.pairs_seed, config, figures=args.figures, tag=tag)
                print(
                    f"| {dim}-D | {name} | {m['train']:.2f} | {m['reach']:.2f} | {m['ratio']:.2f} | {m['nodes']} "
                    f"| {m['seconds']:.1f} s | {m['generations']} |",
                    flush=True,
                )
        print(
            f"\n1-min load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'all')}"
        )
        return 0
    # compile the numba kernels outside the timings
    measure(2, 2, 0, EvolutionConfig(population_size=4, generations=1))
    rows = []
    for dim in args.dims:
        for name, config in SETTINGS.items():
            m = measure(dim, args.pairs, args.pairs_seed, config)
            rows.append(
                f"| {dim}-D | {name} | {m['reach']:.2f} | {m['ratio']:.2f} | {m['seconds']:.1f} s | {m['generations']} |"
            )
            print(rows[-1], flush=True)
    load = os.getloadavg()[0]
    print(
        f"\n{args.pairs} random pairs per grid (pairs seed {args.pairs_seed}), fit grid of 20 cells, warm_up seed 0; "
        f"torch {torch.__version__}, Python {platform.python_version()}, NUMBA_NUM_THREADS="
        f"{os.environ.get('NUMBA_NUM_THREADS', 'all')}, 1-min load at the end {load:.1f} on {os.cpu_count()} cores\n"
    )
    print(
        "| grid | evolution | trees reaching their target | walk / Manhattan (reaching trees) | time for all trees | most generations a pair ran |"
    )
    print("|---|---|---|---|---|---|")
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
