"""Episode layout of flat transition batches: shared by the HER relabelling and the energy scoring.

A replay buffer stores transitions as flat rows; these helpers find the episodes in such a
batch (by trajectory id when several envs wrote interleaved rows, by done flags otherwise),
vectorised, with no Python loop over rows or episodes.
"""

from __future__ import annotations

import torch
from tensordict.utils import NestedKey, unravel_key

__all__ = ["episode_layout", "next_key", "row_done", "row_traj"]


def next_key(key: NestedKey) -> tuple[str, ...]:
    """The key under ``"next"``: ``"reward"`` -> ``("next", "reward")``.

    The package's options name step outputs as TorchRL's losses do: the entry under
    ``"next"`` (``reward_key="reward"``, ``done_key="done"``), never the full key.

    Raises:
        ValueError: ``key`` already starts with ``"next"``.
    """
    key = unravel_key(key)
    parts = key if isinstance(key, tuple) else (key,)
    if parts[0] == "next":
        raise ValueError(
            f"name the entry under 'next' ({parts[1:] if len(parts) > 2 else parts[-1]!r}), not the full key {key!r}."
        )
    return ("next",) + parts


def episode_layout(done: torch.Tensor, traj: torch.Tensor | None) -> dict[str, torch.Tensor]:
    """Episode bookkeeping of a flat batch of ``n`` transitions (vectorised).

    Rows are ordered by a stable sort on ``traj`` (when given) so that each episode is
    contiguous and in time order; an episode ends where the trajectory id changes, at a
    done flag, or at the end of the batch. All outputs but ``perm`` refer to the sorted
    order.
    """
    n = done.shape[0]
    pos = torch.arange(n, device=done.device)
    if traj is not None:
        perm = torch.argsort(traj, stable=True)
        traj_s = traj[perm]
        done_s = done[perm]
        new_traj = traj_s[1:] != traj_s[:-1]
    else:
        perm = pos
        done_s = done
        new_traj = torch.zeros(max(n - 1, 0), dtype=torch.bool, device=done.device)
    start = torch.ones(n, dtype=torch.bool, device=done.device)
    start[1:] = new_traj | done_s[:-1]
    end = torch.ones(n, dtype=torch.bool, device=done.device)
    end[:-1] = start[1:]
    episode = start.cumsum(0) - 1
    first = pos[start][episode]
    last = pos[end][episode]
    return {
        "perm": perm,
        "episode": episode,
        "step": pos - first,
        "steps_left": last - pos,
        "complete": done_s[last],
    }


def row_done(done: torch.Tensor, n: int) -> torch.Tensor:
    """``[n]`` end-of-episode flags of ``n`` flat rows (any trailing dims of the flag reduced)."""
    return done.reshape(n, -1).any(-1)


def row_traj(traj: torch.Tensor | None, n: int) -> torch.Tensor | None:
    """``[n]`` trajectory ids of ``n`` flat rows, or ``None``."""
    return None if traj is None else traj.reshape(n, -1)[:, 0]
