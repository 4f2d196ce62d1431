"""What the command line knows of the task registry's own tasks before torch is imported.

The registry (``torchrl_herdt.envs.tasks``) imports torch, so the settings' composition
(:mod:`recipes.config`: a task's recommended settings) and the command line's checks
(:mod:`recipes.command_line`: a registered task, the goal distributions it offers) read this
copy of the facts they need; ``tests/recipes/test_cli_errors.py`` checks it against the registry.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional


@dataclass(frozen=True)
class TaskFacts:
    """One registered task, as :class:`torchrl_herdt.envs.GoalTask` states it.

    Args:
        gym_id (str, optional): its gymnasium id (``None``: a pure-torch env).
        goal_distributions (tuple of str): the goal distributions it offers.
        height_dim (int, optional): the goal coordinate gravity acts along (``None``: none).
    """

    gym_id: Optional[str]
    goal_distributions: tuple[str, ...]
    height_dim: Optional[int] = None


BUILTIN_TASKS: dict[str, TaskFacts] = {
    **{name: TaskFacts(f"{name}-v4", ("standard", "interval"), 2) for name in ("FetchReach", "FetchSlide")},
    # the tasks with an obstacle scene (torchrl_herdt/envs/obstacle.py)
    **{
        name: TaskFacts(f"{name}-v4", ("standard", "interval", "obstacle"), 2)
        for name in ("FetchPush", "FetchPickAndPlace")
    },
    "Point2D": TaskFacts(None, ("standard", "interval")),
    "Point3D": TaskFacts(None, ("standard", "interval")),
    "PointMaze_UMaze-v3": TaskFacts("PointMaze_UMaze-v3", ("standard",)),
    "AntMaze_UMaze-v5": TaskFacts("AntMaze_UMaze-v5", ("standard",)),
}


def builtin_task(name: str) -> TaskFacts | None:
    """The facts of the registered task called ``name`` or with that gymnasium id (``None``:
    neither, e.g. another gymnasium goal env, which the registry takes with its defaults).

    Examples:
        >>> builtin_task("FetchPush-v4").height_dim, builtin_task("Point2D").height_dim
        (2, None)
    """
    return BUILTIN_TASKS.get(name) or next((f for f in BUILTIN_TASKS.values() if f.gym_id == name), None)
