"""TorchRL's SAC loss with the HER-paper clipped target and normaliser statistics shared by
every copy of the networks."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.objectives import SACLoss

from torchrl_herdt.objectives.goal_loss_common import SharedNormalizerLossMixin, _shared_buffer_keys

__all__ = ["HERSACLoss"]


class HERSACLoss(SharedNormalizerLossMixin, SACLoss):
    """:class:`~torchrl.objectives.SACLoss` (v2: twin Q heads, no state-value network) for
    goal-conditioned networks with a normaliser inside.

    Compared to ``SACLoss`` (its entropy-regularised target, reparametrised actor loss and
    learned temperature ``alpha`` are TorchRL's):

    - the soft TD(0) target ``r + gamma * (min_k Q'_k(s', a') - alpha * log pi(a' | s'))`` is
      clipped to ``[-1 / (1 - gamma), 0]`` (``clip_target``): the sparse reward's return
      range. The entropy bonus could lift a soft value above 0; the clip keeps the Q heads in
      the range HER's critic and HERDT's Eq. 7 assume.
    - the normaliser buffers the actor and the Q heads hold are tied across the loss's copies,
      so ``normalizer.update(...)`` reaches all of them.

    Args:
        actor_network (ProbabilisticTensorDictSequential): the stochastic actor
            (:func:`~torchrl_herdt.modules.actor_critic.make_sac_actor`).
        qvalue_network (TensorDictModule or list of TensorDictModule): the Q head(s)
            (:func:`~torchrl_herdt.modules.actor_critic.make_q_heads`).

    Keyword Args:
        clip_target (bool, optional): clip the TD target. Defaults to ``True``.
        clip_placement (str, optional): ``"target"`` or ``"bootstrap"``. Defaults to ``"target"``.
        target_clip_range (tuple of float, optional): overrides ``(-1 / (1 - gamma), 0)``.
        check_finite (bool, optional): record NaN/inf losses for :meth:`raise_if_nonfinite`.
            Defaults to ``True``.
        **kwargs: ``SACLoss``'s (``num_qvalue_nets``, ``alpha_init``, ``target_entropy``,
            ``loss_function``, which defaults to ``"l2"`` here, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic, make_q_heads, make_sac_actor
        >>> _, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
        >>> loss = HERSACLoss(make_sac_actor(normalizer, 2, hidden_sizes=(8,)), make_q_heads(critic, 2))
        >>> td = TensorDict({"observation": torch.randn(6, 4), "desired_goal": torch.randn(6, 2),
        ...     "action": torch.rand(6, 2), ("next", "observation"): torch.randn(6, 4),
        ...     ("next", "desired_goal"): torch.randn(6, 2), ("next", "reward"): -torch.ones(6, 1),
        ...     ("next", "done"): torch.zeros(6, 1, dtype=torch.bool),
        ...     ("next", "terminated"): torch.zeros(6, 1, dtype=torch.bool)}, batch_size=[6])
        >>> sorted(k for k in loss(td).keys() if k.startswith("loss_"))
        ['loss_actor', 'loss_alpha', 'loss_qvalue']
    """

    _value_key_name = "value"

    def __init__(
        self,
        actor_network: TensorDictModule,
        qvalue_network: TensorDictModule | list[TensorDictModule],
        *,
        clip_target: bool = True,
        clip_placement: str = "target",
        target_clip_range: tuple[float, float] | None = None,
        check_finite: bool = True,
        **kwargs,
    ) -> None:
        if kwargs.get("value_network") is not None:
            raise ValueError("HERSACLoss is SAC v2: it takes no state-value network.")
        if isinstance(qvalue_network, (list, tuple)):
            kwargs.setdefault("num_qvalue_nets", len(qvalue_network))
            qvalue_network = list(qvalue_network)
        # the critics' squared error, as HER's DDPG critic (HERDDPGLoss) and TorchRL's sota
        # configs train them; SACLoss's default, smooth_l1, flattens the large TD errors of the
        # rare sparse successes
        kwargs.setdefault("loss_function", "l2")
        shared = _shared_buffer_keys(actor_network, qvalue_network)
        super().__init__(actor_network, qvalue_network, **kwargs)
        self._setup_her_extras(
            shared,
            clip_target=clip_target,
            clip_placement=clip_placement,
            target_clip_range=target_clip_range,
            check_finite=check_finite,
        )

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = super().forward(tensordict)
        self._record_finite(out["loss_actor"], out["loss_qvalue"], out["loss_alpha"])
        return out

    def extra_repr(self) -> str:
        return (
            f"gamma={self.gamma}, clip_target={self.clip_target}, clip_placement={self.clip_placement!r}, "
            f"num_qvalue_nets={self.num_qvalue_nets}, fixed_alpha={self.fixed_alpha}"
        )
