"""Warm-up benchmark: evolution of 50 trees (numba and torch backends) vs the plain reference.

Usage: python benchmarks/bench_warmup.py [--tasks FetchPush FetchPickAndPlace] [--grid authors]
       [--reward negative_distance] [--backends numba torch] [--numba-threads 1] [--ref-pairs 2] [--ref-seconds 60]
       [--measure-compile] [--synthetic] [--seed 0] [--figures benchmarks/figures]

Pairs come from ``make_fetch_env(task, goal_distribution="interval")`` (starts: the object's
initial position, targets: the desired goal), mapped through ``GoalGrid.authors_preset`` (the
authors' 10 cm cells) or ``GoalGrid.from_bounds`` over the padded box spanned by them (20
cells). Every backend in ``--backends`` evolves the same 50 pairs in the same process, one
after the other; the reference (``reference_evolution.py``, with its reward switched to
``--reward``) then runs on ``--ref-pairs`` pairs that the initial population did not solve,
for at most ``--ref-seconds``, and the speed-up is the ratio of seconds per evaluated
individual (the per-tree ratio at equal work; the reference stops inside the generation where it
solves a pair, the evolution finishes that generation for all pairs, so whole-pair times
of different pairs do not compare). Load averages are printed around
every timed section: the machine is shared. Figures (Fig. 4 analogue) come from the first backend.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import subprocess
import sys
import tempfile
import time

import torch

import reference_evolution as ref  # benchmarks/, the script's folder, is first on sys.path

from torchrl_herdt.trees import leaf_q_kernel
from torchrl_herdt.trees import EvolutionConfig
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up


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


def load() -> str:
    return "load %.2f/%.2f/%.2f" % os.getloadavg()


def set_reference_reward(name: str) -> None:
    """Switch the reference's reward (it hard-codes Eq. 5) to the one the evolution uses."""
    if name == "inverse_distance":
        return

    def negative_distance(cell, target):
        d = math.sqrt(sum((c - g) ** 2 for c, g in zip(cell, target)))
        return (1.0, True) if d == 0 else (-d, False)

    ref.reward = negative_distance


def measure_compile() -> float:
    """Seconds to compile the numba kernels in a fresh process with an empty cache."""
    code = "from torchrl_herdt.trees import leaf_q_kernel as k; k._kernels(); print(k.kernel_compile_seconds())"
    with tempfile.TemporaryDirectory() as cache:
        out = subprocess.run(
            [sys.executable, "-c", code],
            env={**os.environ, "NUMBA_CACHE_DIR": cache},
            capture_output=True,
            text=True,
            check=True,
        )
    return float(out.stdout.strip().splitlines()[-1])


class _OutOfTime(Exception):
    pass


def run_reference(pairs, s_cells, g_cells, result, cfg, args):
    """Reference evolutions of ``pairs`` (one after the other) until ``args.ref_seconds`` pass
    (at least ``args.ref_pairs`` pairs are started)."""
    evaluate, count = ref.evaluate, [0]
    t0 = time.perf_counter()

    def counted(*a, **k):
        if time.perf_counter() - t0 > args.ref_seconds:
            raise _OutOfTime
        count[0] += 1
        return evaluate(*a, **k)

    ref.evaluate = counted
    runs = []
    try:
        for n, i in enumerate(pairs):
            if n >= args.ref_pairs and time.perf_counter() - t0 > args.ref_seconds:
                break
            _, gens, solved = ref.evolve_pair(
                s_cells[i].tolist(),
                g_cells[i].tolist(),
                result.optimal_return[i].item(),
                seed=args.seed + i,
                population=cfg.population_size,
                generations=cfg.generations,
                episodes=cfg.episodes,
                horizon=cfg.episode_length,
            )
            runs.append((gens, solved))
    except _OutOfTime:
        runs.append("time budget reached")
    finally:
        ref.evaluate = evaluate
    # The budget check runs before an evaluation starts, so the wall covers whole evaluations.
    return count[0], runs, time.perf_counter() - t0


