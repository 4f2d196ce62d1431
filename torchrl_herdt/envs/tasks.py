"""The task registry: one entry per goal task, holding every fact the recipe and HERDT need.

A :class:`GoalTask` names the env factory, the success threshold, the episode length, the
goal dimensions the curriculum moves in, its step size, the info entry that reports
success, the warm-up's default goal grid and the obstacles in its scenes. The four Fetch
tasks (their facts live in :data:`~torchrl_herdt.envs.fetch.FETCH_TASKS`; Push and
PickAndPlace also have an ``"obstacle"`` setting), the pure-torch point mass and
gymnasium-robotics' U-maze tasks are registered here; :func:`get_task` also accepts any
other gymnasium goal env id (see :func:`gym_goal_task` for the defaults it then assumes),
and :func:`register_task` adds a task of one's own.

Importing this module imports neither gymnasium nor MuJoCo: the factories do, when called.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np
import torch
from torchrl.envs import EnvBase

from torchrl_herdt.envs.fetch import FETCH_TASKS, GOAL_DISTRIBUTIONS
from torchrl_herdt.envs.obstacle import FETCH_OBSTACLES, ObstacleBox
from torchrl_herdt.envs.robotics import robotics_gym

__all__ = [
    "ASSUMED_THRESHOLD",
    "GOAL_TASKS",
    "GRID_KINDS",
    "GoalTask",
    "UnknownTaskError",
    "get_task",
    "gym_goal_task",
    "register_task",
]

#: The warm-up's goal grids: ``"authors"`` (10 cm cells in world coordinates, the authors'
#: mapping for Fetch) and ``"fit"`` (cells over the box of the tracks' starts and targets).
GRID_KINDS: tuple[str, ...] = ("authors", "fit")


class UnknownTaskError(ValueError):
    """A task name that is neither registered nor a gymnasium goal env id."""


@dataclass(frozen=True)
class GoalTask:
    """What the recipe and the HERDT components need to know about one goal task.

    Args:
        name (str): the registry name (``"FetchPush"``, ``"PointMaze_UMaze-v3"``).
        factory (callable): ``factory(goal_distribution, num_envs, device) -> EnvBase``, an env
            with ``"observation"``, ``"achieved_goal"``, ``"desired_goal"`` and float
            ``"is_success"``, batched ``[num_envs]`` when ``num_envs > 1``.
        goal_dim (int): size of the achieved and desired goals.
        grid_dims (int): how many leading goal coordinates the curriculum moves in (2 for the
            table plane of Push and Slide).
        curriculum_step (float): the curriculum's goal increment, in goal units.

    Keyword Args:
        threshold (float): the goal distance of success (the sparse reward's). Defaults to ``0.05``.
        episode_length (int): steps per episode (the env truncates there). Defaults to ``50``.
        success_key (str, optional): the info entry where the env reports success (``None``:
            computed from the goals and ``threshold``). Defaults to ``"is_success"``.
        grid (str): the warm-up's default goal grid, one of :data:`GRID_KINDS`.
            Defaults to ``"fit"``.
        goal_distributions (tuple of str): the goal distributions ``make`` accepts.
            Defaults to ``("standard",)``.
        gym_id (str, optional): the gymnasium id, also accepted by :func:`get_task`.
        has_object (bool): the achieved goal is an object's position the agent moves (Push,
            Slide, PickAndPlace), not the agent's own (Reach, the point mass, the mazes):
            statistics about the object (did it move, towards the goal?) mean something only
            then. Defaults to ``False``.
        obstacles (mapping, optional): goal distribution -> the fixed boxes
            (:class:`~torchrl_herdt.envs.obstacle.ObstacleBox`) in that distribution's scene, in
            goal coordinates; the warm-up blocks their cells of its grid. A distribution not in
            it has none. Defaults to none.
        height_dim (int, optional): the goal coordinate gravity acts along, in metres (the
            energy of energy-prioritised replay counts potential energy on it); ``None`` for
            goals without a physical height (the point mass, the mazes' plane, an env not
            registered here). Defaults to ``None``.

    Examples:
        >>> get_task("FetchPush").obstacles_of("obstacle")[0].centre
        (1.25, 0.7, 0.44)
        >>> get_task("FetchPush").obstacles_of("interval")
        ()
        >>> task = get_task("Point2D")
        >>> task.threshold, task.episode_length, task.grid_dims
        (0.05, 50, 2)
        >>> task.make("interval", num_envs=4).batch_size
        torch.Size([4])
    """

    name: str
    factory: Callable[[str, int, torch.device | str], EnvBase]
    goal_dim: int
    grid_dims: int
    curriculum_step: float
    threshold: float = 0.05
    episode_length: int = 50
    success_key: str | None = "is_success"
    grid: str = "fit"
    goal_distributions: tuple[str, ...] = ("standard",)
    gym_id: str | None = None
    has_object: bool = False
    obstacles: Mapping[str, tuple[ObstacleBox, ...]] = dataclasses.field(default_factory=dict, hash=False)
    height_dim: int | None = None

    def __post_init__(self) -> None:
        if not 1 <= self.grid_dims <= self.goal_dim:
            raise ValueError(f"{self.name}: grid_dims must lie in [1, goal_dim={self.goal_dim}], got {self.grid_dims}.")
        for field, value in (("threshold", self.threshold), ("curriculum_step", self.curriculum_step)):
            if not value > 0:
                raise ValueError(f"{self.name}: {field} must be positive, got {value}.")
        if self.episode_length < 1:
            raise ValueError(f"{self.name}: episode_length must be positive, got {self.episode_length}.")
        if self.height_dim is not None and not 0 <= self.height_dim < self.goal_dim:
            raise ValueError(
                f"{self.name}: height_dim must lie in [0, goal_dim={self.goal_dim}), got {self.height_dim}."
            )
        if self.grid not in GRID_KINDS:
            raise ValueError(f"{self.name}: grid must be one of {GRID_KINDS}, got {self.grid!r}.")
        unknown = sorted(set(self.obstacles) - set(self.goal_distributions))
        if unknown:
            raise ValueError(
                f"{self.name}: obstacles are given for {unknown}, which are not among its goal distributions "
                f"{list(self.goal_distributions)}."
            )

    def obstacles_of(self, goal_distribution: str) -> tuple[ObstacleBox, ...]:
        """The fixed boxes in the scene of ``goal_distribution`` (``()``: none).

        Raises:
            ValueError: for a goal distribution the task does not offer (:class:`UnknownTaskError`).
        """
        self.check_goal_distribution(goal_distribution)
        return tuple(self.obstacles.get(goal_distribution, ()))

    def check_goal_distribution(self, goal_distribution: str) -> None:
        """Raises :class:`UnknownTaskError` for a goal distribution the task does not offer."""
        if goal_distribution not in self.goal_distributions:
            raise UnknownTaskError(
                f"{self.name} offers the goal distributions {list(self.goal_distributions)}, not {goal_distribution!r}."
            )

    def make(
        self, goal_distribution: str = "standard", *, num_envs: int = 1, device: torch.device | str = "cpu"
    ) -> EnvBase:
        """The task's env; batched ``[num_envs]`` for ``num_envs > 1``.

        Raises:
            ValueError: for a goal distribution the task does not offer (:class:`UnknownTaskError`), or
                ``num_envs < 1``.
        """
        self.check_goal_distribution(goal_distribution)
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive int, got {num_envs!r}.")
        return self.factory(goal_distribution, num_envs, device)


#: The registered tasks by name (:func:`register_task` adds one, :func:`get_task` reads it).
GOAL_TASKS: dict[str, GoalTask] = {}


def register_task(task: GoalTask, *, replace: bool = False) -> GoalTask:
    """Adds ``task`` to :data:`GOAL_TASKS` (under its name) and returns it.

    Raises:
        ValueError: if the name is taken and ``replace`` is false.
    """
    if task.name in GOAL_TASKS and not replace:
        raise ValueError(f"a task named {task.name!r} is already registered; pass replace=True to replace it.")
    GOAL_TASKS[task.name] = task
    return task


def get_task(name: str) -> GoalTask:
    """The registered task called ``name`` (or with that gymnasium id); else, for a gymnasium
    goal env id, :func:`gym_goal_task` with its defaults (registered on first use).

    Raises:
        UnknownTaskError: for a name that is neither, or a gymnasium id that cannot be used as
            a goal task as it is (not a goal env; a success threshold its rewards contradict).
    """
    if name in GOAL_TASKS:
        return GOAL_TASKS[name]
    for task in GOAL_TASKS.values():
        if task.gym_id == name:
            return task
    if _is_gym_id(name):
        family = next((facts for prefix, facts in _GYM_FAMILIES.items() if name.startswith(prefix)), {})
        try:
            task = gym_goal_task(name, **family)
        except (TypeError, ValueError) as err:  # the env says why it cannot be a goal task here
            raise UnknownTaskError(f"task {name!r} cannot be used as it is: {err}") from err
        return register_task(task)
    raise UnknownTaskError(
        f"unknown task {name!r}: neither registered ({', '.join(GOAL_TASKS)}) nor a gymnasium env id; "
        "register your own with torchrl_herdt.envs.register_task(gym_goal_task(...))."
    )


def _gym():
    """gymnasium, with gymnasium-robotics' envs registered when it is installed."""
    try:
        return robotics_gym()
    except ImportError:
        import gymnasium

        return gymnasium


