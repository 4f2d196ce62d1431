"""Warm-up entry points: sample (start, target) pairs from a goal env and evolve trees."""

from __future__ import annotations

import dataclasses
import math

import torch

from torchrl_herdt.trees.evolution import WarmupResult, evolve_trees
from torchrl_herdt.trees.evolution_config import EvolutionConfig
from torchrl_herdt.trees.goal_grid import GoalGrid

__all__ = ["blocked_cells_for_pairs", "sample_start_target_pairs", "warm_up", "grid_for_pairs"]


def sample_start_target_pairs(
    env,
    num_pairs: int,
    *,
    dims=None,
    achieved_goal_key="achieved_goal",
    desired_goal_key="desired_goal",
) -> tuple[torch.Tensor, torch.Tensor]:
    """Reset a TorchRL goal env until ``num_pairs`` (start, target) pairs are collected.

    A start is the ``achieved_goal`` at reset (e.g. the object's position) and its target the
    ``desired_goal``; a batched env contributes one pair per batch element per reset.

    Args:
        env (EnvBase): any TorchRL env with goal keys.
        num_pairs (int): how many pairs ``K``.

    Keyword Args:
        dims (sequence of int, optional): goal coordinates to keep, e.g. ``(0, 1)`` for the
            table plane. Defaults to all.
        achieved_goal_key, desired_goal_key (NestedKey): the goal keys (Fetch defaults).

    Returns:
        ``(starts, targets)`` float ``[K, D]``.

    Examples:
        >>> from torchrl_herdt.envs.point import PointGoalEnv
        >>> starts, targets = sample_start_target_pairs(PointGoalEnv(2, seed=0), 5)
        >>> starts.shape, targets.shape
        (torch.Size([5, 2]), torch.Size([5, 2]))
    """
    if isinstance(num_pairs, bool) or not isinstance(num_pairs, int) or num_pairs < 1:
        raise ValueError(f"num_pairs must be a positive int, got {num_pairs!r}.")
    batch = max(1, math.prod(env.batch_size))
    starts, targets = [], []
    for _ in range(math.ceil(num_pairs / batch)):
        td = env.reset()
        for key, out in ((achieved_goal_key, starts), (desired_goal_key, targets)):
            value = td.get(key, None)
            if value is None:
                raise KeyError(f"the env's reset output has no {key!r} entry (keys: {list(td.keys(True))}).")
            out.append(value.reshape(-1, value.shape[-1]))
    starts = torch.cat(starts)[:num_pairs]
    targets = torch.cat(targets)[:num_pairs]
    if dims is not None:
        dims = list(dims)
        if any(d < 0 or d >= starts.shape[-1] for d in dims):
            raise ValueError(f"dims {dims} out of range for {starts.shape[-1]}-D goals.")
        starts, targets = starts[:, dims], targets[:, dims]
    return starts.to(torch.float32), targets.to(torch.float32)


def grid_for_pairs(starts: torch.Tensor, targets: torch.Tensor, *, cells: int = 20, pad: float = 0.1) -> GoalGrid:
    """A :class:`GoalGrid` over the box spanned by the pairs, widened by ``pad`` of its extent
    on each side (at least 1 cm)."""
    points = torch.cat([starts, targets]).to(torch.float64)
    low, high = points.min(0).values, points.max(0).values
    margin = ((high - low) * pad).clamp_min(0.01)
    return GoalGrid.from_bounds(low - margin, high + margin, cells=cells)


def blocked_cells_for_pairs(
    grid: GoalGrid, obstacles, starts: torch.Tensor, targets: torch.Tensor, *, margin: float = 0.0
) -> torch.Tensor | None:
    """The grid cells the ``obstacles`` occupy, less those of the pairs' own starts and targets.

    A start or target is where an object was seen (or is to be put), so its cell is open even
    where a coarse cell also overlaps an obstacle's edge.

    Args:
        grid (GoalGrid): the mapping.
        obstacles (iterable): boxes, as :meth:`GoalGrid.cells_in_boxes` takes them.
        starts, targets (Tensor): positions ``[K, grid.dim]``.

    Keyword Args:
        margin (float, optional): see :meth:`GoalGrid.cells_in_boxes`. Defaults to ``0``.

    Returns:
        bool ``[cells] * D``, or ``None`` when there are no obstacles.

    Examples:
        >>> grid = GoalGrid([0.0, 0.0], 0.1)
        >>> wall = [((0.0, 0.5), (1.5, 0.6))]  # a wall across y = 0.55, open at x >= 1.5
        >>> blocked = blocked_cells_for_pairs(grid, wall, torch.tensor([[0.05, 0.25]]), torch.tensor([[0.05, 0.85]]))
        >>> blocked.sum(0)[5].item(), blocked[15:, 5].any().item()
        (15, False)
    """
    obstacles = list(obstacles)
    if not obstacles:
        return None
    blocked = grid.cells_in_boxes(obstacles, margin=margin)
    for cells in (grid.to_cell(starts), grid.to_cell(targets)):
        blocked[cells.unbind(-1)] = False
    return blocked


def warm_up(
    starts: torch.Tensor,
    targets: torch.Tensor,
    grid: GoalGrid,
    *,
    config: EvolutionConfig | None = None,
    seed: int = 0,
    obstacles=(),
) -> WarmupResult:
    """Map continuous (start, target) pairs ``[K, D]`` through ``grid`` and evolve their trees.

    With ``obstacles`` the grid's cells they occupy are blocked (a move into one stays put;
    :func:`blocked_cells_for_pairs`), so the trees walk around them.

    Args:
        starts, targets (Tensor): positions ``[K, grid.dim]``.
        grid (GoalGrid): the mapping (its ``cells`` overrides ``config.cells``).

    Keyword Args:
        config (EvolutionConfig, optional): authors' defaults if omitted.
        seed (int, optional): evolution seed. Defaults to 0.
        obstacles (iterable, optional): boxes in goal coordinates, as
            :meth:`GoalGrid.cells_in_boxes` takes them (a task's
            ``task.obstacles_of(goal_distribution)``). Defaults to none.

    Returns:
        :class:`~torchrl_herdt.trees.evolution.WarmupResult`.

    Examples:
        >>> grid = GoalGrid([0.0, 0.0], 0.1)
        >>> cfg = EvolutionConfig(population_size=4, generations=1, episodes=2)
        >>> warm_up(torch.tensor([[0.25, 0.25]]), torch.tensor([[0.45, 0.25]]), grid, config=cfg).trees.num_tracks
        1
    """
    config = EvolutionConfig() if config is None else config
    if starts.shape[-1] != grid.dim or targets.shape[-1] != grid.dim:
        raise ValueError(
            f"starts and targets must have shape [K, {grid.dim}] for this grid, got "
            f"{tuple(starts.shape)} and {tuple(targets.shape)}; select coordinates with dims=."
        )
    config = dataclasses.replace(config, cells=grid.cells)
    blocked = blocked_cells_for_pairs(grid, obstacles, starts, targets)
    return evolve_trees(grid.to_cell(starts), grid.to_cell(targets), config=config, seed=seed, blocked=blocked)
