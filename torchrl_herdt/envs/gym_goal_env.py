"""A lean TorchRL env around one gymnasium goal env (dict observation, ``is_success`` info)."""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


class GymGoalEnv(EnvBase):
    """One gymnasium goal env as a TorchRL env, with float32 goal keys and ``is_success``.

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

    Args:
        env (gymnasium.Env): a goal env whose observation space is a ``Dict`` with the three
            goal keys.

    Keyword Args:
        success_key (str, optional): the info entry that holds success. Defaults to
            ``"is_success"``.
        success_threshold (float, optional): the goal distance of success, used where the
            info has no ``success_key``. Defaults to ``None`` (the info must have it).
        device (torch.device or str, optional): device of the output tensors (the simulation
            runs on the CPU). Defaults to ``"cpu"``.

    Raises:
        TypeError: if ``env``'s observation space lacks a goal key.
        ValueError: if ``success_threshold`` is not positive.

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
        super().__init__(device=device, batch_size=())
        self._env = env
        self.success_key = success_key
        self.success_threshold = None if success_threshold is None else float(success_threshold)
        self.observation_spec = Composite(
            **{k: Unbounded(space[k].shape, dtype=torch.float32, device=self.device) for k in GOAL_KEYS},
            is_success=Unbounded((), dtype=torch.float32, device=self.device),
            device=self.device,
        )
        act = env.action_space
        self.action_spec = Bounded(
            torch.as_tensor(act.low, dtype=torch.float32),
            torch.as_tensor(act.high, dtype=torch.float32),
            act.shape,
            dtype=torch.float32,
            device=self.device,
        )
        self.reward_spec = Unbounded((1,), dtype=torch.float32, device=self.device)
        flag = Categorical(2, (1,), dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), device=self.device)

    @property
    def gym_env(self):
        """The wrapped gymnasium env."""
        return self._env

    def _out(self, obs: dict, success: float, terminated: bool, truncated: bool) -> dict:
        # one float32 cast per key on the numpy side, then a zero-copy view
        out = {k: torch.from_numpy(np.asarray(obs[k], dtype=np.float32)) for k in GOAL_KEYS}
        out["is_success"] = torch.tensor(float(success))
        out["terminated"] = torch.tensor([bool(terminated)])
        out["truncated"] = torch.tensor([bool(truncated)])
        out["done"] = torch.tensor([bool(terminated) or bool(truncated)])
        return out

    def _success(self, obs: dict, info: dict, *, first: bool) -> float:
        success = info.get(self.success_key)
        if success is not None:
            return float(success)
        if self.success_threshold is not None:
            distance = np.linalg.norm(np.asarray(obs["achieved_goal"]) - np.asarray(obs["desired_goal"]), axis=-1)
            return float(distance <= self.success_threshold)
        if first:  # a reset's info rarely reports success; nothing has happened yet
            return 0.0
        raise KeyError(
            f"{self!r}: the step info has no {self.success_key!r} entry (its keys: {sorted(info)}); pass "
            f"success_key= the entry that holds success, or success_threshold= the goal distance of success."
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs, info = self._env.reset()
        return TensorDict(
            self._out(obs, self._success(obs, info, first=True), False, False), batch_size=(), device=self.device
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action").detach().cpu().numpy()
        obs, reward, terminated, truncated, info = self._env.step(action)
        out = self._out(obs, self._success(obs, info, first=False), terminated, truncated)
        out["reward"] = torch.tensor([float(reward)])
        return TensorDict(out, batch_size=(), device=self.device)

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
