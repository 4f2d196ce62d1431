"""Copies of a network that hold a loss's functional parameters as their own (no swap per call).

TorchRL's losses keep each network's parameters in a ``TensorDictParams`` and put them into
the network with ``params.to_module(network)`` around every call: a walk over the nested
TensorDict, in and out, about 0.25 ms per swap for a 3 x 256 MLP on this package's CPU (four
swaps per DDPG update; benchmarks/studies/performance.md). A *bound copy* is a structural copy
of the network whose ``_parameters`` / ``_buffers`` entries are those very tensors, set once:
calling it computes what the swapped call computes, with the same tensors, so the results and
the gradients are bit for bit the same.

A bound copy goes stale when a leaf of the ``TensorDictParams`` is replaced by another tensor
(``loss.to(device)``, ``load_state_dict(..., assign=True)``, re-tying shared buffers); the
losses rebuild theirs after each of these (they keep them under a ``_cache`` name, which
TorchRL's ``LossModule._erase_cache`` drops).
"""

from __future__ import annotations

import copy
import itertools

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_herdt.modules.actor_critic import TensorOutputModule

__all__ = ["bind_module_copy", "plain_module", "tensor_keys"]


def plain_module(network) -> nn.Module | None:
    """The ``nn.Module`` a plain one-output ``TensorDictModule`` calls with its in-keys' tensors."""
    if (
        isinstance(network, TensorDictModule)
        # TensorOutputModule's forward is TensorDictModule's, minus wrappers that do nothing here
        and type(network).forward in (TensorDictModule.forward, TensorOutputModule.forward)
        and isinstance(network.in_keys, list)
        and len(network.out_keys) == 1
    ):
        return network.module
    return None


def tensor_keys(module: nn.Module) -> set[tuple[str, ...]]:
    """The key of every parameter and buffer of ``module``, as ``TensorDict.from_module`` keys them."""
    named = itertools.chain(
        module.named_parameters(remove_duplicate=False), module.named_buffers(remove_duplicate=False)
    )
    return {tuple(name.split(".")) for name, _ in named}


def bind_module_copy(module: nn.Module, params: TensorDictBase) -> nn.Module | None:
    """A copy of ``module`` whose parameters and buffers are the tensors of ``params`` (shared).

    Args:
        module (nn.Module): the network (its structure is copied, its tensors are not).
        params (TensorDictBase): one tensor per parameter and buffer of ``module``, keyed as
            ``TensorDict.from_module(module)`` keys them.

    Returns:
        the bound copy, or ``None`` when ``params`` does not name every parameter and buffer of
        ``module`` exactly once (the caller then keeps TorchRL's swapping call).
    """
    own = itertools.chain(module.parameters(), module.buffers())
    # the memo hands the copy the originals' tensors (no data copied); they are replaced below
    bound = copy.deepcopy(module, memo={id(t): t for t in own})
    slots = tensor_keys(bound)
    seen = set()
    for key, tensor in params.items(include_nested=True, leaves_only=True):
        key = (key,) if isinstance(key, str) else tuple(key)
        owner = bound
        for name in key[:-1]:
            owner = owner._modules.get(name)
            if owner is None:
                return None
        name = key[-1]
        if name in owner._parameters:
            owner._parameters[name] = tensor
        elif name in owner._buffers:
            owner._buffers[name] = tensor
        else:
            return None
        seen.add(key)
    if seen != slots:
        return None
    return bound
