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
            info.threshold,
            info.max_episode_steps,
            info.grid_dims,
            info.curriculum_step,
        )
        assert task.grid == "authors"
        # the interval setting everywhere; the obstacle scene where the authors have one
        with_obstacle = ("standard", "interval", "obstacle")
        assert task.goal_distributions == (
            with_obstacle if name in ("FetchPush", "FetchPickAndPlace") else with_obstacle[:2]
        )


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
        return (
            {"observation": self.pos, "achieved_goal": self.pos, "desired_goal": np.full(3, 0.2)},
            0.0,
            False,
            False,
            {},
        )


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
    # through the registry, the error a recipe reports in one line: the task cannot be used
    with pytest.raises(UnknownTaskError, match="'CartPole-v1' cannot be used as it is: .*not a goal env"):
        get_task("CartPole-v1")


def test_maze_entries():
    pytest.importorskip("gymnasium_robotics")
    task = get_task("PointMaze_UMaze-v3")
    assert (task.threshold, task.success_key, task.episode_length) == (0.45, "success", 300)
    assert get_task("PointMaze_Open-v3").threshold == 0.45  # the maze family's facts


class _RewardingGoalEnv(_PlainGoalEnv):
    """A goal env that pays -1 / 0 within ``reach`` of its goal (``compute_reward``, as
    gymnasium-robotics' envs do) and, where ``stated``, says so as ``distance_threshold``."""

    def __init__(self, reach=0.05, stated=False):
        super().__init__()
        self.reach = reach
        if stated:
            self.distance_threshold = reach

    def compute_reward(self, achieved_goal, desired_goal, info):
        return -(np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1) > self.reach).astype(
            np.float32
        )


def _register(env_id, **kwargs):
    gym.register(env_id, entry_point=_RewardingGoalEnv, max_episode_steps=7, kwargs=kwargs)
    return env_id


def test_the_threshold_an_env_states_is_its_tasks():
    task = gym_goal_task(_register("torchrl_herdt_test/StatedGoal-v0", reach=0.01, stated=True))
    assert task.threshold == 0.01 and task.curriculum_step == pytest.approx(0.002)
    # what the env's rewards follow is what the task's success computes from the goals
    env = task.make()
    td = env.rollout(7, lambda td: td.set("action", torch.full((3,), 2.0 / 3)))  # on the goal at step 3
    assert td["next", "is_success"].tolist() == [0, 0, 1, 0, 0, 0, 0]
    # another threshold would train and test against another task
    with pytest.raises(ValueError, match=r"distance_threshold=0\.01.*threshold=0\.05"):
        gym_goal_task("torchrl_herdt_test/StatedGoal-v0", threshold=0.05)
    assert gym_goal_task("torchrl_herdt_test/StatedGoal-v0", threshold=0.01).threshold == 0.01


def test_an_assumed_threshold_the_envs_reward_contradicts_stops_with_the_setting_to_pass():
    env_id = _register("torchrl_herdt_test/TightGoal-v0", reach=0.01)
    with pytest.raises(ValueError, match=r"states no success threshold.*0\.05 would be assumed") as err:
        get_task(env_id)
    message = str(err.value)
    assert "success ends at a goal distance of about 0.01" in message
    assert f"register_task(gym_goal_task('{env_id}', threshold=...))" in message
    assert env_id not in GOAL_TASKS  # nothing half-registered
    # the setting it names: with the env's own threshold the task builds
    assert register_task(gym_goal_task(env_id, threshold=0.01)).threshold == 0.01
    # a reward that agrees with the assumed threshold passes the check
    assert get_task(_register("torchrl_herdt_test/FiveCmGoal-v0", reach=0.05)).threshold == 0.05


def test_a_hand_env_trains_against_its_own_1_cm_threshold():
    pytest.importorskip("gymnasium_robotics")
    task = get_task("HandReach-v3")  # not registered: read off the env
    assert task.threshold == pytest.approx(0.01) and task.success_key == "is_success" and not task.has_object


def test_tasks_say_whether_their_goal_is_an_object():
    assert [get_task(name).has_object for name in ("FetchReach", "FetchPush", "FetchSlide", "FetchPickAndPlace")] == [
        False,
        True,
        True,
        True,
    ]
    assert not get_task("Point2D").has_object and not get_task("PointMaze_UMaze-v3").has_object
    assert not gym_goal_task(_register("torchrl_herdt_test/NoObjectGoal-v0"), threshold=0.1).has_object


def test_an_unregistered_fetch_id_reads_whether_its_goal_is_an_object():
    pytest.importorskip("gymnasium_robotics")
    push, reach = gym_goal_task("FetchPushDense-v4"), gym_goal_task("FetchReachDense-v4")
    assert (push.has_object, reach.has_object) == (True, False)
    assert push.threshold == reach.threshold == 0.05  # their distance_threshold
