"""Blocked cells in the warm-up's grid: the grid world, the compiled kernel, the walks and the
evolved trees go around an obstacle."""

import dataclasses
import time

import numpy as np
import pytest
import torch

from torchrl_herdt.envs.obstacle import FETCH_OBSTACLES, ObstacleBox
from torchrl_herdt.trees import (
    EvolutionConfig,
    GoalGrid,
    GridWorld,
    evaluate_trees,
    evolve_trees,
    greedy_walk,
    grid_world_step,
    map_genotypes,
    optimal_returns,
)
from torchrl_herdt.trees.fitness import _grid_cells, _move_table, shortest_path_lengths
from torchrl_herdt.trees.seeding import bracket_genotypes, detour_genotypes, detour_plans
from torchrl_herdt.trees.warmup import blocked_cells_for_pairs, warm_up

PUSH_BOX = FETCH_OBSTACLES["FetchPush"][0]


def _wall_2d(cells=20):
    """A wall across y = 10 from x = 0 to 15: the way round is at x >= 16."""
    blocked = torch.zeros(cells, cells, dtype=torch.bool)
    blocked[:16, 10] = True
    return blocked


def test_a_move_into_a_blocked_cell_stays_put():
    blocked = _wall_2d()
    position = torch.tensor([[5, 9], [5, 11], [16, 9], [15, 9], [15, 9]])
    action = torch.tensor([2, 3, 2, 2, 0])  # +y into the wall, -y into it, +y past it, +y into its end, +x
    nxt, reward, _ = grid_world_step(position, action, torch.tensor([5, 12]), blocked=blocked)
    assert nxt.tolist() == [[5, 9], [5, 11], [16, 10], [15, 9], [16, 9]]
    # a blocked move is rewarded for the cell the agent stays in: -||(5, 9) - (5, 12)||
    torch.testing.assert_close(reward[0], torch.tensor(-3.0))
    # 3-D: a slab at z = 4 is passed only round its edge
    slab = torch.zeros(20, 20, 20, dtype=torch.bool)
    slab[:10, :, 4] = True
    nxt3, _, _ = grid_world_step(
        torch.tensor([[3, 3, 3], [12, 3, 3]]), torch.tensor([4, 4]), torch.zeros(2, 3).long(), blocked=slab
    )
    assert nxt3.tolist() == [[3, 3, 3], [12, 3, 4]]


def test_grid_world_honours_the_wall_and_refuses_starts_inside_it():
    blocked = _wall_2d()
    world = GridWorld(torch.tensor([[5, 9]]), torch.tensor([[5, 12]]), blocked=blocked)
    for _ in range(5):
        out = world.step(torch.tensor([2]))  # straight at the target, through the wall
    assert out["position"].tolist() == [[5, 9]] and not out["terminated"].any()
    with pytest.raises(ValueError, match="start"):
        GridWorld(torch.tensor([[5, 10]]), torch.tensor([[5, 12]]), blocked=blocked)
    with pytest.raises(ValueError, match="target"):
        GridWorld(torch.tensor([[5, 9]]), torch.tensor([[3, 10]]), blocked=blocked)
    with pytest.raises(ValueError, match="shape"):
        GridWorld(torch.tensor([[5, 9]]), torch.tensor([[5, 12]]), blocked=torch.zeros(20, 20, 20, dtype=torch.bool))
    with pytest.raises(TypeError, match="bool"):
        grid_world_step(torch.tensor([[5, 9]]), torch.tensor([2]), torch.tensor([5, 12]), blocked=blocked.long())


@pytest.mark.parametrize("dim", [2, 3])
def test_the_push_box_blocks_its_cells_of_the_authors_grid(dim):
    grid = GoalGrid.authors_preset(dim)  # cell c covers ((c - 1) / 10, c / 10] m
    blocked = grid.cells_in_boxes([PUSH_BOX])
    # x in [1.15, 1.35] m: cells 12-14; y in [0.675, 0.725] m: cells 7-8; z in [0.40, 0.48] m:
    # cell 5 only (cell 4 ends at the table top, 0.40 m, where the box starts: touching, not overlapping)
    expected = {(x, y) for x in (12, 13, 14) for y in (7, 8)}
    if dim == 3:
        expected = {(x, y, 5) for x, y in expected}
    assert {tuple(c) for c in blocked.nonzero().tolist()} == expected
    # the box as a (low, high) pair is the same box; a margin grows it
    assert torch.equal(grid.cells_in_boxes([(PUSH_BOX.low, PUSH_BOX.high)]), blocked)
    grown = grid.cells_in_boxes([PUSH_BOX], margin=0.06)
    assert grown.sum() > blocked.sum() and (grown | blocked).equal(grown)


