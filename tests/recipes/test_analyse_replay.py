"""recipes/analyse_replay.py reads a finished run's buffer back into per-cycle episode facts."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from tests.recipes.tiny_config import read_rows, run_tiny


def _analyse_module():
    path = Path(__file__).resolve().parents[2] / "recipes" / "analyse_replay.py"
    spec = importlib.util.spec_from_file_location("analyse_replay", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_episode_table_matches_the_run(tmp_path):
    _, out = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", "cycles=2", "episodes_per_cycle=3")
    rows = _analyse_module().episode_table(out, warmup_steps=100, episodes_per_cycle=3)
    assert [(r["cycle"], r["episodes"]) for r in rows] == [(0, 2), (1, 3), (2, 3)]
    # the buffer's last-step successes are the run's own training success per cycle
    trained = [float(r["train_success_rate"]) for r in read_rows(out)]
    assert [r["goal_reached"] for r in rows[1:]] == pytest.approx(trained)
    for r in rows:
        assert 0.0 <= r["moved_5cm"] <= r["moved_1cm"] <= 1.0
    # the run's own config gives the same blocks when the sizes are not passed
    assert _analyse_module().episode_table(out) == rows


def test_episode_table_needs_a_saved_buffer(tmp_path):
    with pytest.raises(FileNotFoundError, match="replay_buffer"):
        _analyse_module().episode_table(tmp_path)


@pytest.mark.slow
def test_towards_goal_is_the_displacement_along_the_goal_direction(tmp_path):
    _, out = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", "cycles=1", "episodes_per_cycle=3")
    module = _analyse_module()
    rows = module.episode_table(out)
    # the point mass is the "object": its displacement projected on the goal direction can not exceed how far it moved
    from tensordict import TensorDict

    dump = sorted(out.glob("replay_buffer-*"))[-1]
    td = TensorDict.load_memmap(dump / "storage")[100:250]  # after 2 warm-up episodes, cycle 1's three
    start = td["achieved_goal"].reshape(3, 50, -1)[:, 0]
    end = td["next", "achieved_goal"].reshape(3, 50, -1)[:, -1]
    goal = td["desired_goal"].reshape(3, 50, -1)[:, 0]
    unit = (goal - start) / (goal - start).norm(dim=-1, keepdim=True)
    expected = 100 * ((end - start) * unit).sum(-1).mean()
    assert rows[-1]["towards_goal_cm"] == pytest.approx(float(expected), rel=1e-5)


@pytest.mark.slow
def test_lifted_counts_episodes_whose_third_coordinate_rose(tmp_path):
    _, out = run_tiny(tmp_path, "task=Point3D", "goal_distribution=interval", "cycles=1", "episodes_per_cycle=3")
    rows = _analyse_module().episode_table(out)
    from tensordict import TensorDict

    dump = sorted(out.glob("replay_buffer-*"))[-1]
    td = TensorDict.load_memmap(dump / "storage")[100:250]  # cycle 1's three episodes
    start_z = td["achieved_goal"].reshape(3, 50, -1)[:, 0, 2]
    highest_z = td["next", "achieved_goal"].reshape(3, 50, -1)[:, :, 2].amax(dim=1)
    assert rows[-1]["lifted_5cm"] == pytest.approx(float(((highest_z - start_z) > 0.05).float().mean()))


@pytest.mark.slow
def test_lifted_is_left_out_for_planar_goals(tmp_path):
    _, out = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", "cycles=1", "episodes_per_cycle=3")
    assert all("lifted_5cm" not in row for row in _analyse_module().episode_table(out))
