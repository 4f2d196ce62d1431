"""A replay-buffer sampler that draws rows in proportion to a priority, without importance weights."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage

__all__ = ["ProportionalSampler"]


class ProportionalSampler(Sampler):
    """Samples storage rows with probability proportional to their priority.

    What energy-based prioritised replay needs (Zhao & Tresp, 2018): row ``i`` is drawn with
    probability ``(p_i + eps) / sum_j (p_j + eps)``, and no importance weights are returned
    (the sample carries no ``priority_weight``). Unlike TorchRL's
    :class:`~torchrl.data.replay_buffers.PrioritizedSampler` it needs no compiled extension:
    the priorities are one tensor, and the cumulative sum the draw searches is rebuilt only
    after priorities change (HER buffers change them once per written episode, and sample
    many times in between), so a draw costs one ``searchsorted``.

    A written row takes the largest priority seen so far (1 before any) until
    :meth:`update_priority` sets its own; :class:`~torchrl.data.TensorDictReplayBuffer` does
    that on ``extend`` from the data's ``priority_key`` entry. Draws use torch's global
    random generator, so ``torch.manual_seed`` makes them reproducible.

    Args:
        max_capacity (int): the storage's capacity.

    Keyword Args:
        eps (float, optional): added to every priority (``>= 0``), so rows with priority 0 are
            drawn only when every row has it. Defaults to ``1e-8``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4), sampler=ProportionalSampler(4),
        ...                             priority_key="priority", batch_size=1000)
        >>> _ = rb.extend(TensorDict({"x": torch.arange(4), "priority": torch.tensor([0.0, 1.0, 3.0, 0.0])}, [4]))
        >>> torch.manual_seed(0)  # doctest: +ELLIPSIS
        <torch._C.Generator object at ...>
        >>> torch.bincount(rb.sample()["x"], minlength=4).tolist()  # about 0, 250, 750, 0
        [0, 254, 746, 0]
    """

    _FILE = "proportional_sampler.pt"

    def __init__(self, max_capacity: int, *, eps: float = 1e-8) -> None:
        if isinstance(max_capacity, bool) or not isinstance(max_capacity, int) or max_capacity <= 0:
            raise ValueError(f"max_capacity must be a positive int, got {max_capacity!r}.")
        if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not eps >= 0:
            raise ValueError(f"eps must be a number >= 0, got {eps!r}.")
        self._max_capacity = max_capacity
        self._eps = float(eps)
        self._empty()

    @property
    def max_size(self) -> int:
        return self._max_capacity

    @property
    def priority(self) -> torch.Tensor:
        """The raw priorities, ``[max_capacity]`` (rows never written hold 0)."""
        return self._priority

    def _empty(self) -> None:
        self._priority = torch.zeros(self._max_capacity, dtype=torch.float64)
        self._max_priority = 1.0
        self._cumsum = None
        self._total = 0.0  # the cumulative sum's last entry, read once per rebuild (not per draw)

    @property
    def default_priority(self) -> float:
        return self._max_priority

    def extend(self, index: torch.Tensor) -> None:
        self._set(self._rows(index), self._max_priority)

    def add(self, index: int) -> None:
        self._set(self._rows(index), self._max_priority)

    def mark_update(self, index, *, storage: Storage | None = None) -> None:
        self._set(self._rows(index), self._max_priority)

    @torch.no_grad()
    def update_priority(self, index, priority, *, storage: Storage | None = None) -> None:
        """Sets the priorities of the rows at ``index`` (a number, or one per row)."""
        index = self._rows(index)
        priority = torch.as_tensor(priority, dtype=torch.float64).detach().cpu().reshape(-1)
        if priority.numel() not in (1, index.numel()):
            raise ValueError(f"{type(self).__name__}: {priority.numel()} priorities for {index.numel()} rows.")
        if not bool(torch.isfinite(priority).all()) or bool((priority < 0).any()):
            raise ValueError(f"{type(self).__name__}: priorities must be finite and >= 0.")
        if priority.numel():
            self._max_priority = max(self._max_priority, float(priority.max()))
        self._set(index, priority)

    def _rows(self, index) -> torch.Tensor:
        """``index`` as a flat long tensor on the CPU, checked against the capacity."""
        index = torch.as_tensor(index, dtype=torch.long).reshape(-1).cpu()
        if index.numel() and (int(index.min()) < 0 or int(index.max()) >= self._max_capacity):
            raise IndexError(f"{type(self).__name__}: row index out of [0, {self._max_capacity}).")
        return index

    def _set(self, index: torch.Tensor, priority) -> None:
        self._priority[index] = priority
        self._cumsum = None

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict]:
        n = len(storage)
        if n == 0:
            raise RuntimeError("Cannot sample from an empty storage.")
        cumsum = self._cumsum
        if cumsum is None or cumsum.numel() != n:
            cumsum = self._cumsum = torch.cumsum(self._priority[:n] + self._eps, 0)
            self._total = float(cumsum[-1])
        if not self._total > 0:  # every priority 0 and eps 0: fall back to uniform
            return torch.randint(n, (batch_size,)), {}
        # float64 draws times a float64 total: the same product as with the total as a tensor
        mass = torch.rand(batch_size, dtype=torch.float64).mul_(self._total)
        index = torch.searchsorted(cumsum, mass, right=True).clamp_max_(n - 1)
        return index, {}

    def state_dict(self) -> dict[str, Any]:
        return {"priority": self._priority.clone(), "max_priority": self._max_priority, "eps": self._eps}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        priority = torch.as_tensor(state_dict["priority"], dtype=torch.float64)
        if priority.shape != (self._max_capacity,):
            raise ValueError(
                f"{type(self).__name__}: saved priorities for {tuple(priority.shape)} rows, "
                f"this sampler holds {self._max_capacity}."
            )
        self._priority = priority.clone()
        self._max_priority = float(state_dict["max_priority"])
        self._eps = float(state_dict["eps"])
        self._cumsum = None
        self._total = 0.0

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / self._FILE)

    def loads(self, path) -> None:
        file = Path(path) / self._FILE
        if not file.is_file():
            raise FileNotFoundError(f"{type(self).__name__}: no saved priorities at {file}.")
        self.load_state_dict(torch.load(file, weights_only=True))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(max_capacity={self._max_capacity}, eps={self._eps})"
