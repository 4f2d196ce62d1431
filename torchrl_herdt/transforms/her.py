"""Hindsight goal relabelling (HER) as a TorchRL transform, and a replay buffer wired for it.

:class:`HERRelabelTransform` rewrites the desired goal of a fraction of transitions with a
goal achieved later in the same episode and recomputes their reward (and success) with a
goal reward function. It works in two places:

* **On a collector batch** (``transform(batch)``): the batch holds whole (or partial)
  episodes; episodes are found from ``("collector", "traj_ids")`` when present and from the
  done flags otherwise, and the relabel goals are gathered inside the batch.
* **As a replay-buffer transform** (:func:`~torchrl_herdt.data.make_her_replay_buffer`). Gathering whole
  episodes for every sample would be slow, so the transform is *storage-aware*:

  - On ``rb.extend(data)`` TorchRL calls the transform's inverse pass (``_inv_call``) before
    the writer stores the data. The transform groups the rows into episodes (a stable sort
    on the trajectory id, boundaries at done flags), makes every episode contiguous, holds
    back the rows of episodes that have not ended yet (they are prepended to the next
    ``extend``, so an episode may span several collector batches), and stamps one
    bookkeeping entry on every row it lets through: ``"her_episode"``, ``int64 [3]`` holding
    ``t`` (the step within the episode), ``T - 1 - t`` (the steps left) and a running
    episode id (one entry rather than three keeps the sample's gather cheap).
  - :class:`~torchrl.data.TensorDictReplayBuffer`'s writer
    (:class:`~torchrl.data.replay_buffers.TensorDictRoundRobinWriter`) stamps each row's
    storage slot under ``"index"`` and writes a batch to consecutive slots (modulo the
    capacity), so an episode occupies slots ``s0, s0 + 1, ... (mod capacity)``.
  - On ``rb.sample()`` the transform's ``forward`` receives rows that carry ``"index"`` and
    the bookkeeping, and gathers each row's relabel goal straight from the storage: no
    episode cache, nothing rebuilt after an ``extend``
    (:mod:`torchrl_herdt.transforms._her_goal_sampling` holds the gather and why a wrapped
    storage needs no check).
  - Everything the sampler needs lives in the storage, so the buffer's ``state_dict`` /
    ``dumps`` save it; the held-back rows and the episode counter are part of the
    transform's ``state_dict`` (which the buffer saves with it).

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_herdt.data import make_her_replay_buffer
    >>> from torchrl_herdt.transforms.her import HERRelabelTransform
    >>> T, E = 5, 4
    >>> ag = torch.randn(E * T, 3)
    >>> done = (torch.arange(E * T) % T == T - 1).unsqueeze(-1)
    >>> batch = TensorDict({
    ...     "observation": torch.randn(E * T, 6), "achieved_goal": ag,
    ...     "desired_goal": torch.zeros(E * T, 3), "action": torch.randn(E * T, 3),
    ...     ("next", "achieved_goal"): ag + 0.1, ("next", "desired_goal"): torch.zeros(E * T, 3),
    ...     ("next", "reward"): -torch.ones(E * T, 1), ("next", "done"): done,
    ... }, batch_size=[E * T])
    >>> rb = make_her_replay_buffer(HERRelabelTransform(her_ratio=1.0), capacity=100, batch_size=8)
    >>> _ = rb.extend(batch)
    >>> sample = rb.sample()
    >>> sample["desired_goal"].shape, sample["next", "reward"].shape
    (torch.Size([8, 3]), torch.Size([8, 1]))
"""

from __future__ import annotations

import warnings
import weakref
from collections.abc import Callable
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.storages import Storage
from torchrl.envs.transforms import Transform

from torchrl_herdt.episodes import episode_layout, next_key, row_done, row_traj
from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.transforms._her_goal_sampling import HER_STRATEGIES, RAND_HIGH, goals_from_storage, goals_in_batch

__all__ = ["HERRelabelTransform"]