def test_cells_of_a_box_on_a_fitted_grid_cover_its_footprint():
    grid = GoalGrid.from_bounds([1.05, 0.55], [1.55, 0.95], cells=20)  # 2.5 cm x 2 cm cells
    blocked = grid.cells_in_boxes([ObstacleBox((1.25, 0.70, 0.44), (0.10, 0.025, 0.04))])
    centres = grid.to_position(_grid_cells(2, 20, "cpu")).double()
    inside = (centres > torch.tensor([1.15, 0.675])).all(-1) & (centres < torch.tensor([1.35, 0.725])).all(-1)
    # every cell whose centre is in the box is blocked, and the blocked cells are a box of cells
    assert blocked.reshape(-1)[inside].all()
    xs, ys = blocked.nonzero().unbind(-1)
    assert blocked.sum() == (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1) == 8 * 3


@pytest.mark.parametrize("dim", [2, 3])
def test_python_grid_world_and_numba_kernel_move_alike_through_a_wall(dim):
    pytest.importorskip("numba")
    from torchrl_herdt.trees import leaf_q_kernel

    cells = 8
    gen = torch.Generator().manual_seed(dim)
    blocked = torch.rand((cells,) * dim, generator=gen) < 0.3
    move, states = _move_table(dim, cells, "cpu", blocked)
    num_actions = 2 * dim
    # every (cell, action) once: a one-step walk of a single-leaf tree whose leaf takes the action
    start = torch.arange(cells**dim).repeat_interleave(num_actions)
    action = torch.arange(num_actions).repeat(cells**dim)
    expected, _, _ = grid_world_step(states[start], action, states[start], cells=cells, blocked=blocked)
    n = start.numel()
    nodes = np.zeros((n, 1, 5), np.int64)
    # the kernel's return of a one-step walk is the reward of the cell it arrives at: make that
    # reward the cell's id, so the return says where the kernel moved
    reward = np.arange(cells**dim, dtype=np.float32)
    ret, _ = leaf_q_kernel.greedy_walk(
        nodes,
        np.zeros(n, np.int64),
        states.numpy(),
        move.numpy(),
        reward,
        np.zeros(n, np.int64),
        start.numpy(),
        np.full(n, -1, np.int64),  # no goal: the walk never stops early
        np.ones(n, np.bool_),
        action[:, None].numpy(),
        horizon=1,
    )
    arrived = states[torch.from_numpy(ret).long()]
    assert torch.equal(arrived, expected)
    # the moves into blocked cells are there, and all stay put
    unblocked, _, _ = grid_world_step(states[start], action, states[start], cells=cells)
    into_wall = blocked[unblocked.unbind(-1)]
    assert into_wall.any() and torch.equal(arrived[into_wall], states[start][into_wall])


@pytest.mark.parametrize("dim", [2, 3])
def test_torch_and_numba_evaluations_agree_exactly_on_a_blocked_grid(dim):
    pytest.importorskip("numba")
    gen = torch.Generator().manual_seed(10 + dim)
    n = 200
    arrays = map_genotypes(torch.randint(0, 40001, (n, 100), generator=gen), input_dim=dim, capacity=16)
    blocked = torch.rand((20,) * dim, generator=gen) < 0.2
    free = (~blocked).reshape(-1).nonzero().squeeze(-1)
    pick = lambda: _grid_cells(dim, 20, "cpu")[free[torch.randint(0, free.numel(), (n,), generator=gen)]]  # noqa: E731
    starts, targets = pick(), pick()
    out = {}
    for backend in ("torch", "numba"):
        cfg = EvolutionConfig(epsilon=0.0, episodes=6, backend=backend).resolved(dim)
        fitness, q, _ = evaluate_trees(
            arrays, starts, targets, config=cfg, generator=torch.Generator().manual_seed(1), blocked=blocked
        )
        walk = greedy_walk(arrays, q.argmax(-1), starts, targets, config=cfg, blocked=blocked)
        out[backend] = fitness, q, walk[1], walk[2]
    for a, b in zip(out["torch"], out["numba"]):
        assert torch.equal(a, b)
    # and the wall changes the outcome: the same trees on the open grid learn something else
    open_fitness, _, _ = evaluate_trees(arrays, starts, targets, config=cfg, generator=torch.Generator().manual_seed(1))
    assert not torch.equal(open_fitness, out["numba"][0])


