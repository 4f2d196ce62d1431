"""recipes/inspect_policy.py: what a trained policy does, with object statistics only where the
task's achieved goal is an object."""

from __future__ import annotations

import dataclasses

import pytest

from recipes.config import parse_config
from recipes.inspect_policy import inspect_policy, main
from recipes.train import make_networks
from torchrl_herdt.checkpoint import save_checkpoint
from torchrl_herdt.envs.tasks import get_task

OBJECT_STATISTICS = {
    "object_moved",
    "gripper_object_start",
    "gripper_object_min",
    "gripper_object_end",
    "random_gripper_object_min",
    "random_gripper_object_end",
}


def _run_folder(tmp_path, task, goal_distribution="standard"):
    """A run folder whose checkpoint holds freshly initialised networks of ``task`` (what a
    run's checkpoint.pt holds, without training them)."""
    cfg = parse_config([f"task={task}", f"goal_distribution={goal_distribution}", "hidden_size=16"])
    env = get_task(task).make(goal_distribution, num_envs=2)
    actor, critic, _ = make_networks(cfg, env)
    env.close()
    run = tmp_path / task
    run.mkdir()
    save_checkpoint(
        run / "checkpoint.pt",
        {"config": dataclasses.asdict(cfg), "cycle": 3, "actor": actor.state_dict(), "critic": critic.state_dict()},
    )
    return run


def test_a_task_without_an_object_gets_no_object_statistics(tmp_path, capsys):
    run = _run_folder(tmp_path, "Point2D", "interval")
    main([str(run), "--episodes", "3", "--seed", "5"])
    header, *lines = capsys.readouterr().out.splitlines()
    assert header == f"run {run} (cycle 3), 3 episodes, seed 5"
    body = "\n".join(lines)
    assert (
        "distance from the achieved goal to the goal: start" in body
        and "success: " in body
        and "goal = where it starts" in body
    )
    assert "object" not in body and "gripper" not in body


def test_the_statistics_compare_the_policy_with_a_random_one_on_the_same_episodes(tmp_path):
    run = _run_folder(tmp_path, "Point2D", "interval")
    stats = inspect_policy(run, episodes=4, seed=1)
    assert not OBJECT_STATISTICS & set(stats)
    # the closest approach is no farther than the start, for both policies on the same start
    assert stats["goal_distance_min"] <= stats["goal_distance_start"]
    assert stats["random_goal_distance_min"] <= stats["goal_distance_start"]
    assert 0.0 <= stats["success"] <= 1.0
    assert inspect_policy(run, episodes=4, seed=1) == stats  # the seed fixes the episodes


@pytest.mark.fetch
@pytest.mark.parametrize("task, has_object", [("FetchReach", False), ("FetchPush", True)])
def test_fetch_tasks_get_object_statistics_where_they_move_one(tmp_path, capsys, task, has_object):
    pytest.importorskip("gymnasium_robotics")
    run = _run_folder(tmp_path, task)
    main([str(run), "--episodes", "2"])
    out = capsys.readouterr().out.split("\n", 1)[1]  # past the header (the folder's name)
    assert ("gripper-object distance (m)" in out) == has_object
    assert ("object moved >= 1 cm" in out) == has_object
    assert ("goal = the object's own position" if has_object else "goal = where it starts") in out
    assert f"distance from {'the object' if has_object else 'the achieved goal'} to the goal: start" in out
    assert set(inspect_policy(run, episodes=2)) >= (OBJECT_STATISTICS if has_object else set())
