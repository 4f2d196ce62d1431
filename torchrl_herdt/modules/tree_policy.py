"""A TensorDict module that walks decision trees on a goal grid (DESIGN 4.6)."""

from __future__ import annotations

from typing import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from torchrl_herdt.trees.grid_world import ACTION_DIRECTIONS
from torchrl_herdt.trees.goal_conditioned import relative_cells
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.tree import DecisionTree

__all__ = ["TreePolicy"]


class TreePolicy(TensorDictModuleBase):
    """Reads a goal-space position, maps it to a grid cell and writes the tree's grid action.

    The action index follows the paper's Table 2 (0:+x 1:-x 2:+y 3:-y 4:+z 5:-z) and the
    direction is its unit vector ``e_a`` in the position's dtype. A position with more
    coordinates than the grid (a 3-D Fetch goal on the 2-D table grid) uses its first
    ``grid.dim`` coordinates and gets a zero direction in the others. With several tracks
    (one tree per curriculum track), ``track_key`` names a long entry ``[*B]`` (or ``[*B, 1]``)
    choosing each sample's tree.

    Args:
        tree (DecisionTree): the tree(s); ``tree.input_dim`` must equal ``grid.dim``.
        grid (GoalGrid): the position-to-cell mapping.

    Keyword Args:
        in_keys (sequence of NestedKey, optional): the position key. Defaults to
            ``("achieved_goal",)``.
        out_keys (sequence of NestedKey, optional): action and direction keys. Defaults to
            ``("tree_action", "tree_direction")``.
        track_key (NestedKey, optional): key of the track index. Defaults to ``"track"`` when
            the tree holds several tracks and to none for a single tree.
        target_key (NestedKey, optional): for a goal-conditioned tree
            (:mod:`~torchrl_herdt.trees.goal_conditioned`), the key of the goal-space target it
            walks to: the tree then reads the position's cell relative to the target's,
            ``cell - target_cell + (cells - 1)``. ``None`` (default): the tree reads cells.

    Examples:
        >>> from tensordict import TensorDict
        >>> tree = DecisionTree(torch.tensor([[0]]), torch.tensor([[0]]), torch.tensor([[9]]),
        ...     torch.tensor([[-1]]), torch.tensor([[-2]]), torch.tensor([[0, 2]]), torch.tensor([1]),
        ...     input_dim=2)
        >>> policy = TreePolicy(tree, GoalGrid.authors_preset(2))
        >>> td = policy(TensorDict({"achieved_goal": torch.tensor([[0.75, 0.95, 0.42]])}, [1]))
        >>> td["tree_action"], td["tree_direction"]
        (tensor([0]), tensor([[1., 0., 0.]]))
    """

    def __init__(
        self,
        tree: DecisionTree,
        grid: GoalGrid,
        *,
        in_keys: Sequence = ("achieved_goal",),
        out_keys: Sequence = ("tree_action", "tree_direction"),
        track_key=None,
        target_key=None,
    ) -> None:
        super().__init__()
        if not isinstance(tree, DecisionTree):
            raise TypeError(f"tree must be a DecisionTree, got {type(tree).__name__}.")
        if not isinstance(grid, GoalGrid):
            raise TypeError(f"grid must be a GoalGrid, got {type(grid).__name__}.")
        if tree.input_dim != grid.dim:
            raise ValueError(f"the tree reads {tree.input_dim}-D cells but the grid is {grid.dim}-D.")
        in_keys = [in_keys] if isinstance(in_keys, str) else list(in_keys)
        out_keys = [out_keys] if isinstance(out_keys, str) else list(out_keys)
        if len(in_keys) != 1:
            raise ValueError(f"in_keys must hold exactly one position key, got {in_keys}.")
        if len(out_keys) != 2:
            raise ValueError(f"out_keys must hold (action key, direction key), got {out_keys}.")
        self.position_key = in_keys[0]
        if track_key is None and tree.num_tracks > 1:
            track_key = "track"
        self.track_key = track_key
        self.target_key = target_key
        self.in_keys = in_keys + [k for k in (track_key, target_key) if k is not None]
        self.out_keys = out_keys
        self.tree = tree
        self.grid = grid
        self.register_buffer("directions", ACTION_DIRECTIONS.clone())

    @property
    def num_tracks(self) -> int:
        return self.tree.num_tracks

    def act(self, position: torch.Tensor, track: torch.Tensor | None = None, target: torch.Tensor | None = None):
        """``(action long [*B], direction [*B, Dp])`` for positions ``[*B, Dp]``, ``Dp >= grid.dim``
        (and, for a goal-conditioned tree, targets of the same shape)."""
        if not isinstance(position, torch.Tensor) or position.ndim == 0 or position.shape[-1] < self.grid.dim:
            shape = tuple(position.shape) if isinstance(position, torch.Tensor) else type(position).__name__
            raise ValueError(
                f"{self.position_key!r} must have shape [*B, D] with D >= {self.grid.dim} (the grid's dim), got {shape}."
            )
        cells = self.grid.to_cell(position[..., : self.grid.dim])
        if self.target_key is not None:
            if target is None:
                raise ValueError("a goal-conditioned TreePolicy needs the target (target_key) of every position.")
            cells = relative_cells(cells, self.grid.to_cell(target[..., : self.grid.dim]), self.grid.cells)
        if track is not None:
            track = torch.as_tensor(track, device=position.device)
            if track.shape == (*position.shape[:-1], 1):
                track = track.squeeze(-1)
        action = self.tree(cells, track)
        width = position.shape[-1]
        direction = self.directions[action]  # [*B, 3]
        if width <= 3:
            direction = direction[..., :width]
        else:
            pad = torch.zeros(*direction.shape[:-1], width - 3, dtype=direction.dtype, device=direction.device)
            direction = torch.cat([direction, pad], -1)
        dtype = position.dtype if position.is_floating_point() else torch.get_default_dtype()
        return action, direction.to(dtype)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        position = tensordict.get(self.position_key, None)
        if position is None:
            raise KeyError(f"TreePolicy needs the key {self.position_key!r} in the input tensordict.")
        track = None
        if self.track_key is not None:
            track = tensordict.get(self.track_key, None)
            if track is None:
                raise KeyError(f"TreePolicy needs the track key {self.track_key!r} in the input tensordict.")
        target = None
        if self.target_key is not None:
            target = tensordict.get(self.target_key, None)
            if target is None:
                raise KeyError(f"TreePolicy needs the target key {self.target_key!r} in the input tensordict.")
        action, direction = self.act(position, track, target)
        tensordict.set(self.out_keys[0], action)
        tensordict.set(self.out_keys[1], direction)
        return tensordict

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(in_keys={self.in_keys}, out_keys={self.out_keys}, "
            f"num_tracks={self.num_tracks}, grid={self.grid!r})"
        )
