"""A HERDT run with the goal-conditioned tree against the same run with the per-pair trees.

The recipe (``recipes/train.py``) is run twice under one protocol and seed, with
``herdt.tree=per_pair`` (one tree per track, the paper's) and ``herdt.tree=goal_conditioned``
(one tree for every track); nothing else differs. Per cycle it reports whether the two runs'
``metrics.csv`` rows agree (timings aside), how many of the curriculum goals they issued
(``curriculum-<cycle>.pt``) are the same, and both test successes. Where the two kinds of tree
walk the same cells (``bench_tree_kinds_walks.py``), the curriculum hands out the same goals and
the runs are the same to the last bit; the first cycle whose goals differ is where the tree kind
starts to matter.

Usage::

    python benchmarks/bench_tree_kinds_run.py --cycles 6 preset=FetchSlide-workers seed=0 test_every=3
    python benchmarks/bench_tree_kinds_run.py --cycles 6 preset=FetchPush-workers goal_distribution=standard \\
        herdt.q_scale=10 seed=0 test_every=3

Any further ``key=value`` is a recipe override shared by both runs.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import torch

from recipes.config import parse_config
from recipes.run_folder import read_metrics
from recipes.train import train

KINDS = ("per_pair", "goal_conditioned")
#: metrics.csv columns that time the run: they differ between any two runs
TIMINGS = {"train_time_s", "cycle_time_s", "wall_s"}


def run(kind: str, overrides: list[str], cycles: int, root: Path) -> Path:
    out = root / kind
    train(
        parse_config(
            [
                *overrides,
                "algo=herdt",
                f"herdt.tree={kind}",
                f"cycles={cycles}",
                "progress=false",
                "checkpoint_buffer=false",
                f"out_dir={out}",
            ]
        )
    )
    return out


def same(x: float, y: float) -> bool:
    """Two metrics.csv cells agree (NaN, an untested cycle's success, equals NaN)."""
    return x == y or (math.isnan(x) and math.isnan(y))


def compare(dirs: dict[str, Path]) -> str:
    rows = {kind: read_metrics(d) for kind, d in dirs.items()}
    lines = [
        "| cycle | metrics row identical | curriculum goals identical | test success, per_pair / goal_conditioned |",
        "|---|---|---|---|",
    ]
    for a, b in zip(*rows.values()):
        differing = [key for key in a if key not in TIMINGS and not same(a[key], b[key])]
        goals = [torch.load(dirs[kind] / f"curriculum-{int(a['cycle']):05d}.pt")["goal"] for kind in KINDS]
        equal_goals = int((goals[0] == goals[1]).all(-1).sum())
        verdict = "yes" if not differing else "no: " + ", ".join(differing)
        lines.append(
            f"| {int(a['cycle'])} | {verdict} | {equal_goals} of {goals[0].shape[0]} | "
            f"{a['success_rate']} / {b['success_rate']} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=6)
    parser.add_argument("overrides", nargs="*", help="recipe key=value overrides both runs share")
    args = parser.parse_args()
    if any(o.split("=", 1)[0] in ("algo", "herdt.tree", "out_dir", "cycles") for o in args.overrides):
        raise ValueError(
            "algo, herdt.tree, cycles and out_dir are set by this benchmark; leave them out of the overrides."
        )
    with tempfile.TemporaryDirectory() as root:
        dirs = {kind: run(kind, args.overrides, args.cycles, Path(root)) for kind in KINDS}
        print("overrides: " + " ".join(args.overrides))
        print(compare(dirs))


if __name__ == "__main__":
    main()