def _is_gym_id(name: str) -> bool:
    try:
        gym = _gym()
    except ImportError:
        return False
    return name in gym.registry


# --------------------------------------------------------------------------- gymnasium goal envs
def _make_gym_goal_env(env_id: str, success_key, threshold: float, goal_distribution: str, num_envs: int, device):
    from torchrl.envs import SerialEnv

    from torchrl_herdt.envs.gym_goal_env import GymGoalEnv

    def one():
        return GymGoalEnv(
            _gym().make(env_id), success_key=success_key or "is_success", success_threshold=threshold, device=device
        )

    return one() if num_envs == 1 else SerialEnv(num_envs, one)


#: The success threshold :func:`gym_goal_task` assumes for an env that states none (Fetch's 5 cm).
ASSUMED_THRESHOLD = 0.05


def gym_goal_task(
    env_id: str,
    *,
    name: str | None = None,
    threshold: float | None = None,
    success_key: str | None = None,
    grid_dims: int | None = None,
    curriculum_step: float | None = None,
    episode_length: int | None = None,
    has_object: bool | None = None,
) -> GoalTask:
    """A :class:`GoalTask` for any gymnasium goal env (a ``Dict`` observation with the goal keys).

    Read off the env: the goal size, the success threshold (gymnasium-robotics' Fetch and
    Hand envs state theirs as ``distance_threshold``) and, unless given, the episode length
    (its ``max_episode_steps``), the success entry (``"is_success"`` or ``"success"``,
    whichever its first step's info has; with neither, success is computed from the goals and
    the threshold) and whether the goal is an object's (``has_object``, as Fetch states it).
    Success is then also computed from the goals on any step whose info lacks the entry. An
    env that states no threshold gets :data:`ASSUMED_THRESHOLD`, checked against the env's own
    ``compute_reward`` on the goals of its first episodes: the replay buffer rewrites every
    reward with the threshold, so a wrong one would train, and test, against another task. The
    curriculum moves in every goal dimension by default, in steps of a fifth of the threshold;
    the warm-up fits its grid to the tracks. Several copies (``num_envs > 1``) step in a
    :class:`~torchrl.envs.SerialEnv`.

    Keyword Args:
        name (str, optional): the registry name. Defaults to ``env_id``.
        threshold (float, optional): the goal distance of success. Defaults to the env's
            ``distance_threshold``, else :data:`ASSUMED_THRESHOLD`.
        success_key (str, optional): the info entry that reports success. Defaults to
            ``None`` (read off the env).
        grid_dims (int, optional): goal dims the curriculum moves in. Defaults to all.
        curriculum_step (float, optional): the curriculum's step. Defaults to ``threshold / 5``.
        episode_length (int, optional): defaults to the env's ``max_episode_steps``.
        has_object (bool, optional): see :class:`GoalTask`. Defaults to the env's
            ``has_object`` where it states one, else ``False``.

    Raises:
        TypeError: if the env is not a goal env.
        ValueError: if it sets no episode length and none is given; if ``threshold`` differs
            from the env's own ``distance_threshold``; if the env states no threshold, none is
            given, and its ``compute_reward`` does not pay success within the assumed one.
    """
    gym = _gym()
    env = gym.make(env_id)
    try:
        spaces = getattr(env.observation_space, "spaces", {}) or {}
        if not {"observation", "achieved_goal", "desired_goal"} <= set(spaces):
            raise TypeError(f"{env_id} is not a goal env: its observation space is {env.observation_space!r}.")
        goal_dim = int(spaces["desired_goal"].shape[-1])
        if episode_length is None:
            episode_length = env.spec.max_episode_steps if env.spec is not None else None
            if episode_length is None:
                raise ValueError(f"{env_id} sets no max_episode_steps: pass episode_length=.")
        threshold = _success_threshold(env, env_id, threshold)
        if success_key is None:
            env.reset(seed=0)
            info = env.step(env.action_space.sample())[-1]
            success_key = next((k for k in ("is_success", "success") if k in info), None)
        if has_object is None:
            has_object = bool(getattr(env.unwrapped, "has_object", False))
    finally:
        env.close()
    return _gym_task(
        env_id,
        name=name,
        threshold=threshold,
        success_key=success_key,
        goal_dim=goal_dim,
        grid_dims=grid_dims or goal_dim,
        curriculum_step=curriculum_step or threshold / 5,
        episode_length=int(episode_length),
        has_object=bool(has_object),
    )


