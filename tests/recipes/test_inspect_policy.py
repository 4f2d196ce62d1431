"""recipes/inspect_policy.py: what a trained policy does, with object statistics only where the
task's achieved goal is an object."""

from __future__ import annotations

import dataclasses

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from recipes.config import parse_config
from recipes.inspect_policy import goal_distance, inspect_policy, main
from recipes.train import make_networks
from tests.recipes.tiny_config import run_tiny
from torchrl_herdt.checkpoint import load_checkpoint, save_checkpoint
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.objectives import LossQValue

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


def _first_states(task, goal_distribution, *, episodes, seed):
    """The first states of the episodes :func:`inspect_policy` plays with ``episodes`` and ``seed``,
    and the same states with the goal "stay where you start"."""
    env = get_task(task).make(goal_distribution, num_envs=episodes)
    env.set_seed(seed)
    first = env.reset()
    env.close()
    return first, first.clone().set("desired_goal", first["achieved_goal"])


def test_a_ddpg_run_is_inspected_with_the_critic_of_its_checkpoint(tmp_path):
    run = _run_folder(tmp_path, "Point2D", "interval")
    ckpt = load_checkpoint(run / "checkpoint.pt")
    cfg = parse_config(["task=Point2D", "goal_distribution=interval", "hidden_size=16"])
    env = get_task("Point2D").make("interval", num_envs=2)
    actor, critic, _ = make_networks(cfg, env)
    env.close()
    actor.load_state_dict(ckpt["actor"])
    critic.load_state_dict(ckpt["critic"])
    stats = inspect_policy(run, episodes=4, seed=2)
    assert stats["loss"] == "ddpg" and stats["q_heads"] == 1
    first, stay = _first_states("Point2D", "interval", episodes=4, seed=2)
    with torch.no_grad():
        for name, td in (("q_env_goal", first), ("q_stay", stay)):
            assert stats[name] == pytest.approx(critic(actor(td))["state_action_value"].mean().item(), abs=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["td3", "sac"])
def test_a_twin_critic_run_is_inspected_with_the_weights_its_loss_trained(tmp_path, capsys, loss):
    result, run = run_tiny(tmp_path, "task=Point2D", "goal_distribution=interval", f"loss={loss}")
    stats = inspect_policy(run, episodes=3, seed=7)
    assert stats["loss"] == loss and stats["q_heads"] == 2
    first, stay = _first_states("Point2D", "interval", episodes=3, seed=7)
    # the Q is the one the training's loss gives (HERDT's feedback): the min over its trained heads
    trained_q = LossQValue(result["loss"])
    assert stats["q_env_goal"] == pytest.approx(trained_q(first).mean().item(), abs=1e-6)
    assert stats["q_stay"] == pytest.approx(trained_q(stay).mean().item(), abs=1e-6)
    # not the Q heads make_networks built: the loss trained copies of them, and they kept their initial weights
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        acted = result["actor"](first.clone())
        untrained = torch.stack([head(acted.clone())["state_action_value"] for head in result["critic"]]).amin(0)
    assert abs(stats["q_env_goal"] - untrained.mean().item()) > 1e-4
    # the episodes are the trained actor's deterministic ones (SAC's: no sampled action)
    env = get_task("Point2D").make("interval", num_envs=3)
    env.set_seed(7)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        played = env.rollout(get_task("Point2D").episode_length, result["actor"], break_when_any_done=False)
    env.close()
    assert stats["goal_distance_end"] == pytest.approx(goal_distance(played)[:, -1].mean().item(), abs=1e-6)
    # the output names what was inspected
    main([str(run), "--episodes", "3", "--seed", "7"])
    out = capsys.readouterr().out
    assert "critic Q at the first state (min over the loss's 2 trained Q heads): env goal" in out
    assert ("policy: SAC's deterministic action" in out) == (loss == "sac")
