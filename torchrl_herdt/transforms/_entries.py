"""Tensordict entries as the goal-setting env transforms (HERDT's curriculum, HGG) read and
write them: the keys a tensordict holds, and a value written in the shape and dtype of the
entry it replaces."""
from __future__ import annotations

import torch
from tensordict import TensorDictBase, unravel_key
from tensordict.utils import NestedKey


def keys_of(td: TensorDictBase) -> set:
    """Every leaf key of ``td``, nested keys as tuples."""
    return {unravel_key(k) for k in td.keys(include_nested=True, leaves_only=True)}


def set_like(td: TensorDictBase, key: NestedKey, value: torch.Tensor) -> None:
    """Sets ``value`` at ``key`` in the shape and dtype of the entry there, float32 if none."""
    old = td.get(key, None)
    if old is None:
        td.set(key, value.to(torch.float32))
    else:
        td.set(key, value.reshape(old.shape).to(old.dtype))
