import pytest
import torch

from torchrl_herdt.trees.goal_grid import GoalGrid


def test_floor_mapping_and_clamp():
    grid = GoalGrid([1.0, 0.5], 0.05)
    pos = torch.tensor([[1.0, 0.5], [1.049, 0.551], [0.0, 9.0]])
    assert grid.to_cell(pos).tolist() == [[0, 0], [0, 1], [0, 19]]


def test_authors_preset_is_ceil_10x():
    grid = GoalGrid.authors_preset(3)
    pos = torch.tensor([[1.3, 0.75, 0.42], [0.81, 1.0, 0.0]], dtype=torch.float32)
    assert grid.to_cell(pos).tolist() == [[13, 8, 5], [9, 10, 0]]


@pytest.mark.parametrize("rounding", ["floor", "ceil"])
@pytest.mark.parametrize("dim", [2, 3])
def test_round_trip_batched(dim, rounding):
    grid = GoalGrid([0.2] * dim, 0.03, 20, rounding=rounding)
    cells = torch.randint(0, 20, (4, 5, dim))
    back = grid.to_cell(grid.to_position(cells))
    assert back.shape == (4, 5, dim)
    assert torch.equal(back, cells)


def test_from_bounds_covers_box():
    grid = GoalGrid.from_bounds([1.0, 0.4], [1.6, 1.2], cells=20)
    assert grid.to_cell(torch.tensor([[1.0, 0.4], [1.6, 1.2]])).tolist() == [[0, 0], [19, 19]]
    assert torch.allclose(grid.high, torch.tensor([1.6, 1.2], dtype=torch.float64))


def test_errors_name_shape_and_values():
    grid = GoalGrid([0.0, 0.0], 0.1)
    with pytest.raises(ValueError, match=r"\[\*B, 2\]"):
        grid.to_cell(torch.zeros(3, 3))
    with pytest.raises(ValueError, match="cell_size"):
        GoalGrid([0.0, 0.0], -0.1)
    with pytest.raises(ValueError, match="rounding"):
        GoalGrid([0.0, 0.0], 0.1, rounding="round")
    with pytest.raises(ValueError, match="high"):
        GoalGrid.from_bounds([0.0, 0.0], [0.0, 1.0])


def test_buffers_and_repr():
    grid = GoalGrid([0.0, 0.0, 0.0], 0.1)
    assert set(dict(grid.named_buffers())) == {"low", "cell_size"}
    assert "cells=20" in repr(grid) and grid.dim == 3 and grid.cells == 20


def test_the_cells_are_described_in_words_with_their_size_and_origin():
    # what tree.png's title says a threshold counts: the cell size per axis in cm, the origin in m
    fitted = GoalGrid.from_bounds([1.05, 0.40, 0.42], [1.55, 0.90, 0.92], cells=20)
    assert fitted.describe_cells() == "grid cells of 2.5 cm x 2.5 cm x 2.5 cm from (1.05, 0.40, 0.42) m"
    # per-axis sizes, and an origin finer than a centimetre keeps its millimetres
    assert GoalGrid([1.0523, 0.4], [0.03, 0.04]).describe_cells() == "grid cells of 3 cm x 4 cm from (1.052, 0.400) m"
    # the authors' ceil mapping: the first cell past the origin is cell 1, not 0
    assert (
        GoalGrid.authors_preset(2).describe_cells()
        == "grid cells of 10 cm x 10 cm from (0.00, 0.00) m, the first numbered 1"
    )
    assert (
        GoalGrid([-1.0, -1.0], 0.1).describe_cells(unit="units")
        == "grid cells of 0.1 units x 0.1 units from (-1.00, -1.00) units"
    )
