"""A HERDT run's curriculum goals: read from the run folder, published as one file, tabulated."""

from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from recipes import sweep
from recipes.curriculum_history import (
    FILE,
    HGG_FILE,
    CurriculumHistory,
    HGGGoalHistory,
    read_curriculum,
    read_hgg_goals,
)
from tests.recipes.tiny_config import run_tiny


def _history(**columns):
    base = dict(
        cycle=np.array([1, 1, 2, 2, 3, 3]),
        track=np.array([0, 1, 0, 1, 0, 1]),
        goal=np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.0], [1.0, 0.5], [1.0, 0.0], [1.0, 1.0]]),
        q=np.array([-1.0, -3.0, -2.0, -4.0, np.nan, -6.0]),
        factor=np.array([0.9, 0.7, 0.8, 0.6, 1.0, 0.4]),
        handover=np.array([False, False, False, False, True, False]),
        starts=np.zeros((2, 2)),
        targets=np.array([[1.0, 0.0], [1.0, 1.0]]),
    )
    base["point"] = base["goal"]  # anchor=track: a goal is its track's point
    return CurriculumHistory(**{**base, **columns})


def test_the_table_reads_the_pace_of_the_tracks_per_block_of_cycles():
    rows = [r.split(" | ") for r in _history().summary_table(rows=2).splitlines()[2:]]
    # blocks of 2 cycles: 1-2, then 3
    assert [r[0] for r in rows] == ["| 1-2", "| 3"]
    first, last = rows
    assert first[1:4] == ["4", "1.00", "0 of 2"]
    # Q and the factor over the curriculum episodes; distance to the track's own target in cm
    assert first[4:6] == ["-2.50", "0.75"] and first[6] == "75.0 |"
    # cycle 3: track 0 is handed over (its episode is not a curriculum goal), track 1 reached its target
    assert last[1:4] == ["2", "0.50", "1 of 2"] and last[4:6] == ["-6.00", "0.40"] and last[6] == "0.0 |"


def test_the_distance_to_target_is_the_track_points_not_the_goals():
    # anchor=episode: goals sit at the episode's start plus the track's progress; the pace column
    # must measure the track's own point, not that offset
    goal = _history().goal
    shifted = _history(goal=goal + np.array([0.3, -0.2]), point=goal)
    assert shifted.summary_table() == _history().summary_table()


def test_a_run_that_predates_the_logged_points_reads_them_as_its_goals_or_unknown(tmp_path):
    import torch

    rows = {
        "episode": torch.tensor([0, 1]),
        "track": torch.tensor([0, 1]),
        "goal": torch.tensor([[0.5, 0.0], [0.0, 0.5]]),
        "q": torch.tensor([-1.0, -2.0]),
        "factor": torch.ones(2),
        "handover": torch.zeros(2, dtype=torch.bool),
    }
    torch.save(rows, tmp_path / "curriculum-00001.pt")
    torch.save({"starts": torch.zeros(2, 2), "targets": torch.ones(2, 2)}, tmp_path / "warmup.pt")
    (tmp_path / "config.yaml").write_text("herdt:\n  anchor: track\n")
    np.testing.assert_array_equal(read_curriculum(tmp_path).point, rows["goal"].numpy())
    (tmp_path / "config.yaml").write_text("herdt:\n  anchor: episode\n")
    history = read_curriculum(tmp_path)
    assert np.isnan(history.point).all()
    assert history.summary_table().splitlines()[2].endswith("| - |")
    # the published form reads the same way
    history.save(tmp_path / FILE)
    with np.load(tmp_path / FILE) as saved:
        np.savez(tmp_path / FILE, **{k: saved[k] for k in saved.files if k != "point"})
    assert np.isnan(read_curriculum(tmp_path).point).all()


def test_until_keeps_the_first_cycles_and_the_tracks():
    cut = _history().until(2)
    assert cut.cycles == 2 and len(cut.track) == 4 and cut.targets.shape == (2, 2)


def _columns(history):
    return {f.name: getattr(history, f.name) for f in fields(history)}


def _hgg_history():
    return HGGGoalHistory(
        cycle=np.array([1, 1, 2, 3, 3]),
        goal=np.arange(10.0).reshape(5, 2),
        desired=np.arange(10.0, 20.0).reshape(5, 2),
        initial=np.arange(20.0, 30.0).reshape(5, 2),
        from_pool=np.array([False, True, True, False, True]),
    )