def _success_threshold(env, env_id: str, given: float | None) -> float:
    """The task's threshold: the one ``given``, else the env's own, else the assumed one once
    the env's reward agrees with it (see :func:`gym_goal_task`)."""
    stated = getattr(env.unwrapped, "distance_threshold", None)
    if stated is not None:
        stated = float(stated)
        if given is not None and not math.isclose(given, stated, rel_tol=1e-6):
            raise ValueError(
                f"{env_id} states its own success threshold, distance_threshold={stated:g}, and its info and "
                f"rewards follow it; threshold={given:g} would train and test against another one. Leave "
                f"threshold= out (or pass {stated:g}), or make the env with gym.make({env_id!r}, "
                f"distance_threshold={given:g}) under an id of its own."
            )
        return stated
    if given is not None:
        return float(given)
    disagreement = _reward_disagreement(env, ASSUMED_THRESHOLD)
    if disagreement is not None:
        raise ValueError(
            f"{env_id} states no success threshold (no distance_threshold) and no registered task gives one, "
            f"so {ASSUMED_THRESHOLD:g} would be assumed; but the env's own compute_reward disagrees: {disagreement}. "
            f"Register the task with its threshold before training on it: "
            f"register_task(gym_goal_task({env_id!r}, threshold=...))."
        )
    return ASSUMED_THRESHOLD


