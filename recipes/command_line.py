"""The training command line, checked before the recipe's heavy imports and before hydra
makes the run folder: a bad setting, task or run folder is one line and exit status 2.

``recipes/train.py`` calls :func:`cli_config` first. What it checks beyond the settings
(:func:`recipes.config.parse_config`): the task (:func:`check_task`: registered, or a
gymnasium goal env offering the goal distribution) and the run folder
(:func:`check_run_folder`: writable, and a resume finds an intact checkpoint of a run the
command line continues, or is told which preset would).
"""

from __future__ import annotations

import difflib
import importlib.util
import os
import sys
import tempfile
import warnings
import zipfile
from pathlib import Path
from typing import Any, Sequence

from omegaconf import OmegaConf

from recipes.config import (
    AUTHORS_SETTINGS,
    Config,
    _check_keys,
    _either,
    _setting_differences,
    default_out_dir,
    exit_with_error,
    group_options,
    hydra_app,
    parse_config,
    preset_task,
)
from recipes.task_facts import BUILTIN_TASKS, builtin_task

_HYDRA_FLAGS_WITH_VALUE = (
    "--cfg",
    "-c",
    "--package",
    "-p",
    "--config-path",
    "-cp",
    "--config-name",
    "-cn",
    "--config-dir",
    "-cd",
    "--experimental-rerun",
)
_HYDRA_FLAGS = (
    "-m",
    "--multirun",
    "--hydra-help",
    "--info",
    "-i",
    "--resolve",
    "--shell-completion",
    "-sc",
    "--version",
)
# those with which hydra prints the config or its own help and runs nothing
_HYDRA_FLAGS_THAT_DO_NOT_RUN = ("--cfg", "-c", "--hydra-help", "--info", "-i", "--shell-completion", "-sc", "--version")


