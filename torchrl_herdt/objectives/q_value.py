"""Q(s, pi(s)) read from the parameters a TorchRL loss trains: the curriculum's feedback for
losses that train functional copies of their Q-networks (TD3, SAC)."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["LossQValue"]


class LossQValue(nn.Module):
    """``Q(s, pi(s), g)`` per batch entry, evaluated with the parameters ``loss`` trains.

    :class:`~torchrl.objectives.TD3Loss` and :class:`~torchrl.objectives.SACLoss` train
    ``num_qvalue_nets`` functional copies of the Q-network passed to them
    (``loss.qvalue_network_params``, stacked along a first dim): the module handed to the
    loss keeps its initial weights. This adapter runs ``loss.actor_network`` deterministically
    under ``loss.actor_network_params``, then ``loss.qvalue_network`` under each head's slice of
    ``loss.qvalue_network_params``, and returns the minimum over the heads (TD3's and SAC's
    pessimistic value). For a loss with a single critic (``value_network_params``, DDPG) it
    reads that one.

    For SAC this is ``min_k Q_k(s, a)`` at the policy's deterministic action (the tanh of its
    location), *without* the entropy term ``-alpha * log pi``: HERDT's Eq. 7 assumes Q in
    ``[-1 / (1 - gamma), 0]``, the sparse reward's return range (which
    :class:`~torchrl_herdt.objectives.HERSACLoss`'s clipped target keeps the heads in).

    The adapter holds the loss by reference (not a submodule: its ``state_dict`` is empty, a
    checkpoint saves the loss itself).

    Args:
        loss (LossModule): the loss whose parameters are read.

    Keyword Args:
        value_key (NestedKey, optional): the Q-network's output. Defaults to the loss's
            ``tensor_keys.state_action_value``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic, make_q_heads
        >>> from torchrl_herdt.objectives import HERTD3Loss
        >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
        >>> q = LossQValue(HERTD3Loss(actor, make_q_heads(critic, 2)))
        >>> q(TensorDict(observation=torch.randn(3, 4), desired_goal=torch.randn(3, 2), batch_size=[3])).shape
        torch.Size([3])
    """

    def __init__(self, loss: nn.Module, *, value_key=None) -> None:
        super().__init__()
        for name in ("actor_network", "actor_network_params"):
            if getattr(loss, name, None) is None:
                raise TypeError(
                    f"LossQValue needs a loss with an {name} (TD3Loss, SACLoss, DDPGLoss), got {type(loss).__name__}."
                )
        if getattr(loss, "qvalue_network_params", None) is not None:
            self._q_name, self._stacked = "qvalue_network", True
        elif getattr(loss, "value_network_params", None) is not None:
            self._q_name, self._stacked = "value_network", False
        else:
            raise TypeError(
                f"LossQValue: {type(loss).__name__} has neither qvalue_network_params nor value_network_params."
            )
        self.__dict__["loss"] = loss  # a plain reference: not saved, not moved
        self.value_key = value_key if value_key is not None else loss.tensor_keys.state_action_value

    @property
    def in_keys(self) -> list:
        """What the actor reads (the Q-network reads those and the action it writes)."""
        return list(self.loss.actor_network.in_keys)

    @property
    def device(self) -> torch.device | None:
        for tensor in self.loss.actor_network_params.values(True, True):
            return tensor.device
        return None

    @torch.no_grad()
    def forward(self, tensordict: TensorDictBase) -> torch.Tensor:
        loss = self.loss
        actor = loss.actor_network
        td = tensordict.select(*actor.in_keys, strict=False)
        with set_exploration_type(ExplorationType.DETERMINISTIC), loss.actor_network_params.to_module(actor):
            td = actor(td)
        qnet = getattr(loss, self._q_name)
        params = getattr(loss, f"{self._q_name}_params")
        heads = [params[i] for i in range(params.shape[0])] if self._stacked else [params]
        values = []
        for head in heads:
            with head.to_module(qnet):
                values.append(qnet(td.copy()).get(self.value_key))
        return torch.stack(values, 0).amin(0).squeeze(-1)