@pytest.mark.parametrize(
    "history, run_columns, published, read",
    [
        (_history(), ("starts", "targets"), FILE, read_curriculum),
        (_hgg_history(), (), HGG_FILE, read_hgg_goals),
    ],
    ids=["herdt", "hgg"],
)
def test_until_cuts_the_episodes_by_cycle_and_save_reads_back_the_same(tmp_path, history, run_columns, published, read):
    # what sweep.publish does: cut at the last cycle metrics.csv has, save, read the folder back
    cut = history.until(2)
    assert type(cut) is type(history) and cut.cycles == 2
    keep = history.cycle <= 2
    for name, column in _columns(history).items():
        expected = column if name in run_columns else column[keep]
        np.testing.assert_array_equal(getattr(cut, name), expected, err_msg=name)
    assert len(history.until(history.cycles).cycle) == len(history.cycle)  # the last cycle keeps every episode
    cut.save(tmp_path / published)
    with np.load(tmp_path / published) as saved:  # the columns in the dataclass's order, nothing else
        assert saved.files == list(_columns(history))
    back = read(tmp_path)
    assert type(back) is type(history)
    for name, column in _columns(cut).items():
        assert getattr(back, name).dtype == column.dtype, name
        np.testing.assert_array_equal(getattr(back, name), column, err_msg=name)
    assert read(tmp_path).until(0).cycles == 0


def test_a_run_without_curriculum_goals_has_no_table():
    with pytest.raises(ValueError, match="no curriculum goals"):
        _history().until(0).summary_table()


def test_the_hgg_table_reads_the_pools_share_and_how_far_its_goals_go_per_block_of_cycles():
    # on a line from the start (0, 0) to the env's goal (1, 0): a pool goal at x is 100 x cm from
    # the start and 100 (1 - x) cm short of the goal
    x = np.array([0.5, 0.9, 0.8, 0.2, 0.5, 0.7])
    history = HGGGoalHistory(
        cycle=np.array([1, 1, 1, 2, 2, 3]),
        goal=np.stack([x, np.zeros(6)], axis=-1),
        desired=np.tile([1.0, 0.0], (6, 1)),
        initial=np.array([[0.0, 0.0]] * 5 + [[0.5, 0.0]]),
        from_pool=np.array([False, True, True, True, False, False]),
    )
    header, rule, *rows = history.summary_table(rows=2).splitlines()
    assert header.count("|") == rule.count("|") == 7
    # blocks of 2 cycles: 1-2, then 3; the distances are medians over the pool's goals (20, not
    # the mean 36.7), the way from start to goal over every episode of the block
    assert rows == ["| 1-2 | 5 | 0.60 | 20.0 | 80.0 | 100.0 |", "| 3 | 1 | 0.00 | - | - | 50.0 |"]
    with pytest.raises(ValueError, match="no HGG goals"):
        history.until(0).summary_table()


@pytest.mark.slow
def test_a_herdt_run_publishes_its_curriculum_and_it_reads_back_the_same(tmp_path):
    _, run = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", "algo=herdt", "cycles=3")
    from_run = read_curriculum(run)
    assert from_run.cycles == 3 and from_run.goal.shape[1] == 2 and len(from_run.starts) == 4
    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    (published,) = sweep.publish([run], tmp_path / "learning")
    assert sorted(p.name for p in published.iterdir()) == ["config.yaml", FILE, "metrics.csv"]
    from_file = read_curriculum(published)
    for name in ("cycle", "track", "goal", "point", "q", "factor", "handover", "starts", "targets"):
        np.testing.assert_array_equal(getattr(from_file, name), getattr(from_run, name), err_msg=name)
    assert from_file.summary_table() == from_run.summary_table()
    # a run under way: the goals of a cycle whose metrics row is not written yet stay out
    rows = (run / "metrics.csv").read_text().splitlines()
    (run / "metrics.csv").write_text("\n".join(rows[:-1]) + "\n")
    (published,) = sweep.publish([run], tmp_path / "learning")
    assert read_curriculum(published).cycles == 2
    # a HER run has none; curriculum files without the warm-up's tracks are named
    assert read_curriculum(tmp_path) is None
    (run / "warmup.pt").unlink()
    (run / FILE).unlink(missing_ok=True)
    with pytest.raises(FileNotFoundError, match="no warmup.pt"):
        read_curriculum(run)