def _recipe_overrides(argv: Sequence[str]) -> list[str]:
    """The ``key=value`` overrides of a command line, without hydra's own flags and settings."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in _HYDRA_FLAGS_WITH_VALUE:
            skip = True
        elif a in _HYDRA_FLAGS or a.startswith(tuple(f + "=" for f in _HYDRA_FLAGS_WITH_VALUE)):
            continue
        elif a.startswith(("hydra.", "hydra/", "+hydra", "++hydra")):
            continue
        else:
            out.append(a)
    return out


def cli_config(argv: Sequence[str]) -> Config | None:
    """Checks the command line before the recipe's heavy imports: ``--help`` prints hydra's
    help page (the config groups and every setting) and exits 0; a bad setting, task (:func:`check_task`) or run folder
    (:func:`check_run_folder`) prints one line naming it and exits 2, before hydra makes the
    run folder. Returns the run's config, or ``None`` for a ``--multirun`` (each job's values
    are checked when it starts)."""
    if any(a in ("-h", "--help") for a in argv):
        sys.argv = [sys.argv[0], *argv]
        hydra_app(lambda composed: None)()  # prints the help page and exits, as the recipe's app would
        raise SystemExit(0)
    overrides = _recipe_overrides(argv)
    # on the command line a repeated key is a slip; programmatic callers (the tests) may
    # override an earlier value with a later one
    keys = [a.split("=", 1)[0] for a in overrides if "=" in a]
    repeated = sorted({k for k in keys if keys.count(k) > 1})
    try:
        if repeated:
            raise ValueError(f"{', '.join(repeated)} given more than once; give each setting once.")
        if any(a in ("-m", "--multirun") for a in argv):
            _check_keys(overrides)  # values may be sweeps (seed=0,1,2)
            return None
        cfg = parse_config(overrides)
        if any(a in _HYDRA_FLAGS_THAT_DO_NOT_RUN or a.startswith("--cfg=") for a in argv):
            return cfg  # hydra prints something and exits: no task is made, no folder written
        check_task(cfg.task, cfg.goal_distribution)
        if (folder := _run_folder(cfg, argv)) is not None:
            check_run_folder(cfg, folder, overrides)
        return cfg
    except ValueError as err:
        exit_with_error(err)


# --------------------------------------------------------------------------- the command line's task and run folder
# What cli_config checks beyond the settings, before torch is imported and before hydra makes
# the run folder: the task (the registry resolves it when the run starts) and the run folder.

#: The entries of a goal env's ``Dict`` observation.
GOAL_ENV_KEYS = ("observation", "achieved_goal", "desired_goal")
#: How many differing settings a refused resume lists before it counts the rest.
MAX_LISTED_DIFFERENCES = 5


def _gymnasium(env_id: str):
    """gymnasium (``None`` when it is not installed), with gymnasium-robotics' envs registered
    unless gymnasium registers ``env_id`` itself: the registry's ``robotics_gym``, whose module
    imports torch; its note on stderr about envs the package never makes is dropped likewise."""
    try:
        import gymnasium
    except ImportError:
        return None
    if env_id not in gymnasium.registry:
        try:
            import farama_notifications

            farama_notifications.notifications.pop("gymnasium_robotics", None)
        except ImportError:
            pass
        try:
            import gymnasium_robotics

            gymnasium.register_envs(gymnasium_robotics)
        except (ImportError, gymnasium.error.DependencyNotInstalled):
            pass
    return gymnasium


def _check_goal_env(gymnasium, env_id: str) -> None:
    """Makes the env once: a registry entry names its class, not its observation space."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the env checker's notes: the run's own env repeats them
        try:
            env = gymnasium.make(env_id)
        except Exception as err:  # noqa: BLE001 - whatever stops the env, the run cannot start
            raise ValueError(f"task={env_id} cannot be made: {type(err).__name__}: {err}") from err
    try:
        space = env.observation_space
    finally:
        env.close()
    if not set(GOAL_ENV_KEYS) <= set(getattr(space, "spaces", None) or {}):
        shape = f" of shape {space.shape}" if getattr(space, "shape", None) else ""
        raise ValueError(
            f"task={env_id} is not a goal env: it observes a {type(space).__name__}{shape}, "
            f"not a Dict of {', '.join(GOAL_ENV_KEYS)}."
        )


def check_task(task: str, goal_distribution: str) -> None:
    """Raises ``ValueError`` unless the task registry can make ``task`` with ``goal_distribution``.

    Resolved as ``torchrl_herdt.envs.get_task`` resolves it: a registered task or gymnasium id
    (:data:`~recipes.task_facts.BUILTIN_TASKS`), else any gymnasium goal env id, whose env is made once to read its
    observation space (its registry entry names the env's class, not what it observes). Not
    part of :func:`validate_config`: a program may train a task it registered itself.
    """
    facts = builtin_task(task)
    if facts is not None:
        gym_id, offered = facts.gym_id, facts.goal_distributions
        if (
            goal_distribution in offered
            and gym_id is not None
            and any(importlib.util.find_spec(m) is None for m in ("gymnasium", "gymnasium_robotics", "mujoco"))
        ):
            raise ValueError(f"task={task} needs gymnasium-robotics and MuJoCo: pip install -e '.[fetch]'.")
    else:
        gymnasium = _gymnasium(task)
        if gymnasium is None or task not in gymnasium.registry:
            # a registered name before the gymnasium ids (FetchPush rather than FetchPush-v4 too)
            close = difflib.get_close_matches(task, list(BUILTIN_TASKS), n=3) or difflib.get_close_matches(
                task, list(gymnasium.registry if gymnasium else ()), n=3
            )
            hint = f" (did you mean {_either(close)}?)" if close else ""
            raise ValueError(
                f"unknown task {task!r}{hint}: neither a registered task ({', '.join(BUILTIN_TASKS)}) nor a gymnasium env id."
            )
        _check_goal_env(gymnasium, task)
        if gymnasium.spec(task).max_episode_steps is None:
            raise ValueError(f"task={task} sets no max_episode_steps, which the run's episode length is read from.")
        offered = ("standard",)
    if goal_distribution not in offered:
        raise ValueError(f"{task} offers the goal distributions {list(offered)}, not {goal_distribution!r}.")