# goal distances, in thresholds, at which the env's reward is probed: within, just within, just
# beyond, beyond, far beyond (away from the threshold itself, where envs differ on < and <=)
_PROBES = (0.0, 0.5, 0.9, 1.1, 2.0, 10.0)


def _reward_disagreement(env, threshold: float, *, episodes: int = 3) -> str | None:
    """Where the env's ``compute_reward`` does not pay one reward within ``threshold`` of the
    goal and a lower one beyond it, on the desired goals of its first ``episodes``: what it pays
    (and where its success seems to end); ``None`` when it agrees or has no ``compute_reward``."""
    compute_reward = getattr(env.unwrapped, "compute_reward", None)
    if compute_reward is None:
        return None

    def reward(achieved, desired, info) -> float:
        # + 0.0: Fetch's -(d > threshold) pays -0.0 on the goal, which would print as "-0"
        return float(np.asarray(compute_reward(achieved, desired, info), dtype=np.float64).reshape(-1)[0]) + 0.0

    for episode in range(episodes):
        obs, info = env.reset(seed=episode)
        desired = np.asarray(obs["desired_goal"], dtype=np.float64)
        direction = np.ones_like(desired) / math.sqrt(desired.size)
        try:
            at = [reward(desired + d * threshold * direction, desired, info) for d in _PROBES]
        except NotImplementedError:  # gymnasium-robotics' GoalEnv base: no reward to compare with
            return None
        within, beyond = at[:3], at[3:]
        if len(set(within)) == 1 and len(set(beyond)) == 1 and within[0] > beyond[0]:
            continue
        distances = ", ".join(f"{d * threshold:g}" for d in _PROBES)
        where = ""
        if len(set(at)) == 2 and at[0] == max(at):  # a sparse reward that steps elsewhere: find where
            near, far = 0.0, _PROBES[next(i for i, r in enumerate(at) if r != at[0])] * threshold
            for _ in range(40):
                mid = (near + far) / 2
                near, far = (mid, far) if reward(desired + mid * direction, desired, info) == at[0] else (near, mid)
            where = f"; its success ends at a goal distance of about {far:.3g}"
        return f"around episode {episode}'s goal, at goal distances {distances} it pays {', '.join(f'{r:g}' for r in at)}{where}"
    return None


