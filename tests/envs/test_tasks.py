"""The task registry: one entry per task, every per-task fact in it."""
import numpy as np
import pytest
import torch

from torchrl_herdt.envs.fetch import FETCH_TASKS
from torchrl_herdt.envs.tasks import GOAL_TASKS, GoalTask, UnknownTaskError, get_task, gym_goal_task, register_task


def test_fetch_entries_read_the_fetch_facts():
    for name, info in FETCH_TASKS.items():
        task = get_task(name)
        assert get_task(info.env_id) is task
        assert (task.threshold, task.episode_length, task.grid_dims, task.curriculum_step) == (
            info.threshold, info.max_episode_steps, info.grid_dims, info.curriculum_step
        )
        assert task.grid == "authors" and task.goal_distributions == ("standard", "interval")


def test_point_entries_make_batched_envs_without_mujoco():
    task = get_task("Point3D")
    env = task.make("interval", num_envs=3)
    assert env.batch_size == (3,) and env.observation_spec["desired_goal"].shape[-1] == 3 == task.goal_dim
    with pytest.raises(ValueError, match="num_envs"):
        task.make(num_envs=0)


def test_unknown_names_and_duplicates_are_refused():
    with pytest.raises(UnknownTaskError, match="unknown task 'FetchJump'"):
        get_task("FetchJump")
    with pytest.raises(ValueError, match="already registered"):
        register_task(GOAL_TASKS["Point2D"])
    with pytest.raises(ValueError, match="grid_dims"):
        GoalTask("bad", lambda *a: None, goal_dim=2, grid_dims=3, curriculum_step=0.1)
    with pytest.raises(ValueError, match="goal distributions"):
        get_task("Point2D").make("hgg")


gym = pytest.importorskip("gymnasium")


class _PlainGoalEnv(gym.Env):
    """A goal env whose info says nothing about success."""

    def __init__(self):
        box = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), dtype=np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos = np.zeros(3)
        return {"observation": self.pos, "achieved_goal": self.pos, "desired_goal": np.full(3, 0.2)}, {}

    def step(self, action):
        self.pos = self.pos + 0.1 * np.asarray(action)
        return {"observation": self.pos, "achieved_goal": self.pos, "desired_goal": np.full(3, 0.2)}, 0.0, False, False, {}


def test_any_gymnasium_goal_env_becomes_a_task():
    gym.register("torchrl_herdt_test/PlainGoal-v0", entry_point=_PlainGoalEnv, max_episode_steps=7)
    task = gym_goal_task("torchrl_herdt_test/PlainGoal-v0", threshold=0.1)
    assert (task.goal_dim, task.grid_dims, task.episode_length, task.success_key, task.grid) == (3, 3, 7, None, "fit")
    assert task.curriculum_step == pytest.approx(0.02)
    env = task.make(num_envs=2)
    td = env.rollout(7, lambda td: td.set("action", torch.ones(*td.batch_size, 3)))
    # success computed from the goals (the info has none): on the goal after 2 steps only
    assert td["next", "is_success"][0].tolist() == [0, 1, 0, 0, 0, 0, 0]
    assert td["next", "truncated"][:, -1].all()
    # get_task registers an unregistered gymnasium id on first use, with the defaults
    assert get_task("torchrl_herdt_test/PlainGoal-v0").threshold == 0.05
    with pytest.raises(TypeError, match="not a goal env"):
        gym_goal_task("CartPole-v1")


def test_maze_entries():
    pytest.importorskip("gymnasium_robotics")
    task = get_task("PointMaze_UMaze-v3")
    assert (task.threshold, task.success_key, task.episode_length) == (0.45, "success", 300)
    assert get_task("PointMaze_Open-v3").threshold == 0.45  # the maze family's facts