def test_a_stale_row_an_older_resume_logged_is_not_read(tmp_path):
    # a resume before 2026-12-18 logged one goal of the curriculum before its restore (episode 0)
    import torch

    def rows(episodes):
        n = len(episodes)
        return {
            "episode": torch.tensor(episodes),
            "track": torch.arange(n),
            "goal": torch.zeros(n, 2),
            "q": torch.zeros(n),
            "factor": torch.ones(n),
            "handover": torch.zeros(n, dtype=torch.bool),
        }

    torch.save(rows([0, 1]), tmp_path / "curriculum-00001.pt")
    torch.save(rows([0, 2, 3]), tmp_path / "curriculum-00002.pt")
    torch.save({"starts": torch.zeros(3, 2), "targets": torch.ones(3, 2)}, tmp_path / "warmup.pt")
    history = read_curriculum(tmp_path)
    assert history.cycle.tolist() == [1, 1, 2, 2] and history.track.tolist() == [0, 1, 1, 2]


@pytest.mark.parametrize("heights, panels", [((0.42, 0.42), ["x (m)"]), ((0.42, 0.87), ["x (m)", "y (m)"])])
def test_the_fig3_plot_adds_the_height_where_the_goals_leave_the_table(tmp_path, monkeypatch, heights, panels):
    from recipes import plots

    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    flat = _history()
    lift = lambda a, z: np.concatenate([a, np.full((len(a), 1), z)], axis=1)  # noqa: E731
    start_z, target_z = heights
    history = _history(
        goal=lift(flat.goal, start_z),
        point=lift(flat.point, start_z),
        starts=lift(flat.starts, start_z),
        targets=lift(flat.targets, target_z),
    )
    plots.plot_curriculum(history, tmp_path / "curriculum.png")
    drawn = [ax for ax in figures[0].axes if ax.get_label() != "<colorbar>"]
    assert [ax.get_xlabel() for ax in drawn] == panels
    assert (tmp_path / "curriculum.png").stat().st_size > 0


def test_a_run_resumed_across_the_logged_points_keeps_the_points_it_has(tmp_path):
    import torch

    def rows(episodes, point=None):
        n = len(episodes)
        out = {
            "episode": torch.tensor(episodes),
            "track": torch.arange(n),
            "goal": torch.full((n, 2), 0.5),
            "q": torch.zeros(n),
            "factor": torch.ones(n),
            "handover": torch.zeros(n, dtype=torch.bool),
        }
        return out if point is None else {**out, "point": torch.full((n, 2), point)}

    torch.save(rows([0, 1]), tmp_path / "curriculum-00001.pt")  # recorded before the points were logged
    torch.save(rows([2, 3], point=0.25), tmp_path / "curriculum-00002.pt")
    torch.save({"starts": torch.zeros(2, 2), "targets": torch.ones(2, 2)}, tmp_path / "warmup.pt")
    (tmp_path / "config.yaml").write_text("herdt:\n  anchor: episode\n")
    point = read_curriculum(tmp_path).point
    assert np.isnan(point[:2]).all() and (point[2:] == 0.25).all()


def test_an_hgg_run_publishes_its_goals_as_one_file_and_they_read_back_the_same(tmp_path):
    import torch
    from tensordict import TensorDict

    from recipes.config import parse_config
    from recipes.curriculum_history import HGG_FILE, read_hgg_goals, save_hgg_goals
    from recipes.run_folder import write_config, write_metrics

    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    run = tmp_path / "runs" / "hgg"
    run.mkdir(parents=True)
    write_config(run, parse_config(["task=Point2D", "goal_distribution=interval", "algo=hgg", f"out_dir={run}"]))
    write_metrics(run, [{"cycle": c, "env_steps": 100 * c, "success_rate": 0.0} for c in (1, 2)])
    gen = torch.Generator().manual_seed(0)
    for cycle in (1, 2, 3):  # cycle 3's goals are planned, its metrics row not written yet
        plan = TensorDict(
            goal=torch.rand(4, 2, generator=gen),
            desired_goal=torch.rand(4, 2, generator=gen),
            initial_achieved_goal=torch.rand(4, 2, generator=gen),
            trajectory=torch.tensor([-1, 0, 3, -1]) if cycle > 1 else torch.full((4,), -1),
            batch_size=[4],
        )
        save_hgg_goals(run, cycle, plan)
    (published,) = sweep.publish([run], tmp_path / "learning")
    assert sorted(p.name for p in published.iterdir()) == ["config.yaml", HGG_FILE, "metrics.csv"]
    from_run, from_file = read_hgg_goals(run).until(2), read_hgg_goals(published)
    assert from_file.cycles == 2 and from_file.cycle.tolist() == [1] * 4 + [2] * 4
    for name in ("cycle", "goal", "desired", "initial", "from_pool"):
        np.testing.assert_array_equal(getattr(from_file, name), getattr(from_run, name), err_msg=name)
    assert from_file.from_pool.tolist() == [False] * 4 + [False, True, True, False]