def _gym_task(env_id: str, *, name: str | None = None, threshold: float, success_key: str | None, **facts) -> GoalTask:
    """The :class:`GoalTask` of a gymnasium goal env whose facts are known (given or read off)."""
    return GoalTask(
        name=name or env_id,
        factory=functools.partial(_make_gym_goal_env, env_id, success_key, threshold),
        threshold=threshold,
        success_key=success_key,
        grid="fit",
        gym_id=env_id,
        **facts,
    )


# Facts shared by a family of gymnasium ids: gymnasium-robotics' mazes (1 m cells, success
# within 0.45 m reported as info["success"], rewards +1 / 0 that the replay buffer
# recomputes as -1 / 0, see HERRelabelTransform).
_MAZE = {"threshold": 0.45, "success_key": "success", "curriculum_step": 0.1}
_GYM_FAMILIES = {"PointMaze_": _MAZE, "AntMaze_": _MAZE}


# --------------------------------------------------------------------------- the entries
def _make_fetch(task: str, goal_distribution: str, num_envs: int, device) -> EnvBase:
    from torchrl_herdt.envs.fetch import make_fetch_env

    return make_fetch_env(task, goal_distribution=goal_distribution, num_envs=num_envs, device=device)


def _make_point(dim: int, goal_distribution: str, num_envs: int, device) -> EnvBase:
    from torchrl_herdt.envs.point import PointGoalEnv

    # interval: goals in the upper part of the box, starts in the lower part, far apart
    # like the HGG protocol, so that a curriculum has something to do
    far = goal_distribution == "interval"
    return PointGoalEnv(
        dim,
        episode_length=POINT_EPISODE_LENGTH,
        threshold=POINT_THRESHOLD,
        start_high=-0.5 if far else 1.0,
        goal_low=0.5 if far else -1.0,
        batch_size=() if num_envs == 1 else (num_envs,),
        device=device,
    )


POINT_EPISODE_LENGTH = 50
POINT_THRESHOLD = 0.05

# the goal distributions of a Fetch task without an obstacle scene (Reach, Slide)
_WITHOUT_OBSTACLE = tuple(d for d in GOAL_DISTRIBUTIONS if d != "obstacle")
for _name, _info in FETCH_TASKS.items():
    _has_obstacle = _name in FETCH_OBSTACLES
    register_task(
        GoalTask(
            name=_name,
            factory=functools.partial(_make_fetch, _name),
            goal_dim=_info.goal_dim,
            grid_dims=_info.grid_dims,
            curriculum_step=_info.curriculum_step,
            threshold=_info.threshold,
            episode_length=_info.max_episode_steps,
            grid="authors",
            goal_distributions=GOAL_DISTRIBUTIONS if _has_obstacle else _WITHOUT_OBSTACLE,
            gym_id=_info.env_id,
            has_object=_name != "FetchReach",  # Reach's achieved goal is the gripper's own position
            obstacles={"obstacle": FETCH_OBSTACLES[_name]} if _has_obstacle else {},
            height_dim=2,  # the world's z, in metres
        )
    )
for _dim in (2, 3):
    register_task(
        GoalTask(
            name=f"Point{_dim}D",
            factory=functools.partial(_make_point, _dim),
            goal_dim=_dim,
            grid_dims=_dim,
            curriculum_step=0.05,
            threshold=POINT_THRESHOLD,
            episode_length=POINT_EPISODE_LENGTH,
            grid="fit",
            goal_distributions=("standard", "interval"),
        )
    )
for _id, _length in (("PointMaze_UMaze-v3", 300), ("AntMaze_UMaze-v5", 700)):
    register_task(_gym_task(_id, goal_dim=2, grid_dims=2, episode_length=_length, **_MAZE))
