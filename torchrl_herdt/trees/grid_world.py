"""Batched grid world of the warm-up stage (paper Sect. 3.1, Table 2, Eq. 5; DESIGN 4.3).

A grid may have blocked cells (an obstacle's, see
:meth:`~torchrl_herdt.trees.goal_grid.GoalGrid.cells_in_boxes`): a move into one stays put,
as a move off the border does, so the evolved trees learn to walk around it.
"""

from __future__ import annotations

import torch

__all__ = [
    "ACTION_DIRECTIONS",
    "GRID_REWARDS",
    "check_blocked",
    "default_episode_length",
    "grid_reward",
    "grid_world_step",
    "GridWorld",
]

#: Unit displacement of each action (paper Table 2): 0:+x 1:-x 2:+y 3:-y 4:+z 5:-z.
ACTION_DIRECTIONS = torch.tensor(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=torch.long
)

#: Reward names: ``"inverse_distance"`` is Eq. 5, ``"negative_distance"`` is ``-||s - g||``.
GRID_REWARDS = ("inverse_distance", "negative_distance")
#: The default grid reward: ``-||s - g||``, what the authors' code uses without obstacles; it
#: evolves trees that reach far more targets than Eq. 5 (88% vs 100% of FetchPush's tracks,
#: 10% vs 80-92% of FetchPickAndPlace's: benchmarks/studies/warm-up.md).
DEFAULT_GRID_REWARD = "negative_distance"


def default_episode_length(dim: int) -> int:
    """Episode length limit of the authors: 100 steps in 2-D, 50 in 3-D."""
    if dim not in (2, 3):
        raise ValueError(f"the grid world is 2-D or 3-D, got dim={dim!r}.")
    return 100 if dim == 2 else 50


def grid_reward(position: torch.Tensor, target: torch.Tensor, *, reward: str = DEFAULT_GRID_REWARD):
    """Reward of arriving at ``position`` with goal ``target`` and whether it is reached.

    Eq. 5 as DESIGN 4.3 reads it: ``+1`` on the target, otherwise ``-1 / (10 * ||s - g||_2)``;
    ``reward="negative_distance"`` gives ``+1`` on the target and ``-||s - g||_2`` elsewhere.

    Args:
        position (Tensor): long cells ``[*B, D]`` (the state after the move).
        target (Tensor): long cells broadcastable to ``position``.

    Keyword Args:
        reward (str, optional): one of :data:`GRID_REWARDS`. Defaults to :data:`DEFAULT_GRID_REWARD`.

    Returns:
        ``(reward float32 [*B], reached bool [*B])``.

    Examples:
        >>> grid_reward(torch.tensor([[0, 0], [3, 4]]), torch.tensor([0, 0]))
        (tensor([ 1., -5.]), tensor([ True, False]))
        >>> grid_reward(torch.tensor([[0, 0], [3, 4]]), torch.tensor([0, 0]), reward="inverse_distance")
        (tensor([ 1.0000, -0.0200]), tensor([ True, False]))
    """
    if reward not in GRID_REWARDS:
        raise ValueError(f"reward must be one of {GRID_REWARDS}, got {reward!r}.")
    diff = (position - target).to(torch.float32)
    distance = torch.linalg.vector_norm(diff, dim=-1)
    reached = distance == 0
    if reward == "inverse_distance":
        value = -1.0 / (10.0 * distance.clamp_min(1.0))
    else:
        value = -distance
    return torch.where(reached, torch.ones_like(value), value), reached


def check_blocked(blocked: torch.Tensor | None, *, dim: int, cells: int) -> torch.Tensor | None:
    """Checks a blocked-cell mask: ``None`` (no obstacle) or bool ``[cells] * dim``, indexed by cell.

    Returns:
        the mask (unchanged), or ``None``.

    Raises:
        TypeError: if it is not a bool tensor.
        ValueError: if its shape is not ``(cells,) * dim``.

    Examples:
        >>> check_blocked(torch.zeros(20, 20, dtype=torch.bool), dim=2, cells=20).shape
        torch.Size([20, 20])
    """
    if blocked is None:
        return None
    if not isinstance(blocked, torch.Tensor) or blocked.dtype != torch.bool:
        raise TypeError(f"blocked must be a bool tensor, got {getattr(blocked, 'dtype', type(blocked).__name__)}.")
    if tuple(blocked.shape) != (cells,) * dim:
        raise ValueError(f"blocked must have shape {(cells,) * dim} (one entry per cell), got {tuple(blocked.shape)}.")
    return blocked


