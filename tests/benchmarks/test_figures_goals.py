"""benchmarks/figures.py's Fig. 3 entry (``CurriculumFigure``): a published HERDT or HGG run's goals,
drawn over the obstacle boxes of its scene, and the table of their pace."""

from __future__ import annotations

import dataclasses
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from recipes import plots, sweep
from recipes.curriculum_history import FILE, HGG_FILE, CurriculumHistory, HGGGoalHistory, read_hgg_goals
from tests.recipes.tiny_config import read_rows, run_tiny
from torchrl_herdt.envs import get_task

FIGURES_FILE = Path(__file__).resolve().parents[2] / "benchmarks" / "figures.py"


@pytest.fixture(scope="module")
def figures():
    spec = importlib.util.spec_from_file_location("benchmark_figures", FIGURES_FILE)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _table_rows(table: str) -> list[list[str]]:
    """The cells of a markdown table's body rows."""
    return [[cell.strip() for cell in line.strip("|").split("|")] for line in table.splitlines()[2:]]


@pytest.mark.slow
def test_a_published_hgg_run_draws_its_goals_and_the_table_of_their_pace(tmp_path, figures):
    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    # no warm-up episodes: the pool starts empty
    _, run = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", "algo=hgg", "warmup_steps=0")
    (published,) = sweep.publish([run], tmp_path / "learning" / "point-hgg")
    entry = figures.CurriculumFigure(f"point-hgg/{published.name}", "Point2D interval, HGG, seed 0")
    assert entry.roots == ("point-hgg",)

    table = entry.draw("hgg_point", learning=tmp_path / "learning", out=tmp_path / "figures")
    assert (tmp_path / "figures" / "hgg_point.png").stat().st_size > 0
    assert (tmp_path / "figures" / "hgg_point.md").read_text() == table
    metrics = read_rows(run)
    rows = _table_rows(table)
    # a block per cycle (2 cycles of 2 episodes); the share from the pool is the run's own column:
    # the first cycle plays the env's goals and has no pool goal to measure
    assert [r[:3] for r in rows] == [[m["cycle"], "2", f"{float(m['hgg_from_pool']):.2f}"] for m in metrics]
    assert [r[2] for r in rows] == ["0.00", "1.00"]
    assert rows[0][3:5] == ["-", "-"]
    # cycle 2 takes both goals from the pool: the median of two distances is the metrics' mean
    assert float(rows[1][3]) == pytest.approx(100 * float(metrics[1]["hgg_to_desired"]), abs=0.06)
    goals = read_hgg_goals(published)
    second = goals.cycle == 2
    from_start = 100 * np.linalg.norm(goals.goal[second] - goals.initial[second], axis=-1)
    assert float(rows[1][4]) == pytest.approx(np.median(from_start), abs=0.05)
    # the way from start to the env's goal is measured over every episode, pool or not
    for row, cycle in zip(rows, (1, 2)):
        here = goals.cycle == cycle
        start_to_desired = 100 * np.linalg.norm(goals.desired[here] - goals.initial[here], axis=-1)
        assert float(row[5]) == pytest.approx(np.median(start_to_desired), abs=0.05)


def _hgg_goals(dim: int) -> HGGGoalHistory:
    rng = np.random.default_rng(0)
    return HGGGoalHistory(
        cycle=np.array([1, 1, 2, 2]),
        goal=rng.uniform(1.1, 1.4, (4, dim)),
        desired=rng.uniform(1.1, 1.4, (4, dim)),
        initial=rng.uniform(1.1, 1.4, (4, dim)),
        from_pool=np.array([False, False, True, True]),
    )


def _curriculum(dim: int) -> CurriculumHistory:
    rng = np.random.default_rng(0)
    goal = rng.uniform(1.1, 1.4, (4, dim))
    return CurriculumHistory(
        cycle=np.array([1, 1, 2, 2]),
        track=np.array([0, 1, 0, 1]),
        goal=goal,
        point=goal,
        q=np.full(4, -1.0),
        factor=np.ones(4),
        handover=np.zeros(4, dtype=bool),
        starts=rng.uniform(1.1, 1.4, (2, dim)),
        targets=rng.uniform(1.1, 1.4, (2, dim)),
    )


def _published(root: Path, *, algo: str, goal_distribution: str):
    """A published FetchPush run folder by hand, its config and its goals' one file: ``(folder, goals)``."""
    run = root / "push" / f"FetchPush-{goal_distribution}-{algo}-seed0"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text(f"task: FetchPush\ngoal_distribution: {goal_distribution}\nalgo: {algo}\n")
    record, name = (_hgg_goals(3), HGG_FILE) if algo == "hgg" else (_curriculum(3), FILE)
    record.save(run / name)
    return run, record


