"""Mapping between continuous goal-space positions and integer grid cells (DESIGN 4.3)."""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["GoalGrid"]

_ROUNDINGS = ("floor", "ceil")


def _as_vector(value, name: str) -> torch.Tensor:
    tensor = torch.as_tensor(value, dtype=torch.float64).detach().clone()
    if tensor.ndim > 1:
        raise ValueError(f"{name} must be a scalar or a 1-D sequence, got shape {tuple(tensor.shape)}.")
    if not torch.isfinite(tensor).all():
        raise ValueError(f"{name} must be finite, got {tensor.tolist()}.")
    return tensor.reshape(-1)


class GoalGrid(nn.Module):
    """A regular grid over a box of goal space: positions to integer cells and back.

    Cell ``c`` along a dimension covers ``[low + c * cell_size, low + (c + 1) * cell_size)``
    with ``rounding="floor"``, and ``(low + (c - 1) * cell_size, low + c * cell_size]`` with
    ``rounding="ceil"`` (the authors' ``ceil(10 * x)`` mapping is ``low=0``,
    ``cell_size=0.1``, ``rounding="ceil"``, see :meth:`authors_preset`). Cells are clamped to
    ``[0, cells - 1]`` so that positions outside the box land on the border cells. The
    arithmetic runs in float64 so that ``ceil(10 * 1.3)`` is 13, not 14.

    Args:
        low (sequence of float or Tensor): the box corner, one value per goal dimension (its
            length sets :attr:`dim`).
        cell_size (float or sequence of float): edge length of a cell, shared by all
            dimensions or one per dimension. Must be positive.
        cells (int, optional): number of cells per dimension. Defaults to ``20`` (the
            grammar's constants are ``0..19``).

    Keyword Args:
        rounding (str, optional): ``"floor"`` (default) or ``"ceil"``.

    Examples:
        >>> grid = GoalGrid([0.0, 0.0], 0.1)
        >>> grid.to_cell(torch.tensor([[0.05, 0.31], [5.0, -1.0]]))
        tensor([[ 0,  3],
                [19,  0]])
        >>> grid.to_position(torch.tensor([[0, 3]]))
        tensor([[0.0500, 0.3500]])
        >>> GoalGrid.authors_preset(3).to_cell(torch.tensor([1.3, 0.75, 0.42]))
        tensor([13,  8,  5])
    """

    def __init__(self, low, cell_size, cells: int = 20, *, rounding: str = "floor") -> None:
        super().__init__()
        low_t = _as_vector(low, "low")
        if low_t.numel() not in (2, 3):
            raise ValueError(f"low must have 2 or 3 entries (a 2-D or 3-D grid), got {low_t.numel()}.")
        size_t = _as_vector(cell_size, "cell_size")
        if size_t.numel() == 1:
            size_t = size_t.expand(low_t.numel()).clone()
        if size_t.numel() != low_t.numel():
            raise ValueError(
                f"cell_size must be a scalar or have {low_t.numel()} entries like low, got {size_t.numel()}."
            )
        if not (size_t > 0).all():
            raise ValueError(f"cell_size must be positive, got {size_t.tolist()}.")
        if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
            raise ValueError(f"cells must be a positive int, got {cells!r}.")
        if rounding not in _ROUNDINGS:
            raise ValueError(f"rounding must be one of {_ROUNDINGS}, got {rounding!r}.")
        self._cells = int(cells)
        self.rounding = rounding
        self.register_buffer("low", low_t)
        self.register_buffer("cell_size", size_t)

    @property
    def dim(self) -> int:
        """Number of goal dimensions (2 or 3)."""
        return self.low.numel()

    @property
    def cells(self) -> int:
        """Number of cells per dimension."""
        return self._cells

    @property
    def high(self) -> torch.Tensor:
        """The far corner of the box, ``low + cells * cell_size`` (float64)."""
        return self.low + self._cells * self.cell_size

    @classmethod
    def from_bounds(cls, low, high, cells: int = 20, *, rounding: str = "floor") -> "GoalGrid":
        """A grid of ``cells`` cells per dimension spanning the box ``[low, high]``.

        Args:
            low (sequence of float or Tensor): lower corner ``[D]``.
            high (sequence of float or Tensor): upper corner ``[D]``, strictly above ``low``.
            cells (int, optional): cells per dimension. Defaults to ``20``.

        Keyword Args:
            rounding (str, optional): see :class:`GoalGrid`. Defaults to ``"floor"``.

        Examples:
            >>> GoalGrid.from_bounds([1.0, 0.4], [1.6, 1.2], cells=20).cell_size
            tensor([0.0300, 0.0400], dtype=torch.float64)
        """
        low_t = _as_vector(low, "low")
        high_t = _as_vector(high, "high")
        if low_t.shape != high_t.shape:
            raise ValueError(f"low and high must have the same length, got {low_t.numel()} and {high_t.numel()}.")
        if not (high_t > low_t).all():
            raise ValueError(f"high must be strictly above low, got low={low_t.tolist()}, high={high_t.tolist()}.")
        if isinstance(cells, bool) or not isinstance(cells, int) or cells < 1:
            raise ValueError(f"cells must be a positive int, got {cells!r}.")
        return cls(low_t, (high_t - low_t) / cells, cells, rounding=rounding)

    @classmethod
    def authors_preset(cls, dim: int, cells: int = 20) -> "GoalGrid":
        """The authors' mapping: cell ``ceil(10 * x)`` in world coordinates (10 cm cells).

        Args:
            dim (int): 2 (table plane) or 3.
            cells (int, optional): cells per dimension. Defaults to ``20``.

        Examples:
            >>> GoalGrid.authors_preset(2).to_cell(torch.tensor([1.34, 0.75]))
            tensor([14,  8])
        """
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}.")
        return cls([0.0] * dim, 0.1, cells, rounding="ceil")

    def _check(self, tensor: torch.Tensor, name: str) -> None:
        if not isinstance(tensor, torch.Tensor):
            raise TypeError(f"{name} must be a torch.Tensor, got {type(tensor).__name__}.")
        if tensor.ndim == 0 or tensor.shape[-1] != self.dim:
            raise ValueError(
                f"{name} must have shape [*B, {self.dim}] for this {self.dim}-D GoalGrid, got {tuple(tensor.shape)}."
            )

    def to_cell(self, position: torch.Tensor) -> torch.Tensor:
        """Integer cell ``long [*B, D]`` of each position ``[*B, D]``, clamped to the grid."""
        self._check(position, "position")
        scaled = (position.to(torch.float64) - self.low) / self.cell_size
        # A tolerance of the input's precision keeps float32 positions on their nominal cell
        # (float32 1.6 is 1.60000002: ceil(10 * x) must still give 16).
        tol = 1e-9 if position.dtype == torch.float64 else 1e-5
        if self.rounding == "floor":
            cell = torch.floor(scaled + tol)
        else:
            cell = torch.ceil(scaled - tol)
        return cell.clamp_(0, self._cells - 1).to(torch.long)

    def to_position(self, cell: torch.Tensor) -> torch.Tensor:
        """Centre ``[*B, D]`` of each cell ``[*B, D]`` (float32 for integer cells)."""
        self._check(cell, "cell")
        offset = 0.5 if self.rounding == "floor" else -0.5
        position = self.low + (cell.to(torch.float64) + offset) * self.cell_size
        dtype = cell.dtype if cell.is_floating_point() else torch.get_default_dtype()
        return position.to(dtype)

    def cells_in_boxes(self, boxes, *, margin: float = 0.0) -> torch.Tensor:
        """The cells an obstacle occupies: bool ``[cells] * D``, True where a cell overlaps a box.

        A cell is blocked when its extent and a box's overlap with positive volume (touching
        faces do not count); only the grid's ``D`` leading coordinates of a box are read, so a
        3-D obstacle blocks its footprint on a 2-D table grid. Feed the mask to the grid world
        (:class:`~torchrl_herdt.trees.grid_world.GridWorld`, ``blocked=``) or to the warm-up.

        Args:
            boxes (iterable): axis-aligned boxes in goal coordinates, each an object with
                ``low`` and ``high`` corners (such as
                :class:`~torchrl_herdt.envs.obstacle.ObstacleBox`) or a ``(low, high)`` pair.

        Keyword Args:
            margin (float, optional): grow every box by this much on each side first (e.g. the
                half-width of the object the goals are the positions of). Defaults to ``0``.

        Examples:
            >>> grid = GoalGrid.authors_preset(2)  # 10 cm cells, cell c covers (c - 1, c] / 10
            >>> blocked = grid.cells_in_boxes([((1.15, 0.675, 0.40), (1.35, 0.725, 0.48))])
            >>> blocked.nonzero().tolist()
            [[12, 7], [12, 8], [13, 7], [13, 8], [14, 7], [14, 8]]
        """
        if not margin >= 0:
            raise ValueError(f"margin must be non-negative, got {margin!r}.")
        blocked = torch.zeros((self._cells,) * self.dim, dtype=torch.bool, device=self.low.device)
        index = torch.arange(self._cells, device=self.low.device, dtype=torch.float64)
        # each cell's extent along every axis, [D, cells] (ceil rounding: cell c ends at low + c * size)
        start = index + (0.0 if self.rounding == "floor" else -1.0)
        lo = self.low[:, None] + start * self.cell_size[:, None]
        hi = lo + self.cell_size[:, None]
        for box in boxes:
            low, high = (box.low, box.high) if hasattr(box, "low") else box
            low_t, high_t = _as_vector(low, "a box's low"), _as_vector(high, "a box's high")
            if low_t.numel() < self.dim or high_t.numel() < self.dim:
                raise ValueError(f"a box must have at least {self.dim} coordinates, got {low_t.tolist()}.")
            low_t, high_t = low_t[: self.dim] - margin, high_t[: self.dim] + margin
            if not (high_t > low_t).all():
                raise ValueError(f"a box's high must lie above its low, got {low_t.tolist()} and {high_t.tolist()}.")
            # the box overlaps cell c along axis d when lo < high and hi > low; a cell is
            # blocked where that holds along every axis (the outer product of the axes' masks)
            overlap = (lo < high_t[:, None]) & (hi > low_t[:, None])  # [D, cells]
            mask = overlap[0]
            for d in range(1, self.dim):
                mask = mask.unsqueeze(-1) & overlap[d]
            blocked |= mask
        return blocked

    def describe_cells(self, *, unit: str = "m") -> str:
        """In words, what a tree's threshold (a cell number) stands for in goal space: the cells'
        size along each axis and the grid's origin.

        Cells are numbered from the origin ``low`` upwards: cell ``c`` of an axis starts
        ``c`` cell sizes past the origin, or ends there with ``rounding="ceil"`` (the authors'
        mapping, whose first cell past the origin is cell 1). Sizes in metres read in cm.

        Keyword Args:
            unit (str, optional): the goal space's unit. Defaults to ``"m"``.

        Examples:
            >>> GoalGrid([1.05, 0.4, 0.42], 0.025).describe_cells()
            'grid cells of 2.5 cm x 2.5 cm x 2.5 cm from (1.05, 0.40, 0.42) m'
            >>> GoalGrid.authors_preset(2).describe_cells()
            'grid cells of 10 cm x 10 cm from (0.00, 0.00) m, the first numbered 1'
            >>> GoalGrid([-1.0, -1.0], [0.1, 0.05]).describe_cells(unit="units")
            'grid cells of 0.1 units x 0.05 units from (-1.00, -1.00) units'
        """
        sizes = self.cell_size.tolist()
        if unit == "m":  # cells are centimetres; a round number of them reads best in cm
            size = " x ".join(f"{100 * v:.3g} cm" for v in sizes)
        else:
            size = " x ".join(f"{v:.3g} {unit}" for v in sizes)
        low = self.low.tolist()
        # two decimals (cm in metres) unless the origin has more
        decimals = 2 if all(abs(100 * v - round(100 * v)) < 1e-6 for v in low) else 3
        origin = ", ".join(f"{v:.{decimals}f}" for v in low)
        first = ", the first numbered 1" if self.rounding == "ceil" else ""
        return f"grid cells of {size} from ({origin}) {unit}{first}"

    def extra_repr(self) -> str:
        return (
            f"dim={self.dim}, cells={self._cells}, low={[round(v, 6) for v in self.low.tolist()]}, "
            f"cell_size={[round(v, 6) for v in self.cell_size.tolist()]}, rounding={self.rounding!r}"
        )

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.extra_repr()})"
