"""A circular replay buffer that relabels its samples with hindsight goals (HER)."""

from __future__ import annotations

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.data.replay_buffers.writers import TensorDictRoundRobinWriter
from torchrl.envs.transforms import Compose, Transform

from torchrl_herdt.data.proportional_sampler import ProportionalSampler
from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
from torchrl_herdt.transforms.her import HERRelabelTransform

__all__ = ["make_her_replay_buffer"]


def _find_her(transform: Transform) -> HERRelabelTransform:
    if isinstance(transform, HERRelabelTransform):
        return transform
    if isinstance(transform, Compose):
        found = [t for t in transform.transforms if isinstance(t, HERRelabelTransform)]
        if len(found) == 1:
            return found[0]
    raise TypeError(
        f"make_her_replay_buffer expects a HERRelabelTransform or a Compose holding exactly one, got {transform!r}."
    )


def make_her_replay_buffer(
    transform: HERRelabelTransform | Compose,
    *,
    capacity: int,
    batch_size: int = 256,
    device: torch.device | str | None = None,
    energy: Transform | None = None,
) -> TensorDictReplayBuffer:
    """Builds a circular replay buffer that relabels its samples with ``transform``.

    A :class:`~torchrl.data.TensorDictReplayBuffer` over a
    :class:`~torchrl.data.LazyTensorStorage` of ``capacity`` transitions with a uniform
    sampler and TorchRL's :class:`~torchrl.data.replay_buffers.TensorDictRoundRobinWriter`;
    the HER transform is bound to the storage. ``rb.extend(collector_batch)`` accepts
    batches of any batch shape (time last) and episodes split over several batches;
    ``rb.sample()`` returns ``[batch_size]`` relabelled transitions (plus ``"index"`` and
    the ``"her_episode"`` bookkeeping). ``rb.state_dict()`` / ``rb.load_state_dict()`` and
    ``rb.dumps(path)`` / ``rb.loads(path)`` save and restore the data, the cursor and the
    HER state (held-back rows, episode counter).

    Args:
        transform (HERRelabelTransform or Compose): the relabel transform, or a
            :class:`~torchrl.envs.transforms.Compose` holding exactly one (first in the chain,
            since it may withhold unfinished episodes from ``extend``).

    Keyword Args:
        capacity (int): number of transitions kept (oldest overwritten first).
        batch_size (int, optional): default sample size. Defaults to ``256``.
        device (torch.device or str, optional): device of the storage and of the samples.
            Defaults to the CPU.
        energy (EpisodeEnergyTransform, optional): energy-based prioritisation: every
            transition is drawn with probability proportional to its episode's energy
            (:class:`~torchrl_herdt.transforms.energy.EpisodeEnergyTransform`, run after the
            HER transform on ``extend``), through a
            :class:`~torchrl_herdt.data.ProportionalSampler` (no importance weights). Episodes
            in which the achieved goal gained no energy are drawn only when no episode did.
            Defaults to ``None`` (uniform sampling).

    Examples:
        >>> from torchrl_herdt.transforms import HERRelabelTransform
        >>> rb = make_her_replay_buffer(HERRelabelTransform(), capacity=1_000_000)
        >>> rb.storage.max_size
        1000000
        >>> from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
        >>> rb = make_her_replay_buffer(HERRelabelTransform(), capacity=1000, energy=EpisodeEnergyTransform())
        >>> rb.sampler
        ProportionalSampler(max_capacity=1000, eps=1e-08)
    """
    her = _find_her(transform)
    if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity <= 0:
        raise ValueError(f"capacity must be a positive int, got {capacity!r}.")
    if isinstance(batch_size, bool) or not isinstance(batch_size, int) or batch_size <= 0:
        raise ValueError(f"batch_size must be a positive int, got {batch_size!r}.")
    storage = LazyTensorStorage(capacity, device=torch.device("cpu") if device is None else device)
    sampler, priority_key = RandomSampler(), "td_error"
    if energy is not None:
        if not isinstance(energy, EpisodeEnergyTransform):
            raise TypeError(f"energy must be an EpisodeEnergyTransform, got {type(energy).__name__}.")
        # extend runs a Compose backwards: the HER transform groups the episodes, then the energy is scored
        transform = Compose(energy, transform)
        # eps: episodes with no energy keep a vanishing share (drawn only if nothing moved at all)
        sampler, priority_key = ProportionalSampler(capacity, eps=1e-8), energy.out_key
    rb = TensorDictReplayBuffer(
        storage=storage,
        sampler=sampler,
        writer=TensorDictRoundRobinWriter(),
        transform=transform,
        batch_size=batch_size,
        priority_key=priority_key,
    )
    her.register_storage(rb.storage)
    return rb