def _check_folder_usable(folder: Path) -> None:
    """Raises ``ValueError`` unless the run can write in ``folder`` or make it; makes nothing."""
    try:
        if folder.exists() and not folder.is_dir():
            raise ValueError(f"out_dir {folder} is a file, not a folder; pick another out_dir.")
        existing = folder
        while not existing.exists():
            existing = existing.parent
    except OSError as err:
        raise ValueError(
            f"out_dir {folder} cannot be used: {err.strerror} ({err.filename}); pick another out_dir."
        ) from err
    if not existing.is_dir():
        raise ValueError(f"out_dir {folder} cannot be made: {existing} is a file, not a folder; pick another out_dir.")
    if existing == folder:  # the run's own folder: left untouched
        if not os.access(folder, os.W_OK | os.X_OK):
            raise ValueError(f"out_dir {folder} cannot be written; pick another out_dir.")
        return
    # where the folder is to be made, one is made and removed: os.access says yes to root, and
    # to filesystems such as /proc that make none
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".out_dir-check-", dir=existing))
    except OSError as err:
        raise ValueError(
            f"out_dir {folder} cannot be made: no folder can be made in {existing} ({err.strerror}); pick another out_dir."
        ) from err


def _check_checkpoint_intact(path: Path) -> None:
    """Raises ``ValueError`` for a checkpoint that is empty or cut short (a zip archive, as
    ``torch.save`` writes it, without its end); the reading itself, and its errors, are
    ``torchrl_herdt.checkpoint.load_checkpoint``'s."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        truncated = f.read(4) == b"PK\x03\x04" and not zipfile.is_zipfile(f)
    if size and not truncated:
        return
    damage = "is empty" if not size else f"is corrupt: truncated to {size} bytes (the end of its archive is missing)"
    raise ValueError(
        f"checkpoint {path} {damage}; no earlier checkpoint is kept to resume from: "
        "restore this file from a copy, or start the run over in another out_dir."
    )


def _describe_difference(key: str, kind: str, old: Any, new: Any) -> str:
    if kind == "removed":
        return f"{key} (no longer a setting; the run has {old!r})"
    if kind == "added":
        return f"{key} (the run predates it: default {old!r}; this command {new!r})"
    return f"{key} (the run has {old!r}, this command {new!r})"


def compositions_explaining(saved: dict[str, Any], overrides: Sequence[str]) -> list[tuple[str | None, str | None]]:
    """The ``(preset, settings)`` choices under which the command line's other overrides
    compose a config that resumes the run recorded in ``saved``: ``preset`` ``None`` for no
    preset, ``settings`` ``None`` for the command line's own (else ``"plain"``).

    Only the presets of the run's task are composed (unless the command line sets the task),
    and ``settings=plain`` only for a run with the plain settings: a refusal stays fast.

    Args:
        saved (dict): the run's recorded config (its ``config.yaml``).
        overrides (sequence of str): the command line's ``key=value`` and ``group=option`` overrides.
    """
    others = [a for a in overrides if not a.startswith(("preset=", "settings="))]
    given = [a for a in overrides if a.startswith("settings=")][-1:]
    sets_task = any(a.split("=", 1)[0].lstrip("+") == "task" for a in others)
    presets = [p for p in group_options("preset") if sets_task or preset_task(p) == saved.get("task")]
    plain = all(str(saved.get(key)) == str(getattr(Config, key)) for key in AUTHORS_SETTINGS)
    found = []
    for preset in (None, *presets):
        for settings in (None, "plain") if plain else (None,):
            chosen = [f"preset={preset}"] if preset else []
            chosen += [f"settings={settings}"] if settings else given
            if not _setting_differences(saved, parse_config([*others, *chosen])):
                found.append((preset, settings))
    return found


def _resume_advice(explaining: list[tuple[str | None, str | None]], given: str | None) -> str:
    """What a refused resume says to change (``given``: the command line's preset), the fewest
    changes first: the settings alone, then the preset alone, then both."""
    preset, settings = min(explaining, key=lambda c: (c[0] != given, c[1] is not None))
    add_settings = f"add settings={settings}" if settings else ""
    if preset == given:
        return f"the run was made with settings={settings}; {add_settings}"
    if preset is None:
        made = "without a preset" + (f", with settings={settings}" if settings else "")
        return f"the run was made {made}; drop preset={given}" + (f" and {add_settings}" if settings else "")
    extra = f" settings={settings}" if settings else ""
    named = " or ".join(f"preset={p}{extra}" for p, s in explaining if s == settings and p not in (given, None))
    return f"the run was made with {named}; " + (f"use it instead of preset={given}" if given else f"add {named}")


def _check_same_run(cfg: Config, folder: Path, overrides: Sequence[str]) -> None:
    """Compares the command line with the run's ``config.yaml``, as ``recipes/train.py`` compares
    it with the checkpoint (which stays the judge: a missing or unreadable record is left to it)."""
    try:
        saved = OmegaConf.to_container(OmegaConf.load(folder / "config.yaml"))
    except Exception:  # noqa: BLE001 - no record to compare with
        return
    if not isinstance(saved, dict) or not (diffs := _setting_differences(saved, cfg)):
        return
    shown = diffs if len(diffs) <= MAX_LISTED_DIFFERENCES else diffs[: MAX_LISTED_DIFFERENCES - 1]
    listed = ", ".join(_describe_difference(*d) for d in shown)
    if len(shown) < len(diffs):
        listed += f" and {len(diffs) - len(shown)} more"
    given = next((a.split("=", 1)[1] for a in reversed(overrides) if a.startswith("preset=")), None)
    explaining = compositions_explaining(saved, overrides)
    advice = _resume_advice(explaining, given) if explaining else f"use the settings of {folder / 'config.yaml'}"
    advice += " to resume it" if explaining else " to resume it, or pick another out_dir"
    raise ValueError(f"{folder} holds a run made with other settings: {listed}; {advice}.")


def _run_folder(cfg: Config, argv: Sequence[str]) -> Path | None:
    """The folder hydra will make for a single run: ``hydra.run.dir`` if the command line sets
    it, else ``out_dir`` or the default; ``None`` when it is an interpolation hydra resolves."""
    given = [a.split("=", 1)[1] for a in argv if a.lstrip("+").startswith("hydra.run.dir=")]
    folder = given[-1] if given else cfg.out_dir or default_out_dir(cfg)
    return None if "${" in folder else Path(folder)


def check_run_folder(cfg: Config, folder: Path, overrides: Sequence[str] = ()) -> None:
    """Raises ``ValueError`` unless the run ``cfg`` asks for can start or resume in ``folder``,
    making nothing: the folder can be written (or made); a resume has a checkpoint, intact,
    of a run the command line's settings continue (``overrides``: its ``key=value`` settings,
    for the preset a refusal suggests); a new run does not overwrite one.
    """
    _check_folder_usable(folder)
    checkpoint = folder / "checkpoint.pt"
    if not checkpoint.exists():
        if cfg.resume is True:
            raise ValueError(
                f"resume=true: {folder} holds no checkpoint to continue; use resume=auto to start the run there "
                "(and continue it whenever it is started again)."
            )
        return
    if cfg.resume is False:
        raise ValueError(f"{folder} already holds a run; pass resume=true to continue it or pick another out_dir.")
    _check_checkpoint_intact(checkpoint)
    _check_same_run(cfg, folder, overrides)