def test_shortest_paths_and_optimal_returns_go_round_the_wall():
    blocked = _wall_2d()
    starts, targets = torch.tensor([[5, 8], [17, 8], [5, 8]]), torch.tensor([[5, 12], [17, 12], [7, 8]])
    # (5, 8) -> (5, 12): 11 steps right to x = 16, 4 up, 11 back; the others are not in the way
    assert shortest_path_lengths(starts, targets, blocked=blocked).tolist() == [26, 4, 2]
    assert shortest_path_lengths(starts, targets).tolist() == [4, 4, 2]  # open grid: Manhattan
    assert shortest_path_lengths(starts, targets, blocked=blocked, max_steps=20).tolist() == [-1, 4, 2]
    walled = torch.zeros(20, 20, dtype=torch.bool)
    walled[:, 10] = True  # a wall with no way round
    assert shortest_path_lengths(starts[:1], targets[:1], blocked=walled).tolist() == [-1]
    best_open = optimal_returns(starts, targets)
    best_walled = optimal_returns(starts, targets, blocked=blocked)
    assert best_walled[0] < best_open[0] and torch.equal(best_walled[1:], best_open[1:])


def test_the_detour_tree_walks_round_the_push_box():
    blocked = GoalGrid.authors_preset(2).cells_in_boxes([PUSH_BOX])
    starts, targets = torch.tensor([[13, 6], [14, 6], [16, 6]]), torch.tensor([[13, 9], [12, 9], [16, 9]])
    ok, axis, comparison, far, waypoint = detour_plans(starts, targets, cells=20, blocked=blocked)
    # the first two run into the box moving +y and split at its far side, y > 8; the third
    # passes it (x = 16) and needs no detour
    assert ok.tolist() == [True, True, False]
    assert axis[:2].tolist() == [1, 1] and comparison[:2].tolist() == [1, 1] and far[:2].tolist() == [8, 8]
    assert (waypoint[:2, 1] == 8).all() and not blocked[waypoint[:2].unbind(-1)].any()
    copies = 16  # as the evolution seeds them: many genotypes of the tree, each learning its leaves
    pick = lambda x: x[:2].repeat_interleave(copies, 0)  # noqa: E731
    genotypes = detour_genotypes(
        pick(axis),
        pick(comparison),
        pick(far),
        pick(waypoint),
        pick(targets),
        genotype_length=100,
        codon_max=40000,
        num_constants=20,
        generator=torch.Generator().manual_seed(0),
    )
    arrays = map_genotypes(genotypes, input_dim=2)
    assert arrays.valid.all() and (arrays.num_nodes == 7).all()
    # leaves learned by Q-learning, then walked: round the box in the fewest steps
    cfg = EvolutionConfig(episodes=50, epsilon=0.05).resolved(2)
    s, t = pick(starts), pick(targets)
    _, q, _ = evaluate_trees(arrays, s, t, config=cfg, generator=torch.Generator().manual_seed(0), blocked=blocked)
    _, _, steps = greedy_walk(arrays, q.argmax(-1), s, t, config=cfg, blocked=blocked)
    shortest = shortest_path_lengths(s, t, blocked=blocked)
    walks_shortest = (steps == shortest).view(2, copies)
    assert walks_shortest.any(1).all() and walks_shortest.float().mean() >= 0.25, walks_shortest.float().mean()
    # while no bracket tree gets past the box, whatever its leaves learn
    brackets = map_genotypes(bracket_genotypes(t, genotype_length=100, codon_max=40000, num_constants=20), input_dim=2)
    _, q, _ = evaluate_trees(brackets, s, t, config=cfg, generator=torch.Generator().manual_seed(0), blocked=blocked)
    assert not greedy_walk(brackets, q.argmax(-1), s, t, config=cfg, blocked=blocked)[1].any()


