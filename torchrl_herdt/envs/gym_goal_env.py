"""A lean TorchRL env around one gymnasium goal env (dict observation, ``is_success`` info)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class GymGoalEnv(EnvBase):
    """A gymnasium goal env (or a vector env of its copies) as a TorchRL env, float32 goals and ``is_success``.

    What :class:`~torchrl.envs.GymEnv` plus an info reader and
    :class:`~torchrl.envs.DoubleToFloat` give for a goal env, written for this one kind of
    env so that a step costs little more than the simulator: the dict observation's
    ``"observation"``, ``"achieved_goal"`` and ``"desired_goal"`` arrive as float32 tensors,
    ``info["is_success"]`` as a float32 scalar ``"is_success"``, the reward with shape
    ``[1]``, and ``done`` / ``terminated`` / ``truncated`` as in TorchRL's gym wrappers.
    Seeding follows ``GymEnv``: ``set_seed(s)`` resets the simulator with ``seed=s`` and
    later resets draw from that stream, so both wrappers produce the same episodes.

    Success comes from the step info's ``success_key`` (gymnasium-robotics' Fetch tasks write
    ``"is_success"``, its mazes ``"success"``). Where the info has no such entry, it is
    computed from the goals, ``||achieved_goal - desired_goal|| <= success_threshold``, when a
    threshold is given; otherwise the step fails with a ``KeyError`` that names the info's
    keys: a missing entry never reads as a silent 0. Before the first step (the reset) an info
    without the entry gives the goals' success when a threshold is given, else 0.

    A gymnasium ``VectorEnv`` of ``N`` copies (auto-reset off: TorchRL resets finished copies,
    through the ``_reset`` mask) gives an env of batch ``[N]``, the entries ``[N, ...]``: its
    stacked arrays are read with one cast per key, as one env's are, so a step's conversion
    does not grow with ``N``. It gives the episodes of :class:`~torchrl.envs.GymWrapper` with
    an info reader and :class:`~torchrl.envs.DoubleToFloat` around the same vector env.

    Args:
        env (gymnasium.Env or gymnasium.vector.VectorEnv): a goal env whose observation space
            is a ``Dict`` with the three goal keys, or a vector env of such envs built with
            ``autoreset_mode=AutoresetMode.DISABLED``.

    Keyword Args:
        success_key (str, optional): the info entry that holds success. Defaults to
            ``"is_success"``.
        success_threshold (float, optional): the goal distance of success, used where the
            info has no ``success_key``. Defaults to ``None`` (the info must have it).
        device (torch.device or str, optional): device of the output tensors (the simulation
            runs on the CPU). Defaults to ``"cpu"``.

    Raises:
        TypeError: if ``env``'s observation space lacks a goal key.
        ValueError: if ``success_threshold`` is not positive, or a vector env resets its
            copies itself (an auto-reset mode other than ``DISABLED``).

    Examples:
        >>> import gymnasium as gym, gymnasium_robotics
        >>> from torchrl.envs.utils import check_env_specs
        >>> gym.register_envs(gymnasium_robotics)
        >>> env = GymGoalEnv(gym.make("FetchReach-v4"))
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "desired_goal"].dtype
        torch.float32
        >>> maze = GymGoalEnv(gym.make("PointMaze_UMaze-v3"), success_key="success")
        >>> maze.rollout(3)["next", "is_success"].shape
        torch.Size([3])
        >>> vector = gym.vector.SyncVectorEnv(
        ...     [lambda: gym.make("FetchReach-v4")] * 4, autoreset_mode=gym.vector.AutoresetMode.DISABLED
        ... )
        >>> GymGoalEnv(vector).rollout(3)["next", "observation"].shape
        torch.Size([4, 3, 10])
    """

    def __init__(
        self,
        env,
        *,
        success_key: str = "is_success",
        success_threshold: float | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        if success_threshold is not None and not success_threshold > 0:
            raise ValueError(f"success_threshold must be positive, got {success_threshold!r}.")
        space = getattr(env, "observation_space", None)
        keys = set(getattr(space, "spaces", {}) or {})
        if not set(GOAL_KEYS) <= keys:
            raise TypeError(
                f"GymGoalEnv needs a goal env: a Dict observation space with keys {list(GOAL_KEYS)}; got {space!r}."
            )
        # a gymnasium VectorEnv (auto-reset off) of N copies: one TorchRL env of batch [N]
        num_envs = getattr(env, "num_envs", None) if hasattr(env, "single_observation_space") else None
        if num_envs is not None:
            autoreset = getattr(env, "autoreset_mode", None)
            if autoreset is not None and getattr(autoreset, "name", "DISABLED") != "DISABLED":
                raise ValueError(
                    f"GymGoalEnv resets finished copies itself: build the vector env with "
                    f"autoreset_mode=AutoresetMode.DISABLED, got {autoreset}."
                )
            space = env.single_observation_space
        batch = () if num_envs is None else (num_envs,)
        super().__init__(device=device, batch_size=batch)
        self._env = env
        self.success_key = success_key
        self.success_threshold = None if success_threshold is None else float(success_threshold)
        self.observation_spec = Composite(
            **{k: Unbounded((*batch, *space[k].shape), dtype=torch.float32, device=self.device) for k in GOAL_KEYS},
            is_success=Unbounded(batch, dtype=torch.float32, device=self.device),
            shape=batch,
            device=self.device,
        )
        act = env.action_space  # a VectorEnv's is already batched [N, A]
        self.action_spec = Bounded(
            torch.as_tensor(act.low, dtype=torch.float32),
            torch.as_tensor(act.high, dtype=torch.float32),
            act.shape,
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded((*batch, 1), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (*batch, 1), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(
            done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=batch, device=self.device
        )

    @property
    def gym_env(self):
        """The wrapped gymnasium env."""
        return self._env

    def _out(self, obs: dict, success: np.ndarray | float, terminated, truncated) -> dict:
        # one float32 cast per key on the numpy side (a VectorEnv's obs are already stacked
        # [N, d]), then zero-copy views: no per-copy Python work
        out = {k: torch.from_numpy(np.asarray(obs[k], dtype=np.float32)) for k in GOAL_KEYS}
        out["is_success"] = torch.from_numpy(np.asarray(success, dtype=np.float32))
        # [*B] flags -> [*B, 1], copied: three arrays of their own, none the vector env's buffer
        # (a transform may write one in place)
        terminated = np.array(terminated, dtype=bool)[..., None]
        truncated = np.array(truncated, dtype=bool)[..., None]
        out["terminated"] = torch.from_numpy(terminated)
        out["truncated"] = torch.from_numpy(truncated)
        out["done"] = torch.from_numpy(terminated | truncated)
        return out

    def _success(self, obs: dict, info: dict, *, first: bool) -> np.ndarray | float:
        success = info.get(self.success_key)
        if success is not None:
            return success
        if self.success_threshold is not None:
            distance = np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"]), axis=-1)
            return distance <= self.success_threshold
        if first:  # a reset's info rarely reports success; nothing has happened yet
            return np.zeros(self.batch_size, dtype=np.float32)
        raise KeyError(
            f"{self!r}: the step info has no {self.success_key!r} entry (its keys: {sorted(info)}); pass "
            f"success_key= the entry that holds success, or success_threshold= the goal distance of success."
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        reset_mask = None if tensordict is None or not self.batch_size else tensordict.get("_reset", None)
        if reset_mask is not None:
            # the vector env resets the masked copies only (the others keep their state and
            # report their current observation), as TorchRL's GymWrapper asks it to
            kwargs.setdefault("options", {})["reset_mask"] = reset_mask.reshape(self.batch_size).cpu().numpy()
        obs, info = self._env.reset(**kwargs)
        # a VectorEnv reports the reset copies' info only (zeros for the others), as GymWrapper reads it
        not_done = np.zeros(self.batch_size, dtype=bool)
        out = self._out(obs, self._success(obs, info, first=True), not_done, not_done)
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self._env.step(action)
        out = self._out(obs, self._success(obs, info, first=False), terminated, truncated)
        out["reward"] = torch.from_numpy(np.asarray(reward, dtype=np.float32).reshape(*self.batch_size, 1))
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # EnvBase.step's completion reshapes the reward to its spec and adds missing done keys:
        # _step writes the reward as [*B, 1] and all three flags as [*B, 1], so there is nothing
        # to complete on a step (its spec type checks still run with run_type_checks=True)
        if self.run_type_checks:
            return super()._step_proc_data(next_tensordict_out)
        return next_tensordict_out

    def _set_seed(self, seed: int | None) -> None:
        # as GymEnv does: a seeded reset starts the simulator's random stream
        self._env.reset(seed=seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._env.close()
        super().close(raise_if_closed=raise_if_closed)

    def __repr__(self) -> str:
        env = self._env.spec.id if self._env.spec else self._env
        threshold = f", success_threshold={self.success_threshold}" if self.success_threshold is not None else ""
        return f"{type(self).__name__}(env={env}, success_key={self.success_key!r}{threshold}, device={self.device})"
