"""benchmarks/queue/: the planned learning runs, in benchmarks/run_queue.sh's format.

A line that no longer parses (a renamed setting, a retest of a folder no run writes) would cost
a background runner its turn and be found hours later; these checks find it at once.
"""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from recipes.config import parse_config, validate_config

ROOT = Path(__file__).resolve().parents[2]
PLANS = sorted((ROOT / "benchmarks" / "queue").glob("*.txt"))


def _jobs(plan: Path) -> list[tuple[int, str, list[str]]]:
    jobs = []
    for line in plan.read_text().splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            limit, log, *args = shlex.split(line)
            jobs.append((int(limit), log, args))
    return jobs


def test_there_are_plans():
    assert PLANS, "benchmarks/queue/ holds no plan"


@pytest.mark.parametrize("plan", PLANS, ids=lambda p: p.name)
def test_every_training_line_is_a_valid_run_and_every_script_line_names_its_run(plan):
    run_folders = []
    for limit, log, args in _jobs(plan):
        assert limit > 0, log
        if args[0].endswith(".py"):
            assert (ROOT / args[0]).is_file(), f"{log}: no script {args[0]}"
            if args[0] == "recipes/retest.py":
                assert args[1] in run_folders, f"{log} retests {args[1]}, which no earlier line of {plan.name} writes"
            continue
        # the queue adds these two to every training line
        cfg = parse_config([*args, "progress=false", "resume=auto"])
        validate_config(cfg)
        assert cfg.out_dir.startswith("benchmarks/runs/"), f"{log}: its run folder is not under benchmarks/runs/"
        run_folders.append(cfg.out_dir)


def test_log_names_and_run_folders_are_unique_across_the_plans():
    logs, folders = [], []
    for plan in PLANS:
        for _, log, args in _jobs(plan):
            logs.append(log)
            folders += [a.split("=", 1)[1] for a in args if a.startswith("out_dir=")]
            folders += [args[i + 1] for i, a in enumerate(args) if a == "--out"]
    assert len(logs) == len(set(logs))
    assert len(folders) == len(set(folders))