def _interval_push_pairs(k, *, seed=0):
    """Positions like the interval FetchPush's: the object at y = 0.599 m, the goal at 0.899 m,
    both over x in [1.22, 1.52] m (this package's g0.x = 1.373 m with the box in the scene)."""
    gen = torch.Generator().manual_seed(seed)
    x = 1.223 + 0.3 * torch.rand(2, k, generator=gen)
    return torch.stack([x[0], torch.full((k,), 0.599)], -1), torch.stack([x[1], torch.full((k,), 0.899)], -1)


def test_trees_reach_their_targets_round_the_push_box():
    starts, targets = _interval_push_pairs(30)
    grid = GoalGrid.authors_preset(2)
    blocked = blocked_cells_for_pairs(grid, [PUSH_BOX], starts, targets)
    s, t = grid.to_cell(starts), grid.to_cell(targets)
    shortest = shortest_path_lengths(s, t, blocked=blocked)
    detour = shortest > (s - t).abs().sum(-1)
    assert detour.sum() >= 5  # the box is in the way of a good share of the pairs
    t0 = time.perf_counter()
    result = warm_up(starts, targets, grid, obstacles=[PUSH_BOX], seed=0)
    seconds = time.perf_counter() - t0
    assert result.reached.all(), result.reached.float().mean()
    assert torch.equal(result.path_length, shortest)  # every walk is a shortest one round the box
    assert seconds < 120
    # the same evolution on the open grid walks straight through the box's cells
    open_result = warm_up(starts, targets, grid, seed=0)
    assert (open_result.path_length[detour] < shortest[detour]).all()


def test_warm_up_keeps_the_pairs_own_cells_open_and_obstacle_free_runs_unchanged():
    grid = GoalGrid([0.0, 0.0], 0.1)
    wall = [((0.0, 0.5), (1.5, 0.6))]
    starts, targets = torch.tensor([[0.05, 0.25], [0.35, 0.55]]), torch.tensor([[0.05, 0.85], [0.35, 0.85]])
    blocked = blocked_cells_for_pairs(grid, wall, starts, targets)
    assert not blocked[3, 5] and blocked[4, 5] and blocked[0, 5]  # the second start's cell stays open
    assert blocked_cells_for_pairs(grid, [], starts, targets) is None
    cfg = EvolutionConfig(population_size=8, generations=2, episodes=5)
    plain = warm_up(starts, targets, grid, config=cfg, seed=3)
    none = warm_up(starts, targets, grid, config=cfg, seed=3, obstacles=())
    assert torch.equal(plain.genotypes, none.genotypes) and torch.equal(plain.history, none.history)


def test_evolution_refuses_pairs_inside_the_obstacle():
    with pytest.raises(ValueError, match="blocked"):
        evolve_trees(torch.tensor([[5, 10]]), torch.tensor([[5, 12]]), config=EvolutionConfig(), blocked=_wall_2d())
    cfg = dataclasses.replace(EvolutionConfig(), cells=10)
    with pytest.raises(ValueError, match="shape"):
        evolve_trees(torch.tensor([[5, 1]]), torch.tensor([[5, 8]]), config=cfg, blocked=_wall_2d())


def test_the_goal_conditioned_tree_walks_the_same_blocked_grid():
    from torchrl_herdt.trees.goal_conditioned import evolve_goal_conditioned_tree, walk_goal_conditioned

    blocked = GoalGrid.authors_preset(2).cells_in_boxes([PUSH_BOX])
    starts, targets = torch.tensor([[13, 6], [16, 6], [11, 6]]), torch.tensor([[13, 9], [16, 9], [11, 9]])
    cfg = EvolutionConfig(population_size=10, generations=3, episodes=10)
    result = evolve_goal_conditioned_tree(starts, targets, config=cfg, seed=0, blocked=blocked)
    reached, steps = walk_goal_conditioned(result.tree, starts, targets, config=cfg, blocked=blocked)
    assert torch.equal(reached, result.reached) and torch.equal(steps, result.path_length)
    # no walk takes fewer steps than the way round the box (the first pair's straight line is 3)
    fewest = shortest_path_lengths(starts, targets, blocked=blocked)
    assert fewest[0] > 3 and (steps[reached] >= fewest[reached]).all()
