"""The one place the package imports gymnasium-robotics (lazily, when a robotics env is made),
and the naming and registration of the Fetch variants derived from its envs."""

from __future__ import annotations

from typing import Callable, Iterable

#: the gymnasium-robotics version of the Fetch envs the package's variants derive from, and the
#: namespace of the variants' gymnasium ids (``torchrl_herdt/FetchPushInterval-v4``)
FETCH_VERSION = "v4"
NAMESPACE = "torchrl_herdt"

MISSING = "this needs gymnasium and gymnasium-robotics with mujoco<3.12 (pip install 'torchrl_herdt[fetch]')."


def robotics_gym():
    """``gymnasium`` with gymnasium-robotics' envs registered.

    gymnasium-robotics 1.4.2 prints a note about its Adroit hand envs to stderr on import
    (through ``farama_notifications``); the package never makes those envs, so the note is
    dropped before the import, keeping a run's output to what its user needs.

    Raises:
        ImportError: naming the extra to install, when either package (or MuJoCo) is missing.

    Examples:
        >>> "FetchPush-v4" in robotics_gym().registry
        True
    """
    try:
        import gymnasium as gym
    except ImportError as err:
        raise ImportError(MISSING) from err
    try:
        import farama_notifications

        farama_notifications.notifications.pop("gymnasium_robotics", None)
    except ImportError:
        pass
    try:
        import gymnasium_robotics
    except (ImportError, gym.error.DependencyNotInstalled) as err:
        raise ImportError(MISSING) from err
    gym.register_envs(gymnasium_robotics)
    return gym


def fetch_task_name(task: str, known: Iterable[str], *, unknown: str) -> str:
    """``task`` without its ``-v4`` suffix, checked against the ``known`` task names.

    Args:
        task (str): a Fetch task name, with or without ``-v4``.
        known (iterable of str): the names a variant exists for.

    Keyword Args:
        unknown (str): how the error names a task not in ``known``; ``{task!r}`` is filled in.

    Raises:
        ValueError: for a task not in ``known``.

    Examples:
        >>> fetch_task_name("FetchPush-v4", ["FetchPush"], unknown="no variant of {task!r}")
        'FetchPush'
    """
    name = task.removesuffix("-" + FETCH_VERSION)
    if name not in known:
        raise ValueError(
            f"{unknown.format(task=task)} {sorted(known)} (optionally with the '-{FETCH_VERSION}' suffix)."
        )
    return name


def register_fetch_variants(names: Iterable[str], env_id: Callable[[str], str], entry_point: str) -> list[str]:
    """Registers a variant of each Fetch task in ``names`` with gymnasium (idempotent): the id
    ``env_id(name)``, built by ``entry_point`` with ``task=name``, with the constructor arguments
    and ``max_episode_steps`` (50) of the gymnasium-robotics id it derives from, so
    ``gymnasium.make`` wraps it in the same ``TimeLimit``. Returns the ids."""
    gym = robotics_gym()
    ids = []
    for name in names:
        if env_id(name) not in gym.registry:
            base = gym.spec(f"{name}-{FETCH_VERSION}")
            kwargs = {**base.kwargs, "task": name}
            gym.register(
                id=env_id(name), entry_point=entry_point, max_episode_steps=base.max_episode_steps, kwargs=kwargs
            )
        ids.append(env_id(name))
    return ids