def grid_world_step(
    position: torch.Tensor,
    action: torch.Tensor,
    target: torch.Tensor,
    *,
    cells: int = 20,
    reward: str = DEFAULT_GRID_REWARD,
    blocked: torch.Tensor | None = None,
):
    """One step of many grid worlds at once: move one cell, clip at the border, reward.

    A move into a blocked cell stays put (the agent does not move, and is rewarded for the
    cell it stays in), as a move off the border does.

    Args:
        position (Tensor): long cells ``[*B, D]`` with D in {2, 3}.
        action (Tensor): long actions ``[*B]`` in ``[0, 2 * D)`` (Table 2 order).
        target (Tensor): long target cells broadcastable to ``position``.

    Keyword Args:
        cells (int, optional): cells per dimension; moves are clipped to ``[0, cells - 1]``.
            Defaults to ``20``.
        reward (str, optional): see :func:`grid_reward`.
        blocked (Tensor, optional): bool ``[cells] * D``, the cells no move may enter (see
            :func:`check_blocked`). Defaults to ``None`` (none).

    Returns:
        ``(next_position long [*B, D], reward float32 [*B], reached bool [*B])``.

    Examples:
        >>> pos = torch.tensor([[0, 0], [5, 5]])
        >>> grid_world_step(pos, torch.tensor([1, 0]), torch.tensor([[3, 3], [6, 5]]))[0]
        tensor([[0, 0],
                [6, 5]])
        >>> wall = torch.zeros(20, 20, dtype=torch.bool)
        >>> wall[6, 5] = True
        >>> grid_world_step(pos, torch.tensor([1, 0]), torch.tensor([[3, 3], [6, 5]]), blocked=wall)[0]
        tensor([[0, 0],
                [5, 5]])
    """
    dim = position.shape[-1]
    if dim not in (2, 3):
        raise ValueError(f"position must have shape [*B, 2] or [*B, 3], got {tuple(position.shape)}.")
    if action.shape != position.shape[:-1]:
        raise ValueError(
            f"action must have shape {tuple(position.shape[:-1])} (the position's batch shape), "
            f"got {tuple(action.shape)}."
        )
    directions = ACTION_DIRECTIONS.to(position.device)[: 2 * dim, :dim]
    next_position = (position + directions[action]).clamp_(0, cells - 1)
    if check_blocked(blocked, dim=dim, cells=cells) is not None:
        into_wall = blocked.to(position.device)[next_position.unbind(-1)]
        next_position = torch.where(into_wall.unsqueeze(-1), position, next_position)
    value, reached = grid_reward(next_position, target, reward=reward)
    return next_position, value, reached


