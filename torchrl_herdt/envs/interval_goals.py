"""The HGG "interval" goal distribution for the gymnasium-robotics Fetch tasks.

HGG (and the HERDT paper after it) evaluates on a harder protocol than gymnasium-robotics'
own sampling: the object starts on one side of the gripper and the goal lies on the far
side, so that plain HER rarely sees a success by chance. With ``g0`` the initial gripper
position, ``obj_range`` / ``target_range`` (``tr``) / ``target_offset`` / ``height_offset``
the env's own attributes and ``U`` a uniform draw from the env's ``np_random``:

- Push, PickAndPlace: object xy = ``g0.xy - (U(-1, 1) * obj_range, obj_range)``;
  goal = ``g0 + target_offset + (U(-tr, tr), tr, .)`` with goal z = ``height_offset``
  (``+ 0.45`` when the task puts targets in the air, i.e. PickAndPlace).
- Slide: object xy = ``g0.xy - (0.5 * obj_range, U(-1, 1) * obj_range)``;
  goal = ``g0 + target_offset + (0.5 * tr, 0.5 * U(-tr, tr), .)``, z = ``height_offset``.
- Reach: goal = ``g0 + (U(-tr, tr), tr, tr)``.

This module does not import gymnasium-robotics or MuJoCo at import time: the env classes are
built (and registered with gymnasium) on demand.
"""

from __future__ import annotations

import numpy as np

from torchrl_herdt.envs.robotics import FETCH_VERSION, NAMESPACE, fetch_task_name, register_fetch_variants, robotics_gym

__all__ = [
    "INTERVAL_LAYOUTS",
    "IntervalGoalMixin",
    "interval_env_class",
    "interval_env_id",
    "make_interval_fetch_env",
    "register_interval_envs",
]

#: Which interval formula each Fetch task uses.
INTERVAL_LAYOUTS: dict[str, str] = {
    "FetchReach": "reach",
    "FetchPush": "push",
    "FetchPickAndPlace": "push",
    "FetchSlide": "slide",
}

_CLASSES: dict[str, type] = {}


class IntervalGoalMixin:
    """Overrides a MuJoCo Fetch env's object and goal sampling with the HGG interval protocol.

    Mix it in front of a gymnasium-robotics ``MujocoFetch*Env`` class (see
    :func:`interval_env_class`). Both draws use the env's own ``np_random``, so
    ``reset(seed=...)`` makes the episode reproducible. The object is placed after the
    parent's ``_reset_sim`` (which restores the initial state; its own object draw is then
    overwritten, as in HGG), and the goal replaces ``_sample_goal``.

    Class attributes:
        interval_layout (str): ``"reach"``, ``"push"`` (Push and PickAndPlace) or
            ``"slide"``.

    Examples:
        >>> import gymnasium as gym
        >>> from torchrl_herdt.envs.interval_goals import register_interval_envs
        >>> _ = register_interval_envs()
        >>> env = gym.make("torchrl_herdt/FetchPushInterval-v4")
        >>> obs, _ = env.reset(seed=0)
        >>> fetch = env.unwrapped
        >>> g0 = fetch.initial_gripper_xpos
        >>> bool(np.isclose(obs["achieved_goal"][1], g0[1] - fetch.obj_range))
        True
    """

    interval_layout: str = "push"

    def _interval_object_xy(self) -> np.ndarray:
        g0 = self.initial_gripper_xpos[:2]
        u = self.np_random.uniform(-1.0, 1.0)
        if self.interval_layout == "slide":
            offset = np.array([0.5 * self.obj_range, u * self.obj_range])
        else:
            offset = np.array([u * self.obj_range, self.obj_range])
        return g0 - offset

    def _reset_sim(self) -> bool:
        did_reset = super()._reset_sim()
        if self.has_object:
            qpos = self._utils.get_joint_qpos(self.model, self.data, "object0:joint")
            qpos[:2] = self._interval_object_xy()
            self._utils.set_joint_qpos(self.model, self.data, "object0:joint", qpos)
            self._mujoco.mj_forward(self.model, self.data)
        return did_reset

    def _sample_goal(self) -> np.ndarray:
        g0 = np.asarray(self.initial_gripper_xpos[:3], dtype=np.float64)
        tr = self.target_range
        if not self.has_object:
            return g0 + np.array([self.np_random.uniform(-tr, tr), tr, tr])
        goal = g0 + np.broadcast_to(np.asarray(self.target_offset, dtype=np.float64), (3,))
        if self.interval_layout == "slide":
            goal[0] += 0.5 * tr
            goal[1] += 0.5 * self.np_random.uniform(-tr, tr)
        else:
            goal[0] += self.np_random.uniform(-tr, tr)
            goal[1] += tr
        goal[2] = self.height_offset + (0.45 if self.target_in_the_air else 0.0)
        return goal


def _base_name(task: str) -> str:
    return fetch_task_name(task, INTERVAL_LAYOUTS, unknown="Unknown Fetch task {task!r}; valid names are")


def interval_env_id(task: str) -> str:
    """The gymnasium id of the interval variant of a Fetch task.

    Args:
        task (str): ``"FetchReach"``, ``"FetchPush"``, ``"FetchSlide"`` or
            ``"FetchPickAndPlace"`` (optionally with ``"-v4"``).

    Examples:
        >>> interval_env_id("FetchPush-v4")
        'torchrl_herdt/FetchPushInterval-v4'
    """
    return f"{NAMESPACE}/{_base_name(task)}Interval-{FETCH_VERSION}"


def interval_env_class(task: str) -> type:
    """The gymnasium-robotics ``MujocoFetch*Env`` class of ``task`` with interval sampling.

    Imports gymnasium-robotics on first use; the class is built once and cached.

    Args:
        task (str): a Fetch task name (see :func:`interval_env_id`).

    Examples:
        >>> interval_env_class("FetchSlide").interval_layout
        'slide'
    """
    name = _base_name(task)
    cls = _CLASSES.get(name)
    if cls is None:
        from gymnasium.envs.registration import load_env_creator

        gym = robotics_gym()
        base = load_env_creator(gym.spec(f"{name}-{FETCH_VERSION}").entry_point)
        cls = type(
            f"Interval{base.__name__}",
            (IntervalGoalMixin, base),
            {"interval_layout": INTERVAL_LAYOUTS[name], "__module__": __name__},
        )
        _CLASSES[name] = cls
    return cls


def make_interval_fetch_env(task: str, **kwargs):
    """Instantiates the interval variant of a Fetch task (the gymnasium entry point).

    Args:
        task (str): a Fetch task name (see :func:`interval_env_id`).

    Keyword Args:
        **kwargs: forwarded to the gymnasium-robotics env constructor
            (e.g. ``reward_type``, ``render_mode``).

    Examples:
        >>> env = make_interval_fetch_env("FetchReach")
        >>> obs, _ = env.reset(seed=0)
        >>> obs["desired_goal"].shape
        (3,)
    """
    return interval_env_class(task)(**kwargs)


def register_interval_envs() -> list[str]:
    """Registers ``torchrl_herdt/Fetch<Task>Interval-v4`` with gymnasium (idempotent).

    Each id has the same constructor arguments and ``max_episode_steps`` (50) as the
    gymnasium-robotics id it derives from, so ``gymnasium.make`` wraps it in the same
    ``TimeLimit``.

    Returns:
        the registered ids.

    Examples:
        >>> "torchrl_herdt/FetchPushInterval-v4" in register_interval_envs()
        True
    """
    return register_fetch_variants(INTERVAL_LAYOUTS, interval_env_id, f"{__name__}:make_interval_fetch_env")