@pytest.mark.parametrize(
    "algo, drawn, other", [("hgg", "plot_hgg_goals", "plot_curriculum"), ("herdt", "plot_curriculum", "plot_hgg_goals")]
)
@pytest.mark.parametrize("goal_distribution", ["obstacle", "interval"])
def test_the_goals_are_drawn_over_the_obstacle_boxes_of_the_runs_scene(
    tmp_path, monkeypatch, figures, algo, drawn, other, goal_distribution
):
    run, published = _published(tmp_path / "learning", algo=algo, goal_distribution=goal_distribution)
    calls = []
    real = getattr(plots, drawn)

    def spy(history, path, **kwargs):
        calls.append((type(history), kwargs))
        real(history, path, **kwargs)

    monkeypatch.setattr(plots, drawn, spy)
    monkeypatch.setattr(plots, other, lambda *a, **k: pytest.fail(f"a {algo} run is not drawn by {other}"))
    entry = figures.CurriculumFigure(f"push/{run.name}", "FetchPush, seed 0")
    table = entry.draw("goals", learning=tmp_path / "learning", out=tmp_path / "figures")

    assert (tmp_path / "figures" / "goals.png").stat().st_size > 0
    ((kind, kwargs),) = calls
    assert kind is type(published)
    assert kwargs["title"] == "FetchPush, seed 0"
    boxes = get_task("FetchPush").obstacles_of(goal_distribution)
    assert kwargs["obstacles"] == boxes and (len(boxes) == 1) == (goal_distribution == "obstacle")
    assert table == published.summary_table()


def test_a_folder_without_goals_is_refused_with_the_command_that_publishes_them(tmp_path, figures):
    run = tmp_path / "learning" / "push" / "FetchPush-interval-her-seed0"
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("task: FetchPush\ngoal_distribution: interval\nalgo: her\n")
    entry = figures.CurriculumFigure(f"push/{run.name}", "HER has no goals of its own")
    with pytest.raises(FileNotFoundError, match="neither a curriculum nor HGG goals.*--publish"):
        entry.draw("her", learning=tmp_path / "learning", out=tmp_path / "figures")
    assert not (tmp_path / "figures").exists()


def test_a_goal_comparison_draws_each_runs_goals_over_the_obstacle_and_tabulates_their_shortfall(
    tmp_path, monkeypatch, figures
):
    learning = tmp_path / "learning"
    hgg_run, hgg = _published(learning, algo="hgg", goal_distribution="obstacle")
    herdt_run, herdt = _published(learning, algo="herdt", goal_distribution="obstacle")
    calls = []
    real = plots.plot_goal_comparison

    def spy(histories, path, **kwargs):
        calls.append((dict(histories), kwargs))
        real(histories, path, **kwargs)

    monkeypatch.setattr(plots, "plot_goal_comparison", spy)
    entry = figures.GoalComparisonFigure(
        (f"push/{hgg_run.name}", f"push/{herdt_run.name}"), ("HGG", "HERDT"), "obstacle Push, seed 0"
    )
    assert entry.roots == ("push",)
    table = entry.draw("goals_compared", learning=learning, out=tmp_path / "figures")

    assert (tmp_path / "figures" / "goals_compared.png").stat().st_size > 0
    assert (tmp_path / "figures" / "goals_compared.md").read_text() == table
    ((histories, kwargs),) = calls
    assert list(histories) == ["HGG", "HERDT"]
    assert kwargs["obstacles"] == get_task("FetchPush").obstacles_of("obstacle")
    rows = _table_rows(table)
    assert [r[0] for r in rows] == ["1", "2"]
    # HGG: its first cycle's episodes played the env's goals (shortfall 0), its second the pool's;
    # HERDT: every episode on its curriculum, the distance from its goal to its track's target
    for row, cycle in zip(rows, (1, 2)):
        pooled = hgg.from_pool[hgg.cycle == cycle]
        to_desired = np.linalg.norm(hgg.goal - hgg.desired, axis=-1)[hgg.cycle == cycle]
        expected_hgg = 100 * np.median(np.where(pooled, to_desired, 0.0))
        here = herdt.cycle == cycle
        expected_herdt = 100 * np.median(np.linalg.norm(herdt.goal[here] - herdt.targets[herdt.track[here]], axis=-1))
        assert row[1:] == [f"{pooled.mean():.2f}", f"{expected_hgg:.1f}", "1.00", f"{expected_herdt:.1f}"]


def test_a_handed_over_track_falls_short_of_nothing():
    curriculum = _curriculum(3)
    handed = dataclasses.replace(curriculum, handover=np.array([False, True, False, True]))
    shortfall = handed.shortfall()
    assert shortfall[1] == shortfall[3] == 0.0 and (shortfall[[0, 2]] > 0).all()
    assert handed.on_own_goals.tolist() == [True, False, True, False]


def test_a_goal_comparison_refuses_runs_of_different_scenes_and_labels_that_do_not_match(tmp_path, figures):
    learning = tmp_path / "learning"
    hgg_run, _ = _published(learning, algo="hgg", goal_distribution="obstacle")
    herdt_run, _ = _published(learning, algo="herdt", goal_distribution="interval")
    entry = figures.GoalComparisonFigure((f"push/{hgg_run.name}", f"push/{herdt_run.name}"), ("HGG", "HERDT"), "mixed")
    with pytest.raises(ValueError, match="share one task and goal distribution"):
        entry.draw("mixed", learning=learning, out=tmp_path / "figures")
    assert not (tmp_path / "figures").exists()
    with pytest.raises(ValueError, match="one label per run"):
        figures.GoalComparisonFigure((f"push/{hgg_run.name}",), ("HGG", "HERDT"), "two labels")