class GridWorld:
    """Many independent grid worlds stepping as one tensor operation.

    Each of the ``N`` worlds has its own start and target cell; an episode ends when the agent
    reaches its target (``terminated``) or after ``episode_length`` steps (``truncated``).
    Finished worlds are reset to their start automatically by :meth:`step` when
    ``auto_reset=True``. All worlds share one map of blocked cells (``blocked``), which no
    move enters. Built from robot (start, target) pairs through a
    :class:`~torchrl_herdt.trees.goal_grid.GoalGrid` with :meth:`from_positions`.

    Args:
        starts (Tensor): long start cells ``[N, D]``, D in {2, 3}.
        targets (Tensor): long target cells ``[N, D]``.

    Keyword Args:
        cells (int, optional): cells per dimension. Defaults to ``20``.
        episode_length (int, optional): step limit; defaults to 100 (2-D) / 50 (3-D).
        reward (str, optional): one of :data:`GRID_REWARDS`. Defaults to :data:`DEFAULT_GRID_REWARD`.
        auto_reset (bool, optional): reset finished worlds inside :meth:`step`. Defaults to
            ``False``.
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move may enter; no start or
            target may lie in one. Defaults to ``None`` (none).

    Examples:
        >>> world = GridWorld(torch.tensor([[0, 0]]), torch.tensor([[1, 0]]))
        >>> world.reset()
        tensor([[0, 0]])
        >>> out = world.step(torch.tensor([0]))
        >>> out["reward"], out["terminated"]
        (tensor([1.]), tensor([True]))
    """

    def __init__(
        self,
        starts: torch.Tensor,
        targets: torch.Tensor,
        *,
        cells: int = 20,
        episode_length: int | None = None,
        reward: str = DEFAULT_GRID_REWARD,
        auto_reset: bool = False,
        blocked: torch.Tensor | None = None,
    ) -> None:
        starts = torch.as_tensor(starts)
        targets = torch.as_tensor(targets)
        if starts.ndim != 2 or starts.shape[-1] not in (2, 3):
            raise ValueError(f"starts must have shape [N, 2] or [N, 3], got {tuple(starts.shape)}.")
        if targets.shape != starts.shape:
            raise ValueError(
                f"targets must have the shape of starts {tuple(starts.shape)}, got {tuple(targets.shape)}."
            )
        if starts.is_floating_point() or targets.is_floating_point():
            raise TypeError("starts and targets must be integer cells; map positions with GridWorld.from_positions.")
        if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
            raise ValueError(f"cells must be a positive int, got {cells!r}.")
        for name, value in (("starts", starts), ("targets", targets)):
            if (value < 0).any() or (value >= cells).any():
                raise ValueError(
                    f"{name} must lie in [0, {cells - 1}], got min {value.min().item()} max {value.max().item()}."
                )
        if reward not in GRID_REWARDS:
            raise ValueError(f"reward must be one of {GRID_REWARDS}, got {reward!r}.")
        if check_blocked(blocked, dim=starts.shape[-1], cells=cells) is not None:
            blocked = blocked.to(starts.device)
            for name, value in (("start", starts), ("target", targets)):
                inside = blocked[value.long().unbind(-1)]
                if inside.any():
                    raise ValueError(
                        f"{int(inside.sum())} {name} cell(s) lie in blocked cells, e.g. {value[inside][0].tolist()}."
                    )
        self.blocked = blocked
        self.dim = starts.shape[-1]
        if episode_length is None:
            episode_length = default_episode_length(self.dim)
        if episode_length < 1:
            raise ValueError(f"episode_length must be positive, got {episode_length}.")
        self.starts = starts.to(torch.long)
        self.targets = targets.to(torch.long)
        self.cells = cells
        self.episode_length = int(episode_length)
        self.reward = reward
        self.auto_reset = bool(auto_reset)
        self.num_actions = 2 * self.dim
        self.position = self.starts.clone()
        self.step_count = torch.zeros(starts.shape[0], dtype=torch.long, device=starts.device)

    @classmethod
    def from_positions(cls, starts: torch.Tensor, targets: torch.Tensor, grid, **kwargs) -> "GridWorld":
        """Grid worlds from continuous (start, target) positions ``[N, D]`` mapped by ``grid``."""
        return cls(grid.to_cell(starts), grid.to_cell(targets), cells=grid.cells, **kwargs)

    @property
    def batch_size(self) -> int:
        return self.starts.shape[0]

    def reset(self, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Put all worlds (or those where ``mask [N]`` is True) back at their start."""
        if mask is None:
            self.position = self.starts.clone()
            self.step_count.zero_()
        else:
            self.position = torch.where(mask.unsqueeze(-1), self.starts, self.position)
            self.step_count = torch.where(mask, torch.zeros_like(self.step_count), self.step_count)
        return self.position.clone()

    def step(self, action: torch.Tensor) -> dict:
        """Apply ``action long [N]``; returns a dict of ``position``, ``reward``, ``terminated``,
        ``truncated`` and ``done`` (``[N]``), plus ``next_position`` before any auto-reset."""
        next_position, value, reached = grid_world_step(
            self.position, action, self.targets, cells=self.cells, reward=self.reward, blocked=self.blocked
        )
        self.step_count = self.step_count + 1
        truncated = (self.step_count >= self.episode_length) & ~reached
        done = reached | truncated
        self.position = next_position
        out = {
            "next_position": next_position,
            "reward": value,
            "terminated": reached,
            "truncated": truncated,
            "done": done,
        }
        if self.auto_reset:
            self.reset(done)
        out["position"] = self.position.clone()
        return out

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(batch_size={self.batch_size}, dim={self.dim}, cells={self.cells}, "
            f"episode_length={self.episode_length}, reward={self.reward!r}, auto_reset={self.auto_reset}, "
            f"blocked_cells={0 if self.blocked is None else int(self.blocked.sum())})"
        )
