"""Running mean/std normalisers kept inside the actor and critic (HER-paper style)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey
from torch import nn

__all__ = ["RunningNormalizer", "GoalObservationNormalizer"]


def _as_shape(shape: int | Sequence[int]) -> torch.Size:
    if isinstance(shape, int):
        shape = (shape,)
    shape = torch.Size(shape)
    if any(s <= 0 for s in shape):
        raise ValueError(f"shape must have positive dimensions, got {tuple(shape)}.")
    return shape


class RunningNormalizer(nn.Module):
    """Normalises a feature with running mean and standard deviation, then clips.

    ``forward(x)`` returns ``clamp((x - loc) / scale, -clip, clip)``, where ``loc`` is the
    running mean and ``scale = sqrt(max(var, eps ** 2))`` the running (population) standard
    deviation of every sample passed to :meth:`update`. Before the first update ``loc = 0``
    and ``scale = 1``. The statistics are buffers (they move with ``.to()``, are saved in
    ``state_dict`` and are never touched by gradients): ``count``, ``running_mean`` and
    ``running_m2`` (float64, merged with Chan's parallel Welford update, so any batch size
    and any number of updates give the exact pooled statistics), and the ``loc`` / ``scale``
    used in ``forward`` (in ``dtype``), refreshed by :meth:`update`. Buffer shapes never
    change, so collector weight synchronisation (an in-place copy) works.

    Args:
        shape (int or sequence of int): the feature shape (the trailing dims of the inputs).

    Keyword Args:
        eps (float, optional): lower bound on the standard deviation. Defaults to ``1e-2``
            (the HER baselines value).
        clip (float, optional): the normalised value is clipped to ``[-clip, clip]``.
            Defaults to ``5.0``.
        dtype (torch.dtype, optional): dtype of ``loc`` / ``scale`` and of the output.
            Defaults to ``torch.float32``.
        device (torch.device, optional): where the buffers live. Defaults to ``None``
            (the default device).

    Examples:
        >>> import torch
        >>> norm = RunningNormalizer(3)
        >>> norm.update(torch.randn(100, 3) * 2 + 1)
        >>> norm(torch.zeros(4, 3)).shape
        torch.Size([4, 3])
        >>> bool((norm(torch.full((1, 3), 1e6)) == 5.0).all())
        True
    """

    count: torch.Tensor
    running_mean: torch.Tensor
    running_m2: torch.Tensor
    loc: torch.Tensor
    scale: torch.Tensor

    def __init__(
        self,
        shape: int | Sequence[int],
        *,
        eps: float = 1e-2,
        clip: float = 5.0,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        self.shape = _as_shape(shape)
        if not eps > 0:
            raise ValueError(f"eps must be > 0, got {eps}.")
        if not clip > 0:
            raise ValueError(f"clip must be > 0, got {clip}.")
        self.eps = float(eps)
        self.clip = float(clip)
        f64 = {"dtype": torch.float64, "device": device}
        self.register_buffer("count", torch.zeros((), **f64))
        self.register_buffer("running_mean", torch.zeros(self.shape, **f64))
        self.register_buffer("running_m2", torch.zeros(self.shape, **f64))
        self.register_buffer("loc", torch.zeros(self.shape, dtype=dtype, device=device))
        self.register_buffer("scale", torch.ones(self.shape, dtype=dtype, device=device))

    @property
    def variance(self) -> torch.Tensor:
        """The running population variance (float64), zero before any update."""
        return self.running_m2 / self.count.clamp_min(1.0)

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merges a batch of samples of shape ``[*B, *shape]`` into the statistics.

        Args:
            x (torch.Tensor): samples; every leading dim is a batch dim. An empty batch
                leaves the statistics unchanged.
        """
        if not isinstance(x, torch.Tensor):
            raise TypeError(f"update expects a torch.Tensor, got {type(x).__name__}.")
        nd = len(self.shape)
        if x.dim() < nd or x.shape[x.dim() - nd :] != self.shape:
            raise ValueError(
                f"RunningNormalizer of shape {tuple(self.shape)} got samples of shape "
                f"{tuple(x.shape)}: the trailing dims must be {tuple(self.shape)}."
            )
        x = x.detach().reshape(-1, *self.shape).to(self.running_mean)
        n = x.shape[0]
        if n == 0:
            return
        if not bool(torch.isfinite(x).all()):
            raise ValueError("RunningNormalizer.update got non-finite (NaN/inf) samples.")
        batch_mean = x.mean(0)
        batch_m2 = (x - batch_mean).pow(2).sum(0)
        total = self.count + n
        delta = batch_mean - self.running_mean
        self.running_mean.add_(delta * (n / total))
        self.running_m2.add_(batch_m2 + delta.pow(2) * (self.count * n / total))
        self.count.copy_(total)
        self.loc.copy_(self.running_mean)
        self.scale.copy_(self.variance.clamp_min(self.eps**2).sqrt())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Returns ``clamp((x - loc) / scale, -clip, clip)``."""
        return ((x - self.loc) / self.scale).clamp(-self.clip, self.clip)

    @torch.no_grad()
    def beyond_clip(self, x: torch.Tensor) -> torch.Tensor:
        """The entries of ``x`` that :meth:`forward` clips (bool, the shape of ``x``): values
        more than ``clip`` scales from the mean, which the networks cannot tell apart."""
        return ((x - self.loc) / self.scale).abs() > self.clip

    @torch.no_grad()
    def reset_statistics(self) -> None:
        """Forgets every sample: back to ``loc = 0``, ``scale = 1``."""
        self.count.zero_()
        self.running_mean.zero_()
        self.running_m2.zero_()
        self.loc.zero_()
        self.scale.fill_(1.0)

    def extra_repr(self) -> str:
        return f"shape={tuple(self.shape)}, eps={self.eps}, clip={self.clip}, count={int(self.count.item())}"


class GoalObservationNormalizer(nn.Module):
    """One :class:`RunningNormalizer` for observations and one for goals.

    The goal normaliser learns from every goal key (by default both ``desired_goal`` and
    ``achieved_goal``: relabelled goals are achieved goals, so both inform its statistics)
    and is applied to the goal the networks read. It is meant to be shared by the actor
    and the critic (see :func:`~torchrl_herdt.modules.actor_critic.make_ddpg_actor_critic`)
    so that normalisation happens inside the model and relabelled goals stay raw in the
    replay buffer.

    Args:
        observation_dim (int): size of the observation vector.
        goal_dim (int): size of a goal vector.

    Keyword Args:
        eps (float, optional): lower bound on the standard deviations. Defaults to ``1e-2``.
        clip (float, optional): clip range after normalising. Defaults to ``5.0``.
        observation_key (NestedKey, optional): key read by :meth:`update`.
            Defaults to ``"observation"``.
        goal_keys (sequence of NestedKey, optional): goal keys read by :meth:`update`
            (a sequence of keys: write a nested key as ``[("next", "achieved_goal")]``).
            Defaults to ``("desired_goal", "achieved_goal")``.
        dtype (torch.dtype, optional): dtype of the normalised output.
            Defaults to ``torch.float32``.
        device (torch.device, optional): where the buffers live. Defaults to ``None``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> norm = GoalObservationNormalizer(4, 2)
        >>> batch = TensorDict(
        ...     observation=torch.randn(10, 4),
        ...     desired_goal=torch.randn(10, 2),
        ...     achieved_goal=torch.randn(10, 2),
        ...     batch_size=[10],
        ... )
        >>> norm.update(batch)
        >>> int(norm.goal.count), int(norm.observation.count)
        (20, 10)
        >>> obs, goal = norm(batch["observation"], batch["desired_goal"])
        >>> obs.shape, goal.shape
        (torch.Size([10, 4]), torch.Size([10, 2]))
    """

    def __init__(
        self,
        observation_dim: int,
        goal_dim: int,
        *,
        eps: float = 1e-2,
        clip: float = 5.0,
        observation_key: NestedKey = "observation",
        goal_keys: Sequence[NestedKey] = ("desired_goal", "achieved_goal"),
        dtype: torch.dtype = torch.float32,
        device: torch.device | str | None = None,
    ) -> None:
        super().__init__()
        for name, dim in (("observation_dim", observation_dim), ("goal_dim", goal_dim)):
            if not isinstance(dim, int) or dim <= 0:
                raise ValueError(f"{name} must be a positive int, got {dim!r}.")
        if isinstance(goal_keys, str):
            goal_keys = (goal_keys,)
        goal_keys = tuple(goal_keys)
        if not goal_keys:
            raise ValueError("goal_keys must name at least one goal key.")
        self.observation_key = observation_key
        self.goal_keys = goal_keys
        kwargs = {"eps": eps, "clip": clip, "dtype": dtype, "device": device}
        self.observation = RunningNormalizer(observation_dim, **kwargs)
        self.goal = RunningNormalizer(goal_dim, **kwargs)

    @property
    def observation_dim(self) -> int:
        return self.observation.shape[-1]

    @property
    def goal_dim(self) -> int:
        return self.goal.shape[-1]

    @staticmethod
    def _get(td: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = td.get(key, None)
        if value is None:
            raise KeyError(
                f"GoalObservationNormalizer.update: key {key!r} is missing from the "
                f"tensordict (keys: {sorted(map(str, td.keys(True, True)))})."
            )
        return value

    def update(self, tensordict: TensorDictBase) -> None:
        """Updates the statistics from a collector or replay batch of any batch shape.

        Reads ``observation_key`` for the observation statistics and every key of
        ``goal_keys`` for the goal statistics.

        Args:
            tensordict (TensorDictBase): the batch.
        """
        obs = self._get(tensordict, self.observation_key)
        goals = [self._get(tensordict, key) for key in self.goal_keys]
        for key, goal in zip(self.goal_keys, goals):
            if goal.shape[-1:] != self.goal.shape:
                raise ValueError(
                    f"goal key {key!r} has shape {tuple(goal.shape)}, expected trailing dim {self.goal_dim}."
                )
        if obs.shape[-1:] != self.observation.shape:
            raise ValueError(
                f"observation key {self.observation_key!r} has shape {tuple(obs.shape)}, "
                f"expected trailing dim {self.observation_dim}."
            )
        self.observation.update(obs)
        self.goal.update(torch.cat([g.reshape(-1, self.goal_dim) for g in goals], 0))

    def update_tensors(self, observation: torch.Tensor, goal: torch.Tensor) -> None:
        """Updates the statistics from plain tensors ``[*B, obs_dim]`` and ``[*B, goal_dim]``."""
        self.observation.update(observation)
        self.goal.update(goal)

    @torch.no_grad()
    def clipped_share(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The share of the rows ``[*B, obs_dim]`` / ``[*B, goal_dim]`` in which an observation
        or goal entry lies beyond the clip (:meth:`RunningNormalizer.beyond_clip`): the inputs
        the networks see flattened. A run whose object leaves the range its statistics know
        (e.g. pushed far from a fixed start) shows it here before its success does. A 0-dim
        float tensor on the inputs' device (no host sync; 0 for no rows)."""
        beyond = self.observation.beyond_clip(observation).any(-1) | self.goal.beyond_clip(goal).any(-1)
        return beyond.float().mean() if beyond.numel() else beyond.new_zeros((), dtype=torch.float32)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Returns the normalised (and clipped) observation and goal."""
        return self.observation(observation), self.goal(goal)

    def extra_repr(self) -> str:
        return f"observation_key={self.observation_key!r}, goal_keys={self.goal_keys!r}"
