"""The one place the package imports gymnasium-robotics (lazily, when a robotics env is made)."""

from __future__ import annotations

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
