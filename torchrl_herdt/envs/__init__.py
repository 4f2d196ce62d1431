"""Goal environments: the task registry, the Fetch tasks, a pure-torch point mass, and the warm-up grid world.

Importing this package does not import gymnasium-robotics or MuJoCo: ``make_fetch_env``
loads them when a Fetch env is made.
"""
from torchrl_herdt.envs.fetch import FETCH_TASKS, GOAL_DISTRIBUTIONS, FetchTaskInfo, fetch_task_info, make_fetch_env
from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.grid_world import ACTION_DIRECTIONS, GRID_REWARDS, GridWorld, grid_reward, grid_world_step
from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.envs.tasks import GOAL_TASKS, GoalTask, UnknownTaskError, get_task, gym_goal_task, register_task

__all__ = [
    "ACTION_DIRECTIONS",
    "FETCH_TASKS",
    "GOAL_DISTRIBUTIONS",
    "GOAL_TASKS",
    "GRID_REWARDS",
    "FetchTaskInfo",
    "GoalTask",
    "GridWorld",
    "GymGoalEnv",
    "PointGoalEnv",
    "UnknownTaskError",
    "fetch_task_info",
    "get_task",
    "grid_reward",
    "grid_world_step",
    "gym_goal_task",
    "make_fetch_env",
    "register_task",
]
