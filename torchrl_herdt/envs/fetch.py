"""TorchRL factory and metadata for the gymnasium-robotics Fetch goal tasks.

Importing this module does not import gymnasium-robotics or MuJoCo: they are imported inside
:func:`make_fetch_env` only.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import torch
from torchrl.envs import EnvBase

from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.robotics import robotics_gym

__all__ = [
    "FETCH_TASKS",
    "GOAL_DISTRIBUTIONS",
    "FetchTaskInfo",
    "fetch_task_info",
    "make_fetch_env",
]

#: Names accepted by ``make_fetch_env(goal_distribution=...)`` (``"obstacle"`` only by the
#: tasks of :data:`~torchrl_herdt.envs.obstacle.FETCH_OBSTACLES`: Push and PickAndPlace).
GOAL_DISTRIBUTIONS: tuple[str, ...] = ("standard", "interval", "obstacle")


@dataclass(frozen=True)
class FetchTaskInfo:
    """What the HERDT components need to know about one Fetch task.

    Args:
        env_id (str): the gymnasium id (``"FetchPush-v4"``).
        goal_dim (int): dimension of the achieved and desired goals (3).
        grid_dims (int): how many goal coordinates the curriculum grid covers: 2 for Push
            and Slide (the xy plane of the table), 3 for Reach and PickAndPlace.
        curriculum_step (float): the curriculum's goal increment (0.01; 0.015 for Slide).
        threshold (float): the success distance of the sparse reward (0.05).
        max_episode_steps (int): episode length before truncation (50).

    Examples:
        >>> FETCH_TASKS["FetchSlide"].curriculum_step
        0.015
    """

    env_id: str
    goal_dim: int
    grid_dims: int
    curriculum_step: float
    threshold: float = 0.05
    max_episode_steps: int = 50


#: The four Fetch tasks by name: each one's gymnasium id and the facts HERDT needs (goal size,
#: the goal coordinates the curriculum moves in, its step).
FETCH_TASKS: dict[str, FetchTaskInfo] = {
    "FetchReach": FetchTaskInfo("FetchReach-v4", goal_dim=3, grid_dims=3, curriculum_step=0.01),
    "FetchPush": FetchTaskInfo("FetchPush-v4", goal_dim=3, grid_dims=2, curriculum_step=0.01),
    "FetchSlide": FetchTaskInfo("FetchSlide-v4", goal_dim=3, grid_dims=2, curriculum_step=0.015),
    "FetchPickAndPlace": FetchTaskInfo("FetchPickAndPlace-v4", goal_dim=3, grid_dims=3, curriculum_step=0.01),
}


def fetch_task_info(task: str) -> FetchTaskInfo:
    """Looks up a task by name (``"FetchPush"``) or gymnasium id (``"FetchPush-v4"``).

    Args:
        task (str): the task name or id.

    Raises:
        ValueError: if the task is not one of the four Fetch tasks.

    Examples:
        >>> fetch_task_info("FetchPush-v4").grid_dims
        2
    """
    if isinstance(task, str):
        if task in FETCH_TASKS:
            return FETCH_TASKS[task]
        for info in FETCH_TASKS.values():
            if task == info.env_id:
                return info
    valid = sorted(FETCH_TASKS) + sorted(info.env_id for info in FETCH_TASKS.values())
    raise ValueError(f"Unknown Fetch task {task!r}; valid names are {valid}.")


def make_fetch_env(
    task: str,
    *,
    goal_distribution: str = "standard",
    seed: int | None = None,
    num_envs: int = 1,
    device: torch.device | str = "cpu",
) -> EnvBase:
    """Builds a TorchRL env for a gymnasium-robotics Fetch task with float32 goal keys.

    The env is a :class:`~torchrl_herdt.envs.GymGoalEnv` around the MuJoCo ``-v4`` task
    (50-step episodes that end in ``truncated``, never ``terminated``): ``"observation"``,
    ``"achieved_goal"`` and ``"desired_goal"`` as float32, the info entry ``"is_success"``
    read into the tensordict (float32, shape ``()``), the sparse reward
    ``("next", "reward")`` with shape ``[1]``. It gives exactly the episodes of
    :class:`~torchrl.envs.GymEnv` with an info reader and
    :class:`~torchrl.envs.DoubleToFloat` (tested), at less cost per step.

    Goal distributions:

    - ``"standard"``: gymnasium-robotics' own sampling of object and goal.
    - ``"interval"``: the HGG protocol the paper evaluates on (the object starts on one side
      of the gripper and the goal lies on the far side); see
      :mod:`torchrl_herdt.envs.interval_goals` for the formulas. Its gymnasium id is
      ``"torchrl_herdt/Fetch<Task>Interval-v4"``.
    - ``"obstacle"`` (Push and PickAndPlace): the interval setting with a fixed box on the
      table between the object's start and its goals (see
      :mod:`torchrl_herdt.envs.obstacle`); gymnasium id
      ``"torchrl_herdt/Fetch<Task>Obstacle-v4"``.

    Args:
        task (str): ``"FetchReach"``, ``"FetchPush"``, ``"FetchSlide"`` or
            ``"FetchPickAndPlace"``, or the corresponding ``"-v4"`` id.

    Keyword Args:
        goal_distribution (str, optional): one of :data:`GOAL_DISTRIBUTIONS`. Defaults to
            ``"standard"``.
        seed (int, optional): if given, the env is seeded with ``env.set_seed(seed)``
            (which seeds the simulator's ``np_random`` through ``reset(seed=...)``; with
            ``num_envs > 1`` copy ``i`` gets ``seed + i``).
        num_envs (int, optional): with more than one, a batched env of shape ``[num_envs]``
            stepping that many simulators in this process (gymnasium's ``SyncVectorEnv``,
            auto-reset off: TorchRL resets finished copies). One TorchRL step then serves
            every copy, which is what batched evaluation wants. Defaults to ``1``.
        device (torch.device or str, optional): device of the output tensors (the
            simulation runs on the CPU). Defaults to ``"cpu"``.

    Returns:
        a :class:`~torchrl_herdt.envs.GymGoalEnv`, of batch ``[num_envs]`` around a gymnasium
        ``SyncVectorEnv`` when ``num_envs > 1``.

    Raises:
        ValueError: for an unknown task or goal distribution (``"obstacle"`` for a task
            without one), or ``num_envs < 1``.
        ImportError: if gymnasium-robotics or MuJoCo is missing.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = make_fetch_env("FetchPush", goal_distribution="interval", seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(50)
        >>> td["next", "truncated"][-1].item(), td["is_success"].dtype
        (True, torch.float32)
    """
    info = fetch_task_info(task)
    if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive int, got {num_envs!r}.")
    if goal_distribution not in GOAL_DISTRIBUTIONS:
        raise ValueError(
            f"Unknown goal_distribution {goal_distribution!r}; valid names are {list(GOAL_DISTRIBUTIONS)}."
        )
    if goal_distribution == "obstacle":
        from torchrl_herdt.envs.obstacle import FETCH_OBSTACLES

        if info.env_id.removesuffix("-v4") not in FETCH_OBSTACLES:
            raise ValueError(
                f"{task} has no obstacle setting (goal_distribution='obstacle'); the tasks with one are "
                f"{sorted(FETCH_OBSTACLES)}."
            )
    try:
        gym = robotics_gym()
    except ImportError as err:
        raise ImportError(f"make_fetch_env: {err}") from err
    if goal_distribution == "interval":
        from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs

        register_interval_envs()
        env_id = interval_env_id(info.env_id)
    elif goal_distribution == "obstacle":
        from torchrl_herdt.envs.obstacle import obstacle_env_id, register_obstacle_envs

        register_obstacle_envs()
        env_id = obstacle_env_id(info.env_id)
    else:
        env_id = info.env_id
    if num_envs == 1:
        env = GymGoalEnv(gym.make(env_id), device=device)
    else:
        # GymEnv(num_envs=...) would start a subprocess per copy; on a laptop CPU the
        # simulators are cheap enough that one process stepping them in turn is faster.
        # GymGoalEnv reads the vector env's stacked arrays with one cast per key: the
        # episodes of GymWrapper + info reader + DoubleToFloat (tested), without their
        # per-step work (benchmarks/bench_collection_floor.py)
        vector = gym.vector.SyncVectorEnv(
            [functools.partial(gym.make, env_id)] * num_envs,
            autoreset_mode=gym.vector.AutoresetMode.DISABLED,
        )
        env = GymGoalEnv(vector, device=device)
    if seed is not None:
        env.set_seed(seed)
    return env
