"""Warm-up benchmark: vectorised evolution of 50 trees vs the plain per-individual reference.

Usage: python benchmarks/bench_warmup.py [--tasks FetchPush FetchPickAndPlace] [--ref-pairs 2]
       [--synthetic] [--seed 0] [--figures benchmarks/figures]

Pairs come from ``make_fetch_env(task, goal_distribution="interval")`` (starts: the object's
initial position, targets: the desired goal), mapped through ``GoalGrid.from_bounds`` over
the padded box spanned by them (20 cells). The reference (``reference_evolution.py``) runs
on the first ``--ref-pairs`` pairs in the same process, right after the vectorised run.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import reference_evolution as ref  # noqa: E402

from torchrl_herdt.trees.evolution import EvolutionConfig  # noqa: E402
from torchrl_herdt.trees.goal_grid import GoalGrid  # noqa: E402
from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up  # noqa: E402


def pairs_for(task, num_pairs, seed, synthetic):
    dims = (0, 1) if task in ("FetchPush", "FetchSlide") else None
    if synthetic:
        gen = torch.Generator().manual_seed(seed)
        d = 2 if dims else 3
        starts = torch.rand(num_pairs, d, generator=gen) * 0.2 + 1.2
        targets = starts + (torch.rand(num_pairs, d, generator=gen) - 0.5) * 0.3
        return starts, targets
    from torchrl_herdt.envs.fetch import make_fetch_env

    env = make_fetch_env(task, goal_distribution="interval", seed=seed)
    return sample_start_target_pairs(env, num_pairs, dims=dims)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", nargs="+", default=["FetchPush", "FetchPickAndPlace"])
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--ref-pairs", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--synthetic", action="store_true")
    parser.add_argument("--grid", choices=["bounds", "authors"], default="bounds",
                        help="GoalGrid.from_bounds over the padded pair box (20 cells) or the authors' ceil(10x)")
    parser.add_argument("--figures", default=os.path.join(os.path.dirname(__file__), "figures"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"python {platform.python_version()} torch {torch.__version__} cpu {os.cpu_count()} cores")
    for task in args.tasks:
        starts, targets = pairs_for(task, args.pairs, args.seed, args.synthetic)
        if args.grid == "bounds":
            grid = grid_for_pairs(starts, targets, cells=20)
        else:
            grid = GoalGrid.authors_preset(starts.shape[-1])
        config = EvolutionConfig()
        t0 = time.perf_counter()
        result = warm_up(starts, targets, grid, config=config, seed=args.seed)
        wall = time.perf_counter() - t0
        cfg = result.config
        s_cells, g_cells = grid.to_cell(starts), grid.to_cell(targets)
        manhattan = (g_cells - s_cells).abs().sum(-1)
        ok = result.reached & (manhattan > 0)
        ratio = (result.path_length[ok].float() / manhattan[ok].float()).mean().item() if ok.any() else float("nan")
        sizes = result.trees.num_nodes.float()
        print(f"\n== {task} grid={args.grid} ({grid!r}): K={len(starts)} dim={grid.dim} generations<={cfg.generations} "
              f"pop={cfg.population_size} episodes={cfg.episodes} horizon={cfg.episode_length}")
        print(f"vectorised wall {wall:.1f} s ({wall / len(starts):.2f} s/tree), generations run "
              f"{result.generations_run}, solved (max fitness) {(result.stopped_at >= 0).sum().item()}/{len(starts)}")
        print(f"reached {result.reached.float().mean().item() * 100:.0f}%  path/manhattan {ratio:.3f}  "
              f"manhattan mean {manhattan.float().mean():.1f}  tree nodes mean {sizes.mean():.1f} "
              f"median {sizes.median():.0f} max {sizes.max():.0f}")
        # Reference on a subset, same process.
        t0 = time.perf_counter()
        ref_gens = []
        for i in range(min(args.ref_pairs, len(starts))):
            _, gens, solved = ref.evolve_pair(
                s_cells[i].tolist(), g_cells[i].tolist(), result.optimal_return[i].item(), seed=args.seed + i,
                population=cfg.population_size, generations=cfg.generations, episodes=cfg.episodes,
                horizon=cfg.episode_length,
            )
            ref_gens.append((gens, solved))
        ref_wall = time.perf_counter() - t0
        n_ref = max(1, min(args.ref_pairs, len(starts)))
        per_tree_ref = ref_wall / n_ref
        print(f"reference {ref_wall:.1f} s for {n_ref} pairs ({per_tree_ref:.2f} s/tree; generations, solved: "
              f"{ref_gens}); vectorised-pair generations on the same pairs: "
              f"{result.stopped_at[:n_ref].tolist()}")
        print(f"speed-up per tree {per_tree_ref / (wall / len(starts)):.1f}x")
        os.makedirs(args.figures, exist_ok=True)
        k = int(torch.argmax((result.reached & (manhattan >= 4)).float() * manhattan.float()))
        tag = f"{task.lower()}_{args.grid}"
        result.trees.plot(os.path.join(args.figures, f"warmup_tree_{tag}.png"), track=k,
                          title=f"{task} pair {k}: {s_cells[k].tolist()} -> {g_cells[k].tolist()}")
        print(f"tree of pair {k} (start {s_cells[k].tolist()}, target {g_cells[k].tolist()}):")
        print(result.trees.to_text(k))
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot(result.history[k].numpy(), label=f"pair {k}")
        ax.plot(result.history.mean(0).numpy(), "--", label="mean of 50 pairs")
        ax.set_xlabel("generation")
        ax.set_ylabel("best fitness (mean return)")
        ax.set_title(f"{task} warm-up convergence")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(args.figures, f"warmup_convergence_{tag}.png"), dpi=120)
        plt.close(fig)


if __name__ == "__main__":
    main()
