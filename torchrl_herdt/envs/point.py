"""A batched, pure-torch point-mass goal environment with the Fetch goal keys."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_herdt.goals import SparseGoalReward

__all__ = ["PointGoalEnv"]

_Bound = float | Sequence[float] | torch.Tensor | None


class PointGoalEnv(EnvBase):
    """A point mass in a box that must reach a goal, with the keys of the Fetch goal envs.

    The position ``p`` lives in the box ``[low, high]^goal_dim``. An action ``a`` in
    ``[-1, 1]^goal_dim`` moves it to ``clip(p + max_step * a, low, high)``. The achieved goal
    is the position; the reward is the sparse goal reward of paper Eq. 1 (``0`` within
    ``threshold`` of the desired goal, ``-1`` elsewhere, see
    :class:`~torchrl_herdt.goals.SparseGoalReward`). Episodes are truncated after
    ``episode_length`` steps and never terminate, like the Fetch tasks. Every operation is
    vectorised over ``batch_size``, so thousands of envs step in one call.

    The desired goal used for the reward is read from the input tensordict at each step
    (falling back to the goal drawn at reset), so a transform that rewrites
    ``"desired_goal"`` at reset (e.g. a curriculum) gets rewards and successes computed
    against its own goal.

    Keys (all ``float32`` but the done flags):

    - ``"observation"`` ``[*B, 2 * goal_dim]``: the position then the last displacement
      (``new_position - old_position``, in box units per step; zero after a reset);
    - ``"achieved_goal"`` ``[*B, goal_dim]``: the position;
    - ``"desired_goal"`` ``[*B, goal_dim]``: the goal;
    - ``"is_success"`` ``[*B]`` (shape ``()`` per env, as the Fetch env's info entry);
    - ``("next", "reward")`` ``[*B, 1]``;
    - ``"done"`` / ``"terminated"`` / ``"truncated"`` ``[*B, 1]`` bool.

    Args:
        goal_dim (int, optional): dimension of the box (and of goals and actions).
            Defaults to ``2``.

    Keyword Args:
        episode_length (int, optional): steps before ``truncated`` is set. Defaults to ``50``.
        max_step (float, optional): displacement of a full-scale action. Defaults to ``0.05``.
        low (float, optional): lower bound of the box in every dimension. Defaults to ``-1.0``.
        high (float, optional): upper bound of the box in every dimension. Defaults to ``1.0``.
        threshold (float, optional): success distance of the sparse reward. Defaults to ``0.05``.
        start_low (float or sequence of float, optional): lower corner of the uniform
            start distribution (a scalar or ``goal_dim`` values inside the box). Defaults to
            ``low``.
        start_high (float or sequence of float, optional): upper corner of the start
            distribution. Defaults to ``high``.
        goal_low (float or sequence of float, optional): lower corner of the uniform goal
            distribution. Defaults to ``low``.
        goal_high (float or sequence of float, optional): upper corner of the goal
            distribution. Defaults to ``high``.
        batch_size (torch.Size or sequence of int, optional): batch shape of the env.
            Defaults to ``()``.
        device (torch.device, optional): device of the tensors. Defaults to the CPU.
        seed (int, optional): seed of the env's own generator (see :meth:`set_seed`). If
            ``None``, a seed is drawn from torch's global generator.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = PointGoalEnv(batch_size=(4,), seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(50)
        >>> td["next", "reward"].shape, td["next", "truncated"][:, -1].all().item()
        (torch.Size([4, 50, 1]), True)
        >>> # goals far from starts: start in the lower-left corner, goals in the upper right
        >>> far = PointGoalEnv(start_low=-1.0, start_high=-0.8, goal_low=0.8, goal_high=1.0, seed=0)
        >>> td = far.reset()
        >>> bool((td["desired_goal"] - td["achieved_goal"]).norm() > 2.0)
        True
    """

    def __init__(
        self,
        goal_dim: int = 2,
        *,
        episode_length: int = 50,
        max_step: float = 0.05,
        low: float = -1.0,
        high: float = 1.0,
        threshold: float = 0.05,
        start_low: _Bound = None,
        start_high: _Bound = None,
        goal_low: _Bound = None,
        goal_high: _Bound = None,
        batch_size: torch.Size | Sequence[int] = (),
        device: torch.device | str | None = None,
        seed: int | None = None,
    ) -> None:
        if isinstance(goal_dim, bool) or not isinstance(goal_dim, int) or goal_dim < 1:
            raise ValueError(f"goal_dim must be a positive int, got {goal_dim!r}.")
        if isinstance(episode_length, bool) or not isinstance(episode_length, int) or episode_length < 1:
            raise ValueError(f"episode_length must be a positive int, got {episode_length!r}.")
        max_step = float(max_step)
        if not max_step > 0:
            raise ValueError(f"max_step must be positive, got {max_step}.")
        low, high = float(low), float(high)
        if not low < high:
            raise ValueError(f"low must be smaller than high, got low={low}, high={high}.")
        threshold = float(threshold)
        if not threshold > 0:
            raise ValueError(f"threshold must be positive, got {threshold}.")
        batch_size = torch.Size(batch_size)
        device = torch.device("cpu") if device is None else torch.device(device)
        super().__init__(device=device, batch_size=batch_size)

        self.goal_dim = goal_dim
        self.episode_length = episode_length
        self.max_step = max_step
        self.low = low
        self.high = high
        self.threshold = threshold
        self.reward_fn = SparseGoalReward(threshold)

        s_low, s_high = self._region("start", start_low, start_high)
        g_low, g_high = self._region("goal", goal_low, goal_high)
        self.register_buffer("start_low", s_low.to(device))
        self.register_buffer("start_high", s_high.to(device))
        self.register_buffer("goal_low", g_low.to(device))
        self.register_buffer("goal_high", g_high.to(device))
        # Dynamic state: one row per env in the batch.
        zeros = torch.zeros(*batch_size, goal_dim, device=device)
        self.register_buffer("_position", zeros.clone())
        self.register_buffer("_velocity", zeros.clone())
        self.register_buffer("_goal", zeros.clone())
        self.register_buffer("_step_count", torch.zeros(*batch_size, 1, dtype=torch.int64, device=device))
        self._make_specs()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    def _region(self, name: str, lo: _Bound, hi: _Bound) -> tuple[torch.Tensor, torch.Tensor]:
        lo_t = self._as_corner(f"{name}_low", self.low if lo is None else lo)
        hi_t = self._as_corner(f"{name}_high", self.high if hi is None else hi)
        if (lo_t > hi_t).any():
            raise ValueError(
                f"{name}_low must not exceed {name}_high, got {name}_low={lo_t.tolist()} and "
                f"{name}_high={hi_t.tolist()}."
            )
        return lo_t, hi_t

    def _as_corner(self, name: str, value) -> torch.Tensor:
        corner = torch.as_tensor(value, dtype=torch.float32).detach().cpu()
        if corner.ndim == 0:
            corner = corner.expand(self.goal_dim)
        if corner.shape != (self.goal_dim,):
            raise ValueError(
                f"{name} must be a scalar or have goal_dim={self.goal_dim} values, got shape {tuple(corner.shape)}."
            )
        if not torch.isfinite(corner).all() or (corner < self.low).any() or (corner > self.high).any():
            raise ValueError(
                f"{name}={corner.tolist()} must lie inside the box [low, high] = [{self.low}, {self.high}]."
            )
        return corner.clone()

    def _make_specs(self) -> None:
        shape = self.batch_size
        dim = self.goal_dim
        device = self.device
        box = dict(low=self.low, high=self.high, dtype=torch.float32, device=device)
        obs_low = torch.cat([torch.full((dim,), self.low), torch.full((dim,), -(self.high - self.low))]).expand(
            *shape, 2 * dim
        )
        obs_high = torch.cat([torch.full((dim,), self.high), torch.full((dim,), self.high - self.low)]).expand(
            *shape, 2 * dim
        )
        self.observation_spec = Composite(
            observation=Bounded(low=obs_low.clone(), high=obs_high.clone(), dtype=torch.float32, device=device),
            achieved_goal=Bounded(shape=(*shape, dim), **box),
            desired_goal=Bounded(shape=(*shape, dim), **box),
            is_success=Unbounded(shape=shape, dtype=torch.float32, device=device),
            shape=shape,
            device=device,
        )
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(*shape, dim), dtype=torch.float32, device=device)
        self.reward_spec = Unbounded(shape=(*shape, 1), dtype=torch.float32, device=device)
        self.done_spec = Composite(
            done=Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device),
            terminated=Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device),
            truncated=Categorical(2, shape=(*shape, 1), dtype=torch.bool, device=device),
            shape=shape,
            device=device,
        )

    def _set_seed(self, seed: int | None) -> None:
        # Sampling happens on the CPU generator (only at reset), so seeding is device-agnostic.
        rng = torch.Generator()
        if seed is None:
            rng.seed()
        else:
            rng.manual_seed(int(seed))
        self.rng = rng

    def _uniform(self, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
        u = torch.rand(*self.batch_size, self.goal_dim, generator=self.rng)
        u = u.to(lo.device, non_blocking=True)
        return lo + (hi - lo) * u

    def _output(self, state: dict, success: torch.Tensor, reward: torch.Tensor | None) -> TensorDictBase:
        # State tensors are replaced, never written in place, once emitted: the returned
        # tensordict can share them without copies.
        position = state["_position"]
        truncated = state["_step_count"] >= self.episode_length
        out = {
            "observation": torch.cat([position, state["_velocity"]], dim=-1),
            "achieved_goal": position,
            "desired_goal": state["_goal"],
            "is_success": success.to(torch.float32),
            "done": truncated,
            "terminated": torch.zeros_like(truncated),
            "truncated": truncated.clone(),
        }
        if reward is not None:
            out["reward"] = reward
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        state = self._buffers
        start = self._uniform(state["start_low"], state["start_high"])
        goal = self._uniform(state["goal_low"], state["goal_high"])
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            state["_position"] = start
            state["_goal"] = goal
            state["_velocity"] = torch.zeros_like(start)
            state["_step_count"] = torch.zeros_like(state["_step_count"])
        else:
            # A partial reset redraws only the flagged envs; the others keep their state.
            mask = reset.reshape(*self.batch_size, 1).to(start.device)
            state["_position"] = torch.where(mask, start, state["_position"])
            state["_goal"] = torch.where(mask, goal, state["_goal"])
            state["_velocity"] = state["_velocity"].masked_fill(mask, 0.0)
            state["_step_count"] = state["_step_count"].masked_fill(mask, 0)
        return self._output(state, self.reward_fn.success(state["_position"], state["_goal"]), None)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        # The buffers are read and replaced through the module's buffer dict: this is the hot
        # path and nn.Module attribute access costs several microseconds per call.
        state = self._buffers
        goal = tensordict.get("desired_goal", None)
        if goal is not None:
            state["_goal"] = goal
        old = state["_position"]
        action = tensordict.get("action").clamp(-1.0, 1.0)
        position = torch.add(old, action, alpha=self.max_step).clamp_(self.low, self.high)
        state["_position"] = position
        state["_velocity"] = position - old
        state["_step_count"] = state["_step_count"] + 1
        # One distance serves reward and success: SparseGoalReward's reward is
        # success - 1 (0 on success, -1 elsewhere).
        success = self.reward_fn.success(position, state["_goal"])
        reward = success.to(torch.float32).sub_(1.0).unsqueeze_(-1)
        return self._output(state, success, reward)

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(goal_dim={self.goal_dim}, "
            f"episode_length={self.episode_length}, max_step={self.max_step}, "
            f"low={self.low}, high={self.high}, threshold={self.threshold}, "
            f"start_low={self.start_low.tolist()}, start_high={self.start_high.tolist()}, "
            f"goal_low={self.goal_low.tolist()}, goal_high={self.goal_high.tolist()}, "
            f"batch_size={self.batch_size}, device={self.device})"
        )
