"""Wall time to a test success, two codes on one machine, interleaved in time.

A run alone at one hour and the other at the next compare the machine's hours as much as the
code (this machine's speed moves by 10-20% within minutes: ``benchmarks/studies/performance.md``).
This script runs the same training command under a baseline checkout and under this one in
chunks of ``--chunk`` cycles, taking turns (each chunk resumes the run from its checkpoint with
a larger ``cycles=``; which code goes first alternates from chunk to chunk), so that both see
the same hours. Each run stops at its first test >= ``--level`` or at the command's ``cycles=``;
its ``wall_s`` there (``recipes/train.py``'s clock, which a resume carries on) is its time.
Nothing else should run on the machine meanwhile.

The baseline is a checkout of another commit beside this one, e.g.
``git worktree add ../baseline a22551e``::

    python benchmarks/bench_wall_pair.py --baseline-tree ../baseline --seeds 0 1 2 \\
        --candidate parallel_update=true --out benchmarks/runs/wall-pair -- \\
        preset=FetchPush goal_distribution=standard cycles=60 test_rollouts=100 test_every=5 \\
        collection=async evaluation=async threads=1

Prints a markdown row per seed (first cycle at the level, env steps, wall time of each; the ratio
candidate / baseline) and the median ratio over the seeds where both reached it. The run folders
are ``OUT/<baseline|candidate>/seed<S>``; a rerun of the script resumes them.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
from pathlib import Path

from recipes.run_folder import read_metrics

HERE = Path(__file__).resolve().parents[1]


def first_at(rows: list[dict], level: float) -> dict | None:
    """The first of a run's metrics rows whose test success is >= ``level`` (a NaN, an untested
    cycle, is not)."""
    return next((row for row in rows if row["success_rate"] >= level), None)


def run_chunk(tree: Path, overrides: list[str], out_dir: Path, cycles: int, log: Path) -> None:
    """Trains (or resumes) the run in ``out_dir`` to ``cycles`` with the code of ``tree``."""
    # -m from the tree: its own recipes and torchrl_herdt come first on the import path
    args = [
        sys.executable,
        "-m",
        "recipes.train",
        *overrides,
        f"out_dir={out_dir}",
        f"cycles={cycles}",
        "progress=false",
    ]
    if (out_dir / "checkpoint.pt").is_file():
        args.append("resume=true")
    with log.open("a") as out:
        done = subprocess.run(args, cwd=tree, stdout=out, stderr=out)
    if done.returncode != 0:
        raise SystemExit(f"{tree}: {' '.join(args[1:])} failed (exit {done.returncode}); see {log}")


def bad_input(message: str) -> None:
    print(f"bench_wall_pair.py: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline-tree", type=Path, required=True, help="a checkout of the baseline commit")
    parser.add_argument("--candidate", nargs="*", default=[], help="overrides only the candidate's runs add")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--chunk", type=int, default=10, help="cycles per turn")
    parser.add_argument("--level", type=float, default=0.9)
    parser.add_argument("--out", type=Path, default=Path("benchmarks/runs/wall-pair"))
    parser.add_argument("overrides", nargs="+", help="the training command's key=value overrides, cycles= included")
    args = parser.parse_args(argv)
    if not (args.baseline_tree / "recipes" / "train.py").is_file():
        bad_input(f"--baseline-tree {args.baseline_tree} holds no recipes/train.py")
    given = [o for o in args.overrides if o.startswith("cycles=")]
    if not given:
        bad_input("the overrides must name cycles= (the budget each run stops at)")
    budget = int(given[-1].split("=", 1)[1])
    base = [o for o in args.overrides if not o.startswith(("cycles=", "seed=", "out_dir="))]
    arms = {
        "baseline": (args.baseline_tree.resolve(), base),
        "candidate": (HERE, [*base, *args.candidate]),
    }
    out = args.out.resolve()
    results = []
    for seed in args.seeds:
        folders = {arm: out / arm / f"seed{seed}" for arm in arms}
        for folder in folders.values():
            folder.mkdir(parents=True, exist_ok=True)
        turn = 0
        while True:
            runs = {arm: read_metrics(folder) for arm, folder in folders.items()}
            open_arms = [arm for arm in arms if first_at(runs[arm], args.level) is None and len(runs[arm]) < budget]
            if not open_arms:
                break
            target = min(budget, (min(len(runs[arm]) for arm in open_arms) // args.chunk + 1) * args.chunk)
            for arm in open_arms if turn % 2 == 0 else reversed(open_arms):
                if len(runs[arm]) < target:
                    tree, overrides = arms[arm]
                    run_chunk(tree, [*overrides, f"seed={seed}"], folders[arm], target, out / f"{arm}-seed{seed}.log")
            turn += 1
        results.append((seed, runs))

    print(
        "| seed | baseline: cycle, env steps, wall (min) | candidate: cycle, env steps, wall (min) "
        "| candidate / baseline, wall to the level | candidate / baseline, wall at cycle c (c) |"
    )
    print("|---|---|---|---|---|")
    ratios = []
    for seed, runs in results:
        hits = {arm: first_at(rows, args.level) for arm, rows in runs.items()}
        cells = [
            f"{int(hit['cycle'])}, {int(hit['env_steps'])}, {hit['wall_s'] / 60:.2f}"
            if hit
            else f"not in {budget} cycles"
            for hit in hits.values()
        ]
        ratio = "-"
        if all(hits.values()):
            ratios.append(hits["candidate"]["wall_s"] / hits["baseline"]["wall_s"])
            ratio = f"{ratios[-1]:.2f}"
        elif any(hits.values()):  # censored: the other run's wall at its last cycle bounds the ratio
            hit_arm = "candidate" if hits["candidate"] else "baseline"
            other = "baseline" if hit_arm == "candidate" else "candidate"
            bound = hits[hit_arm]["wall_s"] / runs[other][-1]["wall_s"]
            ratio = f"< {bound:.2f}" if hit_arm == "candidate" else f"> {1 / bound:.2f}"
        # the same cycle of both runs (the sooner hit, else the shorter run): the code's speed apart
        # from how many cycles each seed's run happened to need
        common = min([int(hit["cycle"]) for hit in hits.values() if hit] or [len(rows) for rows in runs.values()])
        at = {arm: rows[common - 1]["wall_s"] for arm, rows in runs.items()}
        print(f"| {seed} | {cells[0]} | {cells[1]} | {ratio} | {at['candidate'] / at['baseline']:.2f} ({common}) |")
    if ratios:
        print(
            f"median ratio over {len(ratios)} seed(s): {statistics.median(ratios):.2f} [{min(ratios):.2f}, {max(ratios):.2f}]"
        )


if __name__ == "__main__":
    main()
