"""HER-paper exploration: epsilon-random actions mixed with clipped Gaussian action noise."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import exploration_type, ExplorationType
from tensordict.utils import NestedKey


__all__ = ["HERExploration"]


def _as_float(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name} must be a float, got {value!r}.")
    return float(value)


class HERExploration(TensorDictModuleBase):
    """Wraps a deterministic actor with the exploration of the HER paper / baselines.

    Under ``ExplorationType.RANDOM`` (what collectors use by default) or no exploration
    context, each action (one per batch element) is, with probability
    ``random_action_prob``, replaced by an action drawn uniformly in ``[low, high]``;
    otherwise it is ``clamp(actor_action + N(0, noise_std ** 2), low, high)``. Under
    ``DETERMINISTIC`` / ``MODE`` / ``MEAN`` the actor's action is returned unchanged. The
    draws are vectorised over any batch shape and come from the torch RNG (the global one,
    or ``generator`` if given), so ``torch.manual_seed`` makes them reproducible.

    Args:
        actor (TensorDictModuleBase): the deterministic policy; must write ``action_key``.

    Keyword Args:
        random_action_prob (float, optional): probability in ``[0, 1]`` of a uniform random
            action. Defaults to ``0.3``.
        noise_std (float, optional): standard deviation (``>= 0``) of the Gaussian noise, in
            action units. Defaults to ``0.2``.
        low (float or torch.Tensor, optional): lower action bound (broadcast to the
            action). Defaults to ``-1.0``.
        high (float or torch.Tensor, optional): upper action bound. Defaults to ``1.0``.
        action_key (NestedKey, optional): the action entry. Defaults to ``"action"``.
        generator (torch.Generator, optional): RNG for the draws (on the action's device).
            Defaults to ``None`` (the global torch RNG).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import set_exploration_type, ExplorationType
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
        >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
        >>> policy = HERExploration(actor, random_action_prob=0.3, noise_std=0.2)
        >>> td = TensorDict(
        ...     observation=torch.randn(5, 4), desired_goal=torch.randn(5, 2), batch_size=[5]
        ... )
        >>> noisy = policy(td.clone())["action"]
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     greedy = policy(td.clone())["action"]
        >>> torch.equal(greedy, actor(td.clone())["action"])
        True
        >>> bool(noisy.abs().max() <= 1)
        True
    """

    random_action_prob: torch.Tensor
    noise_std: torch.Tensor
    low: torch.Tensor
    high: torch.Tensor

    def __init__(
        self,
        actor: TensorDictModuleBase,
        *,
        random_action_prob: float = 0.3,
        noise_std: float = 0.2,
        low: float | torch.Tensor = -1.0,
        high: float | torch.Tensor = 1.0,
        action_key: NestedKey = "action",
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        out_keys = list(getattr(actor, "out_keys", ()))
        if action_key not in out_keys:
            raise KeyError(
                f"HERExploration: the actor must write the action key {action_key!r}; its out_keys are {out_keys}."
            )
        p = _as_float("random_action_prob", random_action_prob)
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"random_action_prob must be in [0, 1], got {p}.")
        std = _as_float("noise_std", noise_std)
        if not std >= 0.0:
            raise ValueError(f"noise_std must be >= 0, got {std}.")
        low_t = torch.as_tensor(low, dtype=torch.float32)
        high_t = torch.as_tensor(high, dtype=torch.float32)
        if not bool((low_t < high_t).all()):
            raise ValueError(f"low must be < high everywhere, got low={low!r}, high={high!r}.")
        self.actor = actor
        self.action_key = action_key
        self.generator = generator
        self.in_keys = list(actor.in_keys)
        self.out_keys = out_keys
        self.register_buffer("random_action_prob", torch.tensor(p))
        self.register_buffer("noise_std", torch.tensor(std))
        self.register_buffer("low", low_t)
        self.register_buffer("high", high_t)

    def explore(self, action: torch.Tensor) -> torch.Tensor:
        """Returns the exploratory version of a batch of actor actions ``[*B, A]``."""
        gen = self.generator
        kw = {"device": action.device, "dtype": action.dtype, "generator": gen}
        low = self.low.to(action)
        high = self.high.to(action)
        # the three draws in the order and shapes they always had (the random stream of a run);
        # the arithmetic in place on the fresh draws: one step serves few actions, so the
        # per-op cost, not the maths, is what a step pays here
        noisy = torch.randn(action.shape, **kw).mul_(self.noise_std.to(action)).add_(action)
        noisy = noisy.clamp_(low, high)  # = max(min(x, high), low) for low < high
        uniform = torch.rand(action.shape, **kw).mul_(high - low).add_(low)
        take_random = torch.rand(action.shape[:-1], **kw) < self.random_action_prob
        return torch.where(take_random.unsqueeze(-1), uniform, noisy)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        tensordict = self.actor(tensordict)
        action = tensordict.get(self.action_key)
        expl = exploration_type()
        if expl is None or expl == ExplorationType.RANDOM:
            action = self.explore(action)
        tensordict.set(self.action_key, action)
        return tensordict

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(random_action_prob={self.random_action_prob.item():.3g}, "
            f"noise_std={self.noise_std.item():.3g}, low={self.low.tolist()}, "
            f"high={self.high.tolist()}, action_key={self.action_key!r},\n  actor={self.actor})"
        )