def _masked(mask: torch.Tensor, new: torch.Tensor, old: torch.Tensor, column: torch.Tensor) -> torch.Tensor:
    """``new`` (reshaped and cast like ``old``) where the row ``mask`` [n] is set, else ``old``.

    ``column`` is ``mask.unsqueeze(-1)``, reused for the common ``[n, 1]`` entries.
    """
    if new.shape != old.shape:
        new = new.reshape(old.shape)
    if new.dtype != old.dtype:
        new = new.to(old.dtype)
    if old.ndim == 2 and old.shape[1] == 1:
        mask = column
    elif old.ndim > 1:
        mask = mask.view(mask.shape + (1,) * (old.ndim - 1))
    return torch.where(mask, new, old)


class HERRelabelTransform(Transform):
    """Relabels goals with hindsight (HER): ``future``, ``final`` or ``episode`` goals.

    Each transition is relabelled independently with probability ``her_ratio``. A
    relabelled transition at step ``t`` of an episode of length ``T`` gets the goal ``g'``

    * ``"future"``: ``("next", achieved_goal)`` at ``t'`` uniform in ``[t, T - 1]``, i.e. one
      of the goals achieved after the action, ``ag_{t+1..T}`` (original HER);
    * ``"final"``: ``("next", achieved_goal)`` at ``T - 1``;
    * ``"episode"``: ``("next", achieved_goal)`` at ``t'`` uniform in ``[0, T - 1]``.

    After relabelling, ``desired_goal`` and ``("next", desired_goal)`` hold ``g'``,
    ``("next", reward)`` is ``reward_fn(("next", achieved_goal), g')`` in the reward's shape
    and dtype, and ``("next", success_key)``, when present, is recomputed likewise with
    ``success_fn``. (The root ``success_key`` entry, the success of the *previous*
    transition, is left as stored.) Rows that are not relabelled are left untouched. Episodes never mix:
    they are identified by ``traj_key`` when present (several envs written interleaved)
    and by ``done_key`` flags otherwise. Nothing assumes a goal dimension, an episode
    length or a threshold.

    Called on a tensordict of transitions (e.g. a collector batch of any batch shape, time
    last), the relabel goals come from the same batch (for an episode the batch holds only
    part of, from that part). Inside a replay buffer built by
    :func:`~torchrl_herdt.data.make_her_replay_buffer` (or after :meth:`register_storage`), the inverse pass
    run by ``extend`` writes per-row episode bookkeeping and the relabel goals are gathered
    from the storage at sample time; see the module docstring for the design.

    Args:
        reward_fn (Callable[[Tensor, Tensor], Tensor], optional): goal reward
            ``reward_fn(achieved_goal [..., D], desired_goal [..., D]) -> [...]``. Defaults to
            :class:`~torchrl_herdt.goals.SparseGoalReward` with threshold ``0.05``.

    Keyword Args:
        strategy (str, optional): ``"future"``, ``"final"`` or ``"episode"``. Defaults to
            ``"future"``.
        her_ratio (float, optional): probability in ``[0, 1]`` that a transition is
            relabelled. Defaults to ``0.8`` (HER's ``replay_k = 4``).
        achieved_goal_key (NestedKey, optional): defaults to ``"achieved_goal"``.
        desired_goal_key (NestedKey, optional): defaults to ``"desired_goal"``.
        reward_key (NestedKey, optional): reward entry under ``"next"``. Defaults to
            ``"reward"``.
        success_key (NestedKey, optional): success entry under ``"next"``, recomputed where
            present; ``None`` disables it. Defaults to ``"is_success"``.
        success_fn (Callable[[Tensor, Tensor], Tensor], optional): success indicator with the
            signature of ``reward_fn``. Defaults to ``reward_fn.success`` when it exists;
            without one, data that carries ``success_key`` raises.
        done_key (NestedKey, optional): end-of-episode flag under ``"next"``. Defaults to ``"done"``.
        traj_key (NestedKey, optional): trajectory id used (when present) to separate
            episodes of several envs; ``None`` ignores it. Defaults to
            ``("collector", "traj_ids")``.
        index_key (NestedKey, optional): storage slot of a sampled row, as written by
            :class:`~torchrl.data.replay_buffers.TensorDictRoundRobinWriter`. Defaults to
            ``"index"``.
        storage (Storage or ReplayBuffer, optional): storage to gather relabel goals from
            (see :meth:`register_storage`). Defaults to ``None``.
        recompute_reward (bool, optional): on ``extend``, rewrite every row's reward (and
            success) with ``reward_fn`` against its own goal, so that the buffer holds one
            reward convention: the relabelled rows get ``reward_fn``'s, and an env that pays
            differently (gymnasium-robotics' mazes pay +1 / 0, ``SparseGoalReward`` -1 / 0)
            would otherwise leave the other convention in the rows HER does not relabel. A
            warning says so once when more than 1% of a batch's rewards change. Defaults to
            ``True``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> T = 4
        >>> ag = torch.arange(2 * T, dtype=torch.float32).unsqueeze(-1).expand(-1, 2)
        >>> batch = TensorDict({
        ...     "achieved_goal": ag, "desired_goal": torch.full((2 * T, 2), 9.0),
        ...     ("next", "achieved_goal"): ag + 1, ("next", "reward"): -torch.ones(2 * T, 1),
        ...     ("next", "done"): torch.tensor([0, 0, 0, 1] * 2, dtype=torch.bool).unsqueeze(-1),
        ... }, batch_size=[2 * T])
        >>> her = HERRelabelTransform(strategy="final", her_ratio=1.0)
        >>> her(batch.clone())["desired_goal"][:, 0]
        tensor([4., 4., 4., 4., 8., 8., 8., 8.])
    """

    #: per-row ``int64 [3]`` entry written on ``extend``: ``(t, T - 1 - t, episode id)``
    bookkeeping_key = "her_episode"

    def __init__(
        self,
        reward_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        *,
        strategy: str = "future",
        her_ratio: float = 0.8,
        achieved_goal_key: NestedKey = "achieved_goal",
        desired_goal_key: NestedKey = "desired_goal",
        reward_key: NestedKey = "reward",
        success_key: NestedKey | None = "is_success",
        success_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        done_key: NestedKey = "done",
        traj_key: NestedKey | None = ("collector", "traj_ids"),
        index_key: NestedKey = "index",
        storage: Storage | ReplayBuffer | None = None,
        recompute_reward: bool = True,
    ) -> None:
        if reward_fn is None:
            reward_fn = SparseGoalReward(0.05)
        if not callable(reward_fn):
            raise TypeError(f"reward_fn must be callable, got {type(reward_fn).__name__}.")
        self.achieved_goal_key = unravel_key(achieved_goal_key)
        self.desired_goal_key = unravel_key(desired_goal_key)
        self.next_achieved_goal_key = next_key(achieved_goal_key)
        self.next_desired_goal_key = next_key(desired_goal_key)
        self.reward_key = next_key(reward_key)
        self.success_key = None if success_key is None else unravel_key(success_key)
        self.next_success_key = None if success_key is None else next_key(success_key)
        self.done_key = next_key(done_key)
        self.traj_key = None if traj_key is None else unravel_key(traj_key)
        self.index_key = unravel_key(index_key)
        in_keys = [
            self.achieved_goal_key,
            self.desired_goal_key,
            self.next_achieved_goal_key,
            self.reward_key,
            self.done_key,
        ]
        out_keys = [self.desired_goal_key, self.next_desired_goal_key, self.reward_key]
        if success_key is not None:
            out_keys.append(self.next_success_key)
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        self.reward_fn = reward_fn
        self.success_fn = success_fn if success_fn is not None else getattr(reward_fn, "success", None)
        self.strategy = strategy
        self.her_ratio = her_ratio
        self.recompute_reward = bool(recompute_reward)
        self.__dict__["_warned_convention"] = False
        self.register_buffer("episode_count", torch.zeros((), dtype=torch.long))
        self.__dict__["_pending"] = None
        self.__dict__["_storage_ref"] = None
        if storage is not None:
            self.register_storage(storage)

    # ------------------------------------------------------------------ parameters
    @property
    def strategy(self) -> str:
        """The goal selection strategy (``"future"``, ``"final"`` or ``"episode"``)."""
        return self._strategy

    @strategy.setter
    def strategy(self, value: str) -> None:
        if value not in HER_STRATEGIES:
            raise ValueError(f"Unknown HER strategy {value!r}; expected one of {HER_STRATEGIES}.")
        self._strategy = value

    @property
    def her_ratio(self) -> float:
        """Probability that a transition is relabelled."""
        return self._her_ratio

    @her_ratio.setter
    def her_ratio(self, value: float) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"her_ratio must be a float in [0, 1], got {value!r}.")
        if not 0.0 <= float(value) <= 1.0:
            raise ValueError(f"her_ratio must be in [0, 1], got {value!r}.")
        self._her_ratio = float(value)

    @property
    def pending(self) -> TensorDictBase | None:
        """Rows of unfinished episodes held back by the inverse pass (``None`` if none)."""
        return self._pending

    # ------------------------------------------------------------------ storage binding
    def register_storage(self, storage: Storage | ReplayBuffer) -> None:
        """Binds the storage that sampled rows come from (a 1-D TorchRL tensor storage).

        :func:`~torchrl_herdt.data.make_her_replay_buffer` calls it. The storage is held by weak reference (the
        replay buffer owns it); binding another storage replaces the previous one.

        Args:
            storage (Storage or ReplayBuffer): the storage, or a replay buffer whose
                ``storage`` is used.
        """
        if isinstance(storage, ReplayBuffer):
            storage = storage.storage
        if not isinstance(storage, Storage):
            raise TypeError(f"Expected a torchrl Storage or ReplayBuffer, got {type(storage).__name__}.")
        if getattr(storage, "ndim", 1) != 1:
            raise ValueError(f"HERRelabelTransform needs a 1-D storage, got ndim={storage.ndim}.")
        self.__dict__["_storage_ref"] = weakref.ref(storage)

    @property
    def storage(self) -> Storage | None:
        """The bound storage, or ``None``."""
        ref = self.__dict__.get("_storage_ref")
        return None if ref is None else ref()

    def __getstate__(self) -> dict[str, Any]:
        state = super().__getstate__()
        state["_storage_ref"] = None  # a weak reference neither pickles nor deep-copies
        return state

    # ------------------------------------------------------------------ validation
    def _get(self, td: TensorDictBase, key: NestedKey) -> torch.Tensor:
        value = td.get(key, None)
        if value is None:
            raise KeyError(
                f"{type(self).__name__}: key {key!r} not found in the tensordict (keys: "
                f"{sorted(map(str, td.keys(True, True)))[:20]}). Set the matching *_key argument."
            )
        return value

    def _check_goals(self, td: TensorDictBase) -> None:
        ag = self._get(td, self.achieved_goal_key)
        dg = self._get(td, self.desired_goal_key)
        nag = self._get(td, self.next_achieved_goal_key)
        self._get(td, self.reward_key)
        self._get(td, self.done_key)
        if ag.ndim != td.ndim + 1:
            raise ValueError(
                f"{self.achieved_goal_key!r} must have one goal dimension after the batch "
                f"dimensions {tuple(td.batch_size)}, got shape {tuple(ag.shape)}."
            )
        for key, value in ((self.desired_goal_key, dg), (self.next_achieved_goal_key, nag)):
            if value.shape != ag.shape:
                raise ValueError(
                    f"Goal shape mismatch: {key!r} has shape {tuple(value.shape)} but "
                    f"{self.achieved_goal_key!r} has shape {tuple(ag.shape)}."
                )

    def _flat_done(self, td: TensorDictBase) -> torch.Tensor:
        return row_done(self._get(td, self.done_key), td.numel())

    def _flat_traj(self, td: TensorDictBase) -> torch.Tensor | None:
        return None if self.traj_key is None else row_traj(td.get(self.traj_key, None), td.numel())

    # ------------------------------------------------------------------ relabelling core
    def _relabel(self, td: TensorDictBase, goal: torch.Tensor, mask: torch.Tensor) -> TensorDictBase:
        """Writes ``goal`` [n, D] where ``mask`` [n] into the flat ``td``, with rewards."""
        dg = td.get(self.desired_goal_key)
        nag = td.get(self.next_achieved_goal_key)
        if goal.shape != dg.shape:
            raise ValueError(
                f"Goal shape mismatch: relabel goals {tuple(goal.shape)} vs "
                f"{self.desired_goal_key!r} {tuple(dg.shape)}."
            )
        if goal.dtype != dg.dtype:
            goal = goal.to(dg.dtype)
        column = mask.unsqueeze(-1)
        new_dg = torch.where(column, goal, dg)
        td.set(self.desired_goal_key, new_dg)
        if td.get(self.next_desired_goal_key, None) is not None:
            td.set(self.next_desired_goal_key, new_dg)
        reward = td.get(self.reward_key)
        success = None if self.next_success_key is None else td.get(self.next_success_key, None)
        if success is not None and self.success_fn is None:
            raise TypeError(
                f"{self.next_success_key!r} is present but reward_fn has no `success` "
                "method: pass success_fn=... or success_key=None."
            )
        if type(self.reward_fn) is SparseGoalReward and self.success_fn == self.reward_fn.success:
            # one distance for both (the reward is success - 1 by definition)
            new_success = self.reward_fn.success(nag, new_dg)
            new_reward = new_success.to(reward.dtype) - 1
        else:
            new_reward = self.reward_fn(nag, new_dg)
            new_success = None if success is None else self.success_fn(nag, new_dg)
        if new_reward.numel() != reward.numel():
            raise ValueError(
                f"reward_fn returned shape {tuple(new_reward.shape)}, which does not fit "
                f"{self.reward_key!r} of shape {tuple(reward.shape)}."
            )
        td.set(self.reward_key, _masked(mask, new_reward, reward, column))
        if success is not None:
            td.set(self.next_success_key, _masked(mask, new_success, success, column))
        return td

    def _sample_from_storage(self, td: TensorDictBase, info: torch.Tensor) -> TensorDictBase:
        storage = self.storage
        if storage is None:
            raise RuntimeError(
                f"{type(self).__name__}: the sample carries HER bookkeeping "
                f"({self.bookkeeping_key!r}) but no storage is bound; build the buffer with "
                "make_her_replay_buffer(...) or call transform.register_storage(rb.storage)."
            )
        index = td.get(self.index_key, None)
        if index is None:
            raise KeyError(
                f"{type(self).__name__}: sampled rows lack their storage slot {self.index_key!r}; "
                "use a TensorDictReplayBuffer (its TensorDictRoundRobinWriter writes it)."
            )
        n = td.shape[0]
        mask = torch.rand(n, device=index.device) < self.her_ratio
        bits = torch.randint(RAND_HIGH, (n,), device=index.device)
        goal = goals_from_storage(
            storage,
            index,
            info,
            self.strategy,
            bits,
            goal_key=self.next_achieved_goal_key,
            bookkeeping_key=self.bookkeeping_key,
        )
        if td.device is not None and goal.device != td.device:
            goal = goal.to(td.device)
        return self._relabel(td, goal, mask)

    def _sample_in_batch(self, td: TensorDictBase) -> TensorDictBase:
        n = td.shape[0]
        layout = episode_layout(self._flat_done(td), self._flat_traj(td))
        device = layout["perm"].device
        mask = torch.rand(n, device=device) < self.her_ratio
        bits = torch.randint(RAND_HIGH, (n,), device=device)
        goal = goals_in_batch(td.get(self.next_achieved_goal_key), layout, self.strategy, bits)
        return self._relabel(td, goal, mask)

    # ------------------------------------------------------------------ Transform API
    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Relabels a tensordict of transitions (a replay-buffer sample or a collector batch)."""
        if tensordict.ndim == 0:
            raise ValueError(
                f"{type(self).__name__} relabels batches of transitions; got a tensordict with "
                "batch_size=() (unsqueeze it or pass whole episodes)."
            )
        if tensordict.numel() == 0 or self.her_ratio == 0.0:
            return tensordict
        flat = tensordict if tensordict.ndim == 1 else tensordict.reshape(-1)
        info = flat.get(self.bookkeeping_key, None)
        if info is not None:  # a replay-buffer sample: keys were checked on extend
            for key in (self.desired_goal_key, self.next_achieved_goal_key, self.reward_key):
                self._get(flat, key)
            out = self._sample_from_storage(flat, info)
        else:
            self._check_goals(flat)
            out = self._sample_in_batch(flat)
        if tensordict.ndim != 1:
            for key in self.out_keys:
                value = out.get(key, None)
                if value is not None:
                    tensordict.set(key, value.reshape(tensordict.shape + value.shape[1:]))
            return tensordict
        return out

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            f"{type(self).__name__} relabels stored transitions: use it as a replay-buffer "
            "transform or call it on collector batches, not inside a TransformedEnv."
        )

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        """Episode bookkeeping on ``extend``: group, hold back unfinished episodes, stamp."""
        if tensordict.ndim == 0:
            raise ValueError(f"{type(self).__name__} needs whole episodes: use rb.extend(batch), not rb.add().")
        if self.storage is None:
            # a TorchRL replay buffer does not tell its transforms which buffer holds them: fail
            # at the first write rather than at the first sample
            raise RuntimeError(
                f"{type(self).__name__} in a replay buffer gathers relabel goals from the buffer's "
                "storage, which it does not know yet: call transform.register_storage(rb) once the "
                "buffer is built (or build it with torchrl_herdt.data.make_her_replay_buffer)."
            )
        td = tensordict.reshape(-1) if tensordict.ndim != 1 else tensordict
        self._check_goals(td)
        td = td.exclude(self.bookkeeping_key, self.index_key)
        if self.recompute_reward:
            stored = td.get(self.reward_key)
            td = self._relabel(
                td, td.get(self.desired_goal_key), torch.ones(td.shape[0], dtype=torch.bool, device=td.device)
            )
            changed = (stored != td.get(self.reward_key)).float().mean()
            if not self._warned_convention and float(changed) > 0.01:
                self.__dict__["_warned_convention"] = True
                warnings.warn(
                    f"{type(self).__name__}: {float(changed):.0%} of the stored rewards differ from "
                    f"reward_fn={self.reward_fn!r} against the rows' own goals (another reward "
                    "convention?); the buffer keeps reward_fn's, as for the relabelled rows.",
                    stacklevel=2,
                )
        pending = self._pending
        if pending is not None:
            try:
                td = torch.cat([pending.to(td.device), td], 0)
            except Exception as err:  # key sets or shapes differ from the held-back rows
                raise ValueError(
                    f"{type(self).__name__}: cannot continue the {pending.shape[0]} held-back "
                    f"rows of unfinished episodes with this batch (different keys or shapes): {err}"
                ) from err
        layout = episode_layout(self._flat_done(td), self._flat_traj(td))
        perm = layout["perm"]
        if not torch.equal(perm, torch.arange(perm.numel(), device=perm.device)):
            td = td[perm]
        complete = layout["complete"]
        step, steps_left = layout["step"], layout["steps_left"]
        storage = self.storage
        if storage is not None:  # fail before touching the held-back rows
            longest = int((step + steps_left).max()) + 1
            held_rows = int((~complete).sum())
            if longest > storage.max_size or held_rows > storage.max_size:
                raise ValueError(
                    f"{type(self).__name__}: an episode of {longest} steps or {held_rows} rows "
                    f"of unfinished episodes exceed the storage capacity {storage.max_size}; "
                    f"check {self.done_key!r}."
                )
        if bool(complete.all()):
            self.__dict__["_pending"] = None
        else:
            self.__dict__["_pending"] = td[~complete]
            td, step, steps_left = td[complete], step[complete], steps_left[complete]
        if td.shape[0] == 0:
            return None
        # renumber the complete episodes 0..E-1 after the running count
        first = step == 0
        episode = self.episode_count.to(step.device) + first.cumsum(0) - 1
        self.episode_count += int(first.sum())
        td.set(self.bookkeeping_key, torch.stack([step, steps_left, episode], -1))
        return td

    # ------------------------------------------------------------------ state
    def get_extra_state(self) -> dict[str, Any]:
        """The held-back rows (a nested dict of tensors), saved with the ``state_dict``."""
        pending = self._pending
        if pending is None:
            return {"pending_rows": 0}
        return {"pending_rows": pending.shape[0], "pending": pending.to_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        """Restores the held-back rows written by :meth:`get_extra_state`."""
        rows = int(state.get("pending_rows", 0))
        pending = None if rows == 0 else TensorDict(state["pending"], batch_size=[rows])
        self.__dict__["_pending"] = pending

    def empty_pending(self) -> None:
        """Drops the held-back rows of unfinished episodes (e.g. after a collector reset)."""
        self.__dict__["_pending"] = None

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(strategy={self.strategy!r}, her_ratio={self.her_ratio}, "
            f"reward_fn={self.reward_fn!r}, achieved_goal_key={self.achieved_goal_key!r}, "
            f"desired_goal_key={self.desired_goal_key!r}, reward_key={self.reward_key!r}, "
            f"success_key={self.success_key!r}, done_key={self.done_key!r}, "
            f"traj_key={self.traj_key!r}, recompute_reward={self.recompute_reward}, "
            f"storage_bound={self.storage is not None})"
        )
