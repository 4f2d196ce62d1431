"""TorchRL's TD3 loss with the HER-paper extras: clipped TD targets, an action L2 penalty, and
normaliser statistics shared by every copy of the networks."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import TD3Loss

from torchrl_herdt.objectives.goal_loss_common import SharedNormalizerLossMixin, _shared_buffer_keys

__all__ = ["HERTD3Loss"]


class HERTD3Loss(SharedNormalizerLossMixin, TD3Loss):
    """:class:`~torchrl.objectives.TD3Loss` for goal-conditioned networks with a normaliser inside.

    Compared to ``TD3Loss`` (whose twin Q heads, target policy smoothing and functional
    parameters it reuses):

    - the TD(0) target is clipped to ``[-1 / (1 - gamma), 0]`` (``clip_target``, see
      :class:`~torchrl_herdt.objectives.ClippedTD0Estimator`);
    - the actor loss adds ``action_l2 * mean((a / max_action) ** 2)`` (DDPG+HER's penalty);
    - the normaliser buffers the actor and the Q-networks hold are tied across the loss's
      copies (the Q heads, the targets): ``normalizer.update(...)`` reaches all of them;
    - ``policy_delay``: how many updates per actor update (TD3's delayed policy updates). The
      loss computes both losses at every call; the recipe's update steps the actor's
      optimiser every ``policy_delay``-th call.

    Pass the Q heads as a list of ``num_qvalue_nets`` modules sharing the actor's normaliser
    (each initialised on its own); a single module is expanded as ``TD3Loss`` does (its copies
    resampled uniformly between the weights' extremes).

    Args:
        actor_network (TensorDictModule): the deterministic actor.
        qvalue_network (TensorDictModule or list of TensorDictModule): the Q head(s).

    Keyword Args:
        bounds (tuple of float, optional): the action bounds. Defaults to ``(-1.0, 1.0)``.
        action_l2 (float, optional): weight of the action penalty. Defaults to ``1.0``.
        policy_delay (int, optional): updates per actor update. Defaults to ``2``.
        clip_target (bool, optional): clip the TD target. Defaults to ``True``.
        clip_placement (str, optional): ``"target"`` or ``"bootstrap"`` (as ``HERDDPGLoss``).
            Defaults to ``"target"``.
        target_clip_range (tuple of float, optional): overrides ``(-1 / (1 - gamma), 0)``.
        check_finite (bool, optional): record NaN/inf losses for :meth:`raise_if_nonfinite`.
            Defaults to ``True``.
        **kwargs: ``TD3Loss``'s (``num_qvalue_nets``, ``policy_noise``, ``noise_clip``,
            ``loss_function``, which defaults to ``"l2"`` here, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic, make_q_heads
        >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
        >>> loss = HERTD3Loss(actor, make_q_heads(critic, 2))
        >>> _ = loss.make_value_estimator(gamma=0.9)
        >>> td = TensorDict({"observation": torch.randn(6, 4), "desired_goal": torch.randn(6, 2),
        ...     "action": torch.rand(6, 2), ("next", "observation"): torch.randn(6, 4),
        ...     ("next", "desired_goal"): torch.randn(6, 2), ("next", "reward"): -torch.ones(6, 1),
        ...     ("next", "done"): torch.zeros(6, 1, dtype=torch.bool),
        ...     ("next", "terminated"): torch.zeros(6, 1, dtype=torch.bool)}, batch_size=[6])
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_qvalue']
    """

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        *,
        bounds: tuple[float, float] = (-1.0, 1.0),
        action_l2: float = 1.0,
        policy_delay: int = 2,
        clip_target: bool = True,
        clip_placement: str = "target",
        target_clip_range: tuple[float, float] | None = None,
        check_finite: bool = True,
        **kwargs,
    ) -> None:
        if (
            isinstance(action_l2, bool)
            or not isinstance(action_l2, (int, float))
            or not (action_l2 >= 0 and math.isfinite(action_l2))
        ):
            raise ValueError(f"action_l2 must be a finite float >= 0, got {action_l2!r}.")
        if isinstance(policy_delay, bool) or not isinstance(policy_delay, int) or policy_delay < 1:
            raise ValueError(f"policy_delay must be an int >= 1, got {policy_delay!r}.")
        if isinstance(qvalue_network, (list, tuple)):
            kwargs.setdefault("num_qvalue_nets", len(qvalue_network))
            qvalue_network = list(qvalue_network)
        # the critics' squared error, as HER's DDPG critic (HERDDPGLoss) and TorchRL's sota
        # configs train them; TD3Loss's default, smooth_l1, flattens the large TD errors of the
        # rare sparse successes
        kwargs.setdefault("loss_function", "l2")
        shared = _shared_buffer_keys(actor_network, qvalue_network)
        super().__init__(actor_network, qvalue_network, bounds=bounds, **kwargs)
        self.action_l2 = float(action_l2)
        self.policy_delay = policy_delay
        self._setup_her_extras(
            shared,
            clip_target=clip_target,
            clip_placement=clip_placement,
            target_clip_range=target_clip_range,
            check_finite=check_finite,
        )

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        # TD3Loss.actor_loss keeps the action to itself; the penalty needs it: the same passes
        # (the actor, then the Q heads with detached parameters), the penalty added
        weights = self._maybe_get_priority_weight(tensordict)
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            td = self.actor_network(td)
        action = td.get(self.tensor_keys.action)
        q_in = td.select(*self.qvalue_network.in_keys, strict=False).expand(self.num_qvalue_nets, *td.batch_size)
        q = self._vmap_qvalue_network00(q_in, self._cached_detach_qvalue_network_params)
        q = q.get(self.tensor_keys.state_action_value).squeeze(-1)
        # TD3 trains the actor on its first Q head
        loss_actor = -q[0]
        penalty = (action / self.max_action).pow(2).mean(-1)
        if self.action_l2:
            loss_actor = loss_actor + self.action_l2 * penalty
        loss_actor = self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights)
        return loss_actor, {"state_action_value_actor": q.detach(), "action_penalty": penalty.detach().mean()}

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        self._record_finite(out["loss_actor"], out["loss_qvalue"])
        return out

    def extra_repr(self) -> str:
        return (
            f"gamma={self.gamma}, action_l2={self.action_l2}, policy_delay={self.policy_delay}, "
            f"clip_target={self.clip_target}, clip_placement={self.clip_placement!r}, "
            f"policy_noise={self.policy_noise}, noise_clip={self.noise_clip}, num_qvalue_nets={self.num_qvalue_nets}"
        )
