"""Goal environments: the Fetch tasks, a pure-torch point mass, and the warm-up grid world.

Importing this package does not import gymnasium-robotics or MuJoCo: ``make_fetch_env``
loads them when a Fetch env is made.
"""
from torchrl_herdt.envs.fetch import FETCH_TASKS, GOAL_DISTRIBUTIONS, FetchTaskInfo, fetch_task_info, make_fetch_env
from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.grid_world import ACTION_DIRECTIONS, GRID_REWARDS, GridWorld, grid_reward, grid_world_step
from torchrl_herdt.envs.point import PointGoalEnv

__all__ = [
    "ACTION_DIRECTIONS",
    "FETCH_TASKS",
    "GOAL_DISTRIBUTIONS",
    "GRID_REWARDS",
    "FetchTaskInfo",
    "GridWorld",
    "GymGoalEnv",
    "PointGoalEnv",
    "fetch_task_info",
    "grid_reward",
    "grid_world_step",
    "make_fetch_env",
]
