"""TorchRL's vmapped call of a loss's Q heads, as batched matrix products where the network allows.

TorchRL's ``TD3Loss`` and ``SACLoss`` evaluate their ``K`` Q heads with one network and stacked
parameters: ``torch.vmap`` over a call that swaps each head's parameters into the network
(``params.to_module(network)``, ``torchrl.objectives.utils._vmap_func``). For the package's
critic (:class:`~torchrl_herdt.modules.actor_critic.GoalConditionedCriticNet`) the same values
come from one batched matrix product per layer over the stacked weights
(:meth:`~torchrl_herdt.modules.actor_critic.GoalConditionedCriticNet.forward_stacked`), with no
swap and no vmap (what it saves per update: benchmarks/studies/performance.md). Any other Q
network keeps TorchRL's call.
"""

from __future__ import annotations

from collections.abc import Callable

from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn
from torch.nn.modules.module import _global_forward_hooks, _global_forward_pre_hooks

from torchrl_herdt.objectives._bound_modules import plain_module, tensor_keys

__all__ = ["StackedQHeads"]


def _defining_class(cls: type, name: str) -> type | None:
    return next((klass for klass in cls.__mro__ if name in vars(klass)), None)


class StackedQHeads:
    """``call(tensordict, params) -> tensordict``, TorchRL's vmapped Q-head call, for a network
    whose module computes its stacked heads itself (``forward_stacked``).

    Args:
        qvalue_network (TensorDictModule): the loss's Q network (the structure the heads share).
        vmapped (callable): TorchRL's vmapped call, for the calls made while the network has hooks.

    Keyword Args:
        per_head_inputs (bool): ``True`` for TorchRL's ``in_dims=(0, 0)`` call (a tensordict of
            batch ``[K, *B]``, one input per head), ``False`` for ``(None, 0)`` (batch ``[*B]``,
            the same input for every head).

    The returned tensordict holds the value (``[K, *B, 1]``) under the network's out-key, batch
    ``[K, *B]``: what the losses read of the vmapped call's output.
    """

    def __init__(self, qvalue_network: TensorDictModule, vmapped: Callable, *, per_head_inputs: bool) -> None:
        self.network = qvalue_network
        self.module = qvalue_network.module
        self.vmapped = vmapped
        self.in_keys = list(qvalue_network.in_keys)
        self.out_key = qvalue_network.out_keys[0]
        self.per_head_inputs = bool(per_head_inputs)

    def _hooked(self) -> bool:
        # a hook added after the loss was built still runs: such calls take TorchRL's path
        return bool(_global_forward_hooks or _global_forward_pre_hooks) or any(
            m._forward_hooks or m._forward_pre_hooks or m._backward_hooks or m._backward_pre_hooks
            for m in self.network.modules()
        )

    @staticmethod
    def supports(qvalue_network: nn.Module, params: TensorDictBase) -> bool:
        """Whether the stacked call computes what TorchRL's vmapped call does for this network:
        a plain ``TensorDictModule`` of one output around a module that defines
        ``forward_stacked`` beside its ``forward`` (so a subclass that changes ``forward`` alone
        is not taken for its parent) and ``params`` naming exactly its tensors. (A call while
        the network has hooks takes TorchRL's path, so that they run.)"""
        module = plain_module(qvalue_network)
        if module is None:
            return False
        owner = _defining_class(type(module), "forward_stacked")
        if owner is None or owner is not _defining_class(type(module), "forward") or not module.stackable:
            return False
        keys = {(k,) if isinstance(k, str) else tuple(k) for k in params.keys(include_nested=True, leaves_only=True)}
        return keys == tensor_keys(qvalue_network)

    @classmethod
    def wrap(cls, qvalue_network: nn.Module, params: TensorDictBase, vmapped: Callable, *, per_head_inputs: bool):
        """The stacked call where :meth:`supports` holds, else ``vmapped`` (TorchRL's)."""
        if cls.supports(qvalue_network, params):
            return cls(qvalue_network, vmapped, per_head_inputs=per_head_inputs)
        return vmapped

    def __call__(self, tensordict: TensorDictBase, params: TensorDictBase) -> TensorDictBase:
        if self._hooked():
            return self.vmapped(tensordict, params)
        tensors = [tensordict.get(key) for key in self.in_keys]
        value = self.module.forward_stacked(params.get("module"), *tensors, per_head_inputs=self.per_head_inputs)
        return TensorDict({self.out_key: value}, batch_size=value.shape[:-1])

    def __repr__(self) -> str:
        return f"{type(self).__name__}(module={type(self.module).__name__}, per_head_inputs={self.per_head_inputs})"
