"""benchmarks/analyse_replay.py reads a finished run's buffer back into per-cycle episode facts."""
from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from tests.recipes.test_train import _metrics, _run


def _analyse_module():
    path = Path(__file__).resolve().parents[2] / "benchmarks" / "analyse_replay.py"
    spec = importlib.util.spec_from_file_location("analyse_replay", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_episode_table_matches_the_run(tmp_path):
    _, out = _run(tmp_path, "task=Point2D", "goal_distribution=interval", "cycles=2", "episodes_per_cycle=3")
    rows = _analyse_module().episode_table(out, warmup_steps=100, episodes_per_cycle=3)
    assert [(r["cycle"], r["episodes"]) for r in rows] == [(0, 2), (1, 3), (2, 3)]
    # the buffer's last-step successes are the run's own training success per cycle
    trained = [float(r["train_success_rate"]) for r in _metrics(out)]
    assert [r["goal_reached"] for r in rows[1:]] == pytest.approx(trained)
    for r in rows:
        assert 0.0 <= r["moved_5cm"] <= r["moved_1cm"] <= 1.0


def test_episode_table_needs_a_saved_buffer(tmp_path):
    with pytest.raises(FileNotFoundError, match="replay_buffer"):
        _analyse_module().episode_table(tmp_path)