def summary(result, grid, starts, targets):
    s_cells, g_cells = grid.to_cell(starts), grid.to_cell(targets)
    manhattan = (g_cells - s_cells).abs().sum(-1)
    ok = result.reached & (manhattan > 0)
    ratio = (result.path_length[ok].float() / manhattan[ok].float()).mean().item() if ok.any() else float("nan")
    sizes = result.trees.num_nodes.float()
    return (
        f"generations run {result.generations_run}, solved (max return) {(result.stopped_at >= 0).sum().item()}/"
        f"{len(starts)}, reached {result.reached.float().mean().item() * 100:.0f}%, path/manhattan {ratio:.3f}, "
        f"manhattan mean {manhattan.float().mean():.1f}, tree nodes mean {sizes.mean():.1f} median "
        f"{sizes.median():.0f} max {sizes.max():.0f}"
    )


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--tasks", nargs="+", default=["FetchPush", "FetchPickAndPlace"])
    parser.add_argument("--pairs", type=int, default=50)
    parser.add_argument("--ref-pairs", type=int, default=2)
    parser.add_argument("--ref-seconds", type=float, default=60.0, help="time budget of the reference")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--synthetic", action="store_true")
    parser.add_argument(
        "--grid",
        choices=["bounds", "authors"],
        default="authors",
        help="the authors' ceil(10x) grid or GoalGrid.from_bounds over the padded pair box",
    )
    parser.add_argument(
        "--reward",
        choices=["inverse_distance", "negative_distance"],
        default="inverse_distance",
        help="grid reward: Eq. 5 (inverse_distance, the reference's) or -distance (the EvolutionConfig default)",
    )
    parser.add_argument(
        "--evolution",
        choices=["authors", "default"],
        default="authors",
        help="EvolutionConfig.authors() (all-random population, the paper's) or EvolutionConfig()",
    )
    parser.add_argument("--backends", nargs="+", choices=["numba", "torch"], default=["numba", "torch"])
    parser.add_argument("--numba-threads", type=int, default=1)
    parser.add_argument(
        "--measure-compile",
        action="store_true",
        help="also time a cold numba compile in a subprocess with an empty cache",
    )
    parser.add_argument("--figures", default=os.path.join(os.path.dirname(__file__), "figures"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"python {platform.python_version()} torch {torch.__version__} cpu {os.cpu_count()} cores; {load()}")
    if "numba" in args.backends:
        import numba

        numba.set_num_threads(args.numba_threads)
        if args.measure_compile:
            print(f"numba {numba.__version__}: cold compile {measure_compile():.1f} s ({load()})")
        leaf_q_kernel._kernels()
        torch.set_num_threads(1)  # numba's OpenMP layer shares libgomp with torch: pin torch again
        print(
            f"numba {numba.__version__}, {numba.get_num_threads()} thread(s): kernel load in this process "
            f"{leaf_q_kernel.kernel_compile_seconds():.2f} s (from the cache if it is warm)"
        )
    set_reference_reward(args.reward)
    for task in args.tasks:
        starts, targets = pairs_for(task, args.pairs, args.seed, args.synthetic)
        grid = (
            grid_for_pairs(starts, targets, cells=20)
            if args.grid == "bounds"
            else GoalGrid.authors_preset(starts.shape[-1])
        )
        walls, results = {}, {}
        for backend in args.backends:
            make_config = EvolutionConfig.authors if args.evolution == "authors" else EvolutionConfig
            config = make_config(reward=args.reward, backend=backend)
            before = load()
            t0 = time.perf_counter()
            results[backend] = warm_up(starts, targets, grid, config=config, seed=args.seed)
            walls[backend] = time.perf_counter() - t0
            cfg = results[backend].config
            print(
                f"\n== {task} grid={args.grid} ({grid!r}) reward={args.reward} backend={backend}: K={len(starts)} "
                f"dim={grid.dim} generations<={cfg.generations} pop={cfg.population_size} episodes={cfg.episodes} "
                f"horizon={cfg.episode_length}"
            )
            print(f"wall {walls[backend]:.1f} s ({walls[backend] / len(starts):.3f} s/tree); {before} -> {load()}")
            print(summary(results[backend], grid, starts, targets))
        if len(walls) == 2:
            print(f"torch / numba wall ratio {walls['torch'] / walls['numba']:.1f}x")
        first = args.backends[0]
        result, cfg = results[first], results[first].config
        s_cells, g_cells = grid.to_cell(starts), grid.to_cell(targets)
        # Reference on pairs that are not solved by the initial population (those cost it
        # nothing), same process, for at most --ref-seconds; the peer figure is the time per
        # evaluated individual, which is the per-tree ratio at equal work.
        evaluations = {
            b: cfg.population_size
            * int(
                torch.where(results[b].stopped_at >= 0, results[b].stopped_at, results[b].generations_run).add(1).sum()
            )
            for b in args.backends
        }
        order = [i for i in range(len(starts)) if result.stopped_at[i] != 0] + [
            i for i in range(len(starts)) if result.stopped_at[i] == 0
        ]
        before = load()
        ref_evals, ref_runs, ref_wall = run_reference(order, s_cells, g_cells, result, cfg, args)
        per_eval_ref = ref_wall / max(ref_evals, 1)
        print(
            f"reference: {ref_evals} individual evaluations in {ref_wall:.1f} s ({per_eval_ref * 1e3:.1f} ms each) "
            f"on pairs {order[: len(ref_runs)]} (generations, solved: {ref_runs}); {before} -> {load()}"
        )
        for backend in args.backends:
            per_eval = walls[backend] / evaluations[backend]
            print(
                f"{backend}: {evaluations[backend]} individual evaluations, {per_eval * 1e3:.2f} ms each; speed-up "
                f"per evaluation (= per tree at equal work) vs reference {per_eval_ref / per_eval:.0f}x; "
                f"reference-equivalent s/tree {per_eval_ref * evaluations[backend] / len(starts):.1f} vs "
                f"{walls[backend] / len(starts):.3f}"
            )
        os.makedirs(args.figures, exist_ok=True)
        manhattan = (g_cells - s_cells).abs().sum(-1)
        k = int(torch.argmax((result.reached & (manhattan >= 4)).float() * manhattan.float()))
        tag = f"{task.lower()}_{args.grid}" + ("" if args.reward == "inverse_distance" else "_negdist")
        result.trees.plot(
            os.path.join(args.figures, f"warmup_tree_{tag}.png"),
            track=k,
            title=f"{task} pair {k}: {s_cells[k].tolist()} -> {g_cells[k].tolist()}",
        )
        print(
            f"tree of pair {k} (start {s_cells[k].tolist()}, target {g_cells[k].tolist()}, "
            f"path {result.path_length[k].item()}, manhattan {manhattan[k].item()}):"
        )
        print(result.trees.to_text(k))
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.2))
        ax.plot(result.history[k].numpy(), label=f"pair {k}")
        ax.plot(result.history.mean(0).numpy(), "--", label=f"mean of {len(starts)} pairs")
        ax.set_xlabel("generation")
        ax.set_ylabel("best fitness (mean return)")
        reward_name = "Eq. 5" if args.reward == "inverse_distance" else "-distance"
        ax.set_title(f"{task} warm-up ({reward_name} reward)")
        ax.legend()
        fig.tight_layout()
        fig.savefig(os.path.join(args.figures, f"warmup_convergence_{tag}.png"), dpi=120)
        plt.close(fig)


if __name__ == "__main__":
    main()
