"""Goal environments: the task registry, the Fetch tasks, and a pure-torch point mass.

Importing this package does not import gymnasium-robotics or MuJoCo: ``make_fetch_env``
loads them when a Fetch env is made.
"""

from torchrl_herdt.envs.fetch import FETCH_TASKS, GOAL_DISTRIBUTIONS, FetchTaskInfo, fetch_task_info, make_fetch_env
from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.envs.tasks import GOAL_TASKS, GoalTask, UnknownTaskError, get_task, gym_goal_task, register_task

__all__ = [
    "FETCH_TASKS",
    "GOAL_DISTRIBUTIONS",
    "GOAL_TASKS",
    "FetchTaskInfo",
    "GoalTask",
    "GymGoalEnv",
    "PointGoalEnv",
    "UnknownTaskError",
    "fetch_task_info",
    "get_task",
    "gym_goal_task",
    "make_fetch_env",
    "register_task",
]
