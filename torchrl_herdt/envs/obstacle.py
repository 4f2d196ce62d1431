"""The obstacle tasks: a fixed box on the table between the object's starts and its goals.

HERDT's obstacle scenes put a box on the table between the object's start line and its goal
line, and draw object and goal both behind it, so that a push straight at the goal stops at
the box: the object has to go around it (or, for PickAndPlace, over it). The scenes here are
gymnasium-robotics' own Fetch models with one body added when the env builds its simulation:
the env's XML is loaded into a :class:`mujoco.MjSpec`, a fixed body with a box geom is added to
the world, and the spec is compiled.

The setting is the authors' (their ``obstacle`` goal setting and scenes), with ``g0`` the
initial gripper position, ``obj_range`` / ``target_range`` (``tr``) the env's own (0.15 m)
and ``U`` a uniform draw from the env's ``np_random``:

- object xy = ``g0.xy - (U(0.3, 1) * obj_range, obj_range)``: on the start line, 4.5-15 cm to
  the gripper's left (where the interval setting draws it within 15 cm on either side);
- goal = ``g0 + (U(-tr, -0.3 tr), tr, .)``, z = ``height_offset`` (``+ 0.45`` for
  PickAndPlace, whose goals are in the air);
- the gripper starts 20 cm higher than in gymnasium-robotics' Push (``gripper_extra_height``
  0.2, as PickAndPlace's does), above the box's top.

Push's box is centred at (1.25, 0.70, 0.44) m with half-sizes (0.10, 0.025, 0.04) m,
PickAndPlace's at (1.20, 0.70, 0.44) m with (0.05, 0.025, 0.04) m. Starts (y = 0.599 m) and
goals (y = 0.899 m) lie at x in [1.19, 1.30] m, on either side of the box's y extent
[0.675, 0.725] m and within Push's x extent [1.15, 1.35] m: every straight push is blocked, and
the way round is past one of the box's ends. Both boxes stand on the table top (z = 0.40 m) and
are 8 cm high. FetchSlide's obstacle scene (the authors' has a wall across the table) is not
built here.

This module imports neither gymnasium-robotics nor MuJoCo at import time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from torchrl_herdt.envs.robotics import FETCH_VERSION, NAMESPACE, fetch_task_name, register_fetch_variants

__all__ = [
    "FETCH_OBSTACLES",
    "ObstacleBox",
    "ObstacleGoalMixin",
    "ObstacleMixin",
    "make_obstacle_fetch_env",
    "obstacle_env_class",
    "obstacle_env_id",
    "register_obstacle_envs",
]


@dataclass(frozen=True)
class ObstacleBox:
    """An axis-aligned box fixed in the world (metres).

    Args:
        centre (tuple of float): the box's centre ``(x, y, z)``.
        half_size (tuple of float): half its extent along each axis, all positive.

    Keyword Args:
        mass (float, optional): the geom's mass, as the scene states it. The box's body has no
            joint, so it is welded to the world and its mass moves nothing. Defaults to ``1000``.
        name (str, optional): the MuJoCo name of its body and geom. Defaults to ``"obstacle0"``.

    Examples:
        >>> box = ObstacleBox((1.25, 0.70, 0.44), (0.10, 0.025, 0.04))
        >>> [round(v, 3) for v in box.low], [round(v, 3) for v in box.high]
        ([1.15, 0.675, 0.4], [1.35, 0.725, 0.48])
        >>> box.contains((1.30, 0.70, 0.45)), box.contains((1.40, 0.70, 0.45))
        (True, False)
    """

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]
    mass: float = 1000.0
    name: str = "obstacle0"

    def __post_init__(self) -> None:
        centre = tuple(float(v) for v in self.centre)
        half_size = tuple(float(v) for v in self.half_size)
        if len(centre) != 3 or len(half_size) != 3:
            raise ValueError(f"centre and half_size must have 3 entries, got {centre} and {half_size}.")
        if not all(v > 0 for v in half_size):
            raise ValueError(f"half_size must be positive, got {half_size}.")
        if not self.mass > 0:
            raise ValueError(f"mass must be positive, got {self.mass}.")
        # frozen: normalised once, here
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "half_size", half_size)

    @property
    def low(self) -> tuple[float, float, float]:
        """The corner with the smallest coordinates."""
        return tuple(c - h for c, h in zip(self.centre, self.half_size))

    @property
    def high(self) -> tuple[float, float, float]:
        """The corner with the largest coordinates."""
        return tuple(c + h for c, h in zip(self.centre, self.half_size))

    def contains(self, point, *, margin: float = 0.0) -> bool:
        """Whether ``point`` (its first 3 coordinates) lies in the box grown by ``margin``."""
        return all(lo - margin <= float(p) <= hi + margin for p, lo, hi in zip(point, self.low, self.high))


#: The obstacle of each Fetch task that has an obstacle setting (the boxes of the authors'
#: Push and PickAndPlace scenes; Slide and Reach have none here).
FETCH_OBSTACLES: dict[str, tuple[ObstacleBox, ...]] = {
    "FetchPush": (ObstacleBox((1.25, 0.70, 0.44), (0.10, 0.025, 0.04)),),
    "FetchPickAndPlace": (ObstacleBox((1.20, 0.70, 0.44), (0.05, 0.025, 0.04)),),
}

_CLASSES: dict[str, type] = {}
_OBSTACLE_RGBA = (0.35, 0.35, 0.45, 1.0)


class _EditedModelLoader:
    """The mujoco module, except that ``MjModel.from_xml_path`` returns an edited model.

    gymnasium-robotics' ``MujocoRobotEnv._initialize_simulation`` loads its model with
    ``self._mujoco.MjModel.from_xml_path(self.fullpath)`` and then sets the simulation up from
    it; standing in for ``self._mujoco`` during that call hands it the model with the
    obstacles, and everything else it does stays the library's own.
    """

    def __init__(self, mujoco, load):
        self._mujoco = mujoco
        self.MjModel = type("MjModel", (), {"from_xml_path": staticmethod(load)})

    def __getattr__(self, name):
        return getattr(self._mujoco, name)


class ObstacleGoalMixin:
    """The authors' obstacle draws of object and goal, and their gripper start height.

    Mix it in front of an interval ``MujocoFetch*Env`` class of Push or PickAndPlace
    (:class:`~torchrl_herdt.envs.interval_goals.IntervalGoalMixin`'s placing of the object is
    kept; the draws below replace the interval ones, one ``np_random`` draw each, as there).

    Class attributes:
        start_fraction (tuple of float): the object's x lies ``U(*start_fraction) * obj_range``
            to the gripper's left.
        goal_fraction (tuple of float): the goal's x lies ``U(*goal_fraction) * target_range``
            from the gripper's.
        gripper_start_height (float): the env's ``gripper_extra_height`` (the authors' 0.2 for
            both tasks: the gripper starts above the box).

    Examples:
        >>> import gymnasium as gym
        >>> _ = register_obstacle_envs()
        >>> fetch = gym.make("torchrl_herdt/FetchPushObstacle-v4").unwrapped
        >>> obs, _ = fetch.reset(seed=0)
        >>> g0 = fetch.initial_gripper_xpos
        >>> bool(-0.15 <= obs["achieved_goal"][0] - g0[0] <= -0.045)
        True
        >>> bool(-0.15 <= obs["desired_goal"][0] - g0[0] <= -0.045), round(float(g0[2]), 2)
        (True, 0.53)
    """

    start_fraction: tuple[float, float] = (0.3, 1.0)
    goal_fraction: tuple[float, float] = (-1.0, -0.3)
    gripper_start_height: float = 0.2

    def _env_setup(self, initial_qpos):
        # gymnasium-robotics' Push starts the gripper at the object's height, where the box
        # would stand in its way from the first step (it settled against the box's corner)
        self.gripper_extra_height = self.gripper_start_height
        super()._env_setup(initial_qpos)

    def _interval_object_xy(self) -> np.ndarray:
        g0 = self.initial_gripper_xpos[:2]
        u = self.np_random.uniform(*self.start_fraction)
        return g0 - np.array([u * self.obj_range, self.obj_range])

    def _sample_goal(self) -> np.ndarray:
        goal = np.asarray(self.initial_gripper_xpos[:3], dtype=np.float64).copy()
        goal += np.broadcast_to(np.asarray(self.target_offset, dtype=np.float64), (3,))
        goal[0] += self.np_random.uniform(*self.goal_fraction) * self.target_range
        goal[1] += self.target_range
        goal[2] = self.height_offset + (0.45 if self.target_in_the_air else 0.0)
        return goal


class ObstacleMixin:
    """Adds fixed boxes to a MuJoCo Fetch env's model when it builds its simulation.

    Mix it in front of a gymnasium-robotics ``MujocoFetch*Env`` class (here in front of the
    obstacle draws and the interval class, see :func:`obstacle_env_class`). The model is the env's own XML loaded
    into a :class:`mujoco.MjSpec` with one jointless body per box added to the world body
    (a box geom of the box's size and mass, default contact settings), then compiled.

    Class attributes:
        obstacles (tuple of ObstacleBox): the boxes to add.

    Examples:
        >>> import gymnasium as gym
        >>> _ = register_obstacle_envs()
        >>> fetch = gym.make("torchrl_herdt/FetchPushObstacle-v4").unwrapped
        >>> fetch.model.body("obstacle0").pos.tolist()
        [1.25, 0.7, 0.44]
    """

    obstacles: tuple[ObstacleBox, ...] = ()

    def _model_with_obstacles(self, path: str):
        mujoco = self._mujoco
        spec = mujoco.MjSpec.from_file(path)
        for box in self.obstacles:
            body = spec.worldbody.add_body(name=box.name, pos=list(box.centre))
            body.add_geom(
                name=box.name,
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=list(box.half_size),
                mass=box.mass,
                rgba=list(_OBSTACLE_RGBA),
            )
        return spec.compile()

    def _initialize_simulation(self):
        mujoco = self._mujoco
        self._mujoco = _EditedModelLoader(mujoco, self._model_with_obstacles)
        try:
            super()._initialize_simulation()
        finally:
            self._mujoco = mujoco


def _base_name(task: str) -> str:
    return fetch_task_name(
        task, FETCH_OBSTACLES, unknown="{task!r} has no obstacle setting; the Fetch tasks with one are"
    )


def obstacle_env_id(task: str) -> str:
    """The gymnasium id of the obstacle variant of a Fetch task.

    Args:
        task (str): ``"FetchPush"`` or ``"FetchPickAndPlace"`` (optionally with ``"-v4"``).

    Raises:
        ValueError: for a task without an obstacle setting.

    Examples:
        >>> obstacle_env_id("FetchPush-v4")
        'torchrl_herdt/FetchPushObstacle-v4'
    """
    return f"{NAMESPACE}/{_base_name(task)}Obstacle-{FETCH_VERSION}"


def obstacle_env_class(task: str) -> type:
    """The ``MujocoFetch*Env`` class of ``task`` with its obstacle in the scene and the authors'
    obstacle draws (:class:`ObstacleGoalMixin` over the interval class).

    Imports gymnasium-robotics on first use; the class is built once and cached.

    Args:
        task (str): a Fetch task with an obstacle setting (see :func:`obstacle_env_id`).

    Examples:
        >>> cls = obstacle_env_class("FetchPickAndPlace")
        >>> cls.obstacles == FETCH_OBSTACLES["FetchPickAndPlace"], cls.interval_layout
        (True, 'push')
    """
    name = _base_name(task)
    cls = _CLASSES.get(name)
    if cls is None:
        from torchrl_herdt.envs.interval_goals import interval_env_class

        base = interval_env_class(name)
        cls = type(
            f"Obstacle{base.__name__}",
            (ObstacleMixin, ObstacleGoalMixin, base),
            {"obstacles": FETCH_OBSTACLES[name], "__module__": __name__},
        )
        _CLASSES[name] = cls
    return cls


def make_obstacle_fetch_env(task: str, **kwargs):
    """Instantiates the obstacle variant of a Fetch task (the gymnasium entry point).

    Args:
        task (str): a Fetch task with an obstacle setting (see :func:`obstacle_env_id`).

    Keyword Args:
        **kwargs: forwarded to the gymnasium-robotics env constructor.

    Examples:
        >>> env = make_obstacle_fetch_env("FetchPush")
        >>> obs, _ = env.reset(seed=0)
        >>> bool(obs["achieved_goal"][1] < 0.675 < 0.725 < obs["desired_goal"][1])  # box in between
        True
    """
    return obstacle_env_class(task)(**kwargs)


def register_obstacle_envs() -> list[str]:
    """Registers ``torchrl_herdt/Fetch<Task>Obstacle-v4`` with gymnasium (idempotent).

    Each id has the constructor arguments and ``max_episode_steps`` (50) of the
    gymnasium-robotics id it derives from.

    Returns:
        the registered ids.

    Examples:
        >>> register_obstacle_envs()
        ['torchrl_herdt/FetchPushObstacle-v4', 'torchrl_herdt/FetchPickAndPlaceObstacle-v4']
    """
    return register_fetch_variants(FETCH_OBSTACLES, obstacle_env_id, f"{__name__}:make_obstacle_fetch_env")
