"""The multi-seed runner: plans a grid, runs it resumably, aggregates figures and a table."""
from __future__ import annotations

import csv
import json

import pytest

from recipes import sweep
from tests.recipes.test_train import TINY


def _cycles(out_dir):
    with open(out_dir / "metrics.csv") as f:
        return [int(r["cycle"]) for r in csv.DictReader(f)]


def test_sweep_runs_resumes_and_aggregates(tmp_path, capsys):
    root = tmp_path / "sweep"
    common = ["--root", str(root), "--tasks", "Point2D", "--seeds", "0", "--jobs", "2", "--"]
    tiny = [a for a in TINY if not a.startswith("cycles=")] + ["goal_distribution=interval"]
    sweep.main([*common, *tiny, "cycles=1"])
    runs = json.loads((root / "sweep.json").read_text())["runs"]
    assert sorted(r["label"] for r in runs) == ["her", "herdt"]
    for label in ("her", "herdt"):
        assert _cycles(root / f"Point2D-{label}-seed0") == [1]
    # the same command with a larger budget continues each run from its checkpoint
    sweep.main([*common, *tiny, "cycles=2"])
    for label in ("her", "herdt"):
        out = root / f"Point2D-{label}-seed0"
        assert _cycles(out) == [1, 2]
        assert "resume=true" in (out / "stdout.log").read_text()
    capsys.readouterr()
    sweep.main(["--root", str(root), "--aggregate"])
    table = capsys.readouterr().out
    assert (root / "success.png").stat().st_size > 0
    rows = [line for line in table.splitlines() if line.startswith("| Point2D")]
    assert [row.split(" | ")[1] for row in rows] == ["her", "herdt"]
    assert all(row.split(" | ")[3] == "2" for row in rows)  # cycles run
    assert (root / "table.md").read_text() == table.rstrip("\n") + "\n"


def test_sweep_rejects_a_bad_override_before_running(tmp_path):
    with pytest.raises(ValueError):
        sweep.main(["--root", str(tmp_path / "s"), "--tasks", "Point2D", "--seeds", "0", "--", "cycels=3"])
    assert not (tmp_path / "s" / "sweep.json").exists()


def test_cycles_to_level_is_a_censored_median():
    reached = [{"cycle": c, "env_steps": 100 * c, "success_rate": s} for c, s in [(1, 0.2), (2, 0.6), (3, 0.95)]]
    never = [{"cycle": c, "env_steps": 100 * c, "success_rate": 0.0} for c in (1, 2, 3)]
    assert sweep.first_cycle_at(reached, 0.5) == (2, 200)
    assert sweep.first_cycle_at(never, 0.5) is None
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, reached, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "3"  # two of three seeds got there
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, never, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "not reached in 3"
