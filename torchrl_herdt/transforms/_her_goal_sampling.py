"""Where HER's relabel goals come from: the offset each strategy picks within an episode, and the
goals at those offsets, looked up in a collector batch or gathered from a replay buffer's storage.

:class:`~torchrl_herdt.transforms.HERRelabelTransform` draws which rows it relabels and the uniform
integers that these functions turn into goal positions. The functions draw nothing themselves, so
the transform alone fixes the order of the random draws.

In a replay buffer, the gather relies on how the rows were written (the ``extend`` side is described
in :mod:`torchrl_herdt.transforms.her`):

* The transform made every episode contiguous before the write, and the buffer's writer
  (:class:`~torchrl.data.replay_buffers.TensorDictRoundRobinWriter`) stamps each row's storage
  slot under ``"index"`` and writes a batch to consecutive slots (modulo the capacity), so an
  episode occupies slots ``s0, s0 + 1, ... (mod capacity)``.
* For a sampled row at slot ``s`` the ``future`` goal is ``("next", "achieved_goal")`` at slot
  ``(s + k) mod capacity`` with ``k`` uniform in ``[0, steps_left]`` (i.e. ``ag_{t+1..T}``, exactly
  as the original HER), gathered straight from the storage's tensor for that one key: a few small
  tensor ops per batch, no episode cache, nothing rebuilt after an ``extend``.
* When the circular storage wraps, it overwrites the oldest episode from its first step on, so the
  rows left of a partly overwritten episode are a suffix of it and their future windows stay inside
  it. ``final`` and ``future`` therefore never need a check; ``episode`` (which also looks
  backwards) compares the gathered row's episode id with the sample's and falls back to a
  ``future`` draw on the rare mismatch.
"""

from __future__ import annotations

import torch
from tensordict import is_tensor_collection
from tensordict.utils import NestedKey
from torchrl.data.replay_buffers.storages import Storage

#: HER relabelling strategies: a later achieved goal of the episode, its last one, or any of its.
HER_STRATEGIES = ("future", "final", "episode")

#: Exclusive bound of the uniform integers drawn per row: ``bits % k`` is uniform in ``[0, k)`` up
#: to a bias below ``k / 2**62`` (float draws would be biased by ``~k / 2**24``).
RAND_HIGH = 2**62


def goal_offsets(
    strategy: str, step: torch.Tensor | None, steps_left: torch.Tensor, bits: torch.Tensor
) -> torch.Tensor:
    """Offsets, in rows of the episode, from each row to its relabel goal (vectorised).

    Args:
        strategy (str): one of :data:`HER_STRATEGIES`.
        step (torch.Tensor or None): each row's step ``t`` in its episode, int64 ``[n]``; read by
            ``"episode"`` only.
        steps_left (torch.Tensor): each row's ``T - 1 - t``, int64 ``[n]``.
        bits (torch.Tensor): uniform integers in ``[0, RAND_HIGH)``, int64 ``[n]``; ignored by
            ``"final"``.

    Returns:
        int64 ``[n]``: ``steps_left`` (``"final"``), uniform in ``[0, steps_left]``
        (``"future"``) or uniform in ``[-step, steps_left]`` (``"episode"``).

    Examples:
        >>> steps_left, bits = torch.tensor([3, 0]), torch.tensor([5, 7])
        >>> goal_offsets("final", None, steps_left, bits)
        tensor([3, 0])
        >>> goal_offsets("future", None, steps_left, bits)
        tensor([1, 0])
    """
    if strategy == "final":
        return steps_left
    if strategy == "future":
        return bits % (steps_left + 1)
    return bits % (step + steps_left + 1) - step


def goals_in_batch(
    goals: torch.Tensor, layout: dict[str, torch.Tensor], strategy: str, bits: torch.Tensor
) -> torch.Tensor:
    """Each row's relabel goal, taken from the episode's rows in the same batch.

    Args:
        goals (torch.Tensor): the batch's ``("next", achieved_goal)`` ``[n, D]``, in batch order.
        layout (dict): :func:`~torchrl_herdt.episodes.episode_layout` of the batch's rows.
        strategy (str): one of :data:`HER_STRATEGIES`.
        bits (torch.Tensor): uniform integers in ``[0, RAND_HIGH)``, int64 ``[n]``, in the
            layout's (episode-sorted) order.

    Returns:
        the relabel goals ``[n, D]``, in batch order.

    Examples:
        >>> from torchrl_herdt.episodes import episode_layout
        >>> done = torch.tensor([False, False, True, False, True])  # episodes of 3 and 2 rows
        >>> goals = torch.arange(5.0).unsqueeze(-1)
        >>> goals_in_batch(goals, episode_layout(done, None), "final", torch.zeros(5, dtype=torch.long))
        tensor([[2.],
                [2.],
                [2.],
                [4.],
                [4.]])
    """
    perm = layout["perm"]
    offsets = goal_offsets(strategy, layout["step"], layout["steps_left"], bits)
    source = torch.empty_like(perm)
    source[perm] = perm[torch.arange(perm.shape[0], device=perm.device) + offsets]
    return goals[source]


def goals_from_storage(
    storage: Storage,
    index: torch.Tensor,
    info: torch.Tensor,
    strategy: str,
    bits: torch.Tensor,
    *,
    goal_key: NestedKey,
    bookkeeping_key: NestedKey,
) -> torch.Tensor:
    """Each sampled row's relabel goal, gathered from the replay buffer's storage.

    Args:
        storage (Storage): the buffer's 1-D storage, holding each episode in consecutive slots
            (modulo its capacity).
        index (torch.Tensor): the sampled rows' storage slots, int64 ``[n]``.
        info (torch.Tensor): their bookkeeping ``(t, T - 1 - t, episode id)``, int64 ``[n, 3]``.
        strategy (str): one of :data:`HER_STRATEGIES`.
        bits (torch.Tensor): uniform integers in ``[0, RAND_HIGH)``, int64 ``[n]``.

    Keyword Args:
        goal_key (NestedKey): the stored goal entry, ``("next", achieved_goal)``.
        bookkeeping_key (NestedKey): the stored bookkeeping entry; ``"episode"`` reads its episode
            id to catch a goal slot that a newer episode has overwritten.

    Returns:
        the relabel goals ``[n, D]``, on the storage's device.
    """
    steps_left = info[:, 1]
    step = info[:, 0] if strategy == "episode" else None
    capacity = storage.max_size
    slot = (index + goal_offsets(strategy, step, steps_left, bits)) % capacity
    data = getattr(storage, "_storage", None)  # TensorStorage's tensordict: gather one key
    if is_tensor_collection(data):

        def gather(key, where):
            return data.get(key)[where]
    else:  # any other storage: gather rows, then the key

        def gather(key, where):
            return storage.get(where).get(key)

    goal = gather(goal_key, slot)
    if strategy == "episode":
        # Only the episode at the write cursor can have lost its head to newer data;
        # rows of that episode fall back to a future goal (always inside the episode).
        same = gather(bookkeeping_key, slot)[:, 2] == info[:, 2]
        future = (index + bits % (steps_left + 1)) % capacity
        goal = torch.where(same.unsqueeze(-1), goal, gather(goal_key, future))
    return goal
