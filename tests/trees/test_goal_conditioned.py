"""The goal-conditioned tree: relative cells, its per-pair equivalent, evolution, walks, use in the curriculum."""

import pytest
import torch

from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.trees import EvolutionConfig, GoalGrid, map_genotypes, route_to_leaf
from torchrl_herdt.trees.goal_conditioned import (
    evolve_goal_conditioned_tree,
    relative_cells,
    shift_to_targets,
    walk_goal_conditioned,
)
from torchrl_herdt.trees.tree import DecisionTree


def _random_pairs(n, dim, seed):
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 20, (n, dim), generator=g), torch.randint(0, 20, (n, dim), generator=g)


@pytest.mark.parametrize("dim", [2, 3])
def test_shifted_thresholds_route_as_the_tree_reads_relative_cells(dim):
    g = torch.Generator().manual_seed(dim)
    arrays = map_genotypes(
        torch.randint(0, 40001, (300, 100), generator=g), input_dim=dim, num_constants=39, capacity=16
    )
    cells, targets = _random_pairs(300, dim, seed=10 + dim)
    keys = ("feature", "comparison", "threshold", "left", "right")
    on_relative = route_to_leaf(
        relative_cells(cells, targets, 20), *(getattr(arrays, k) for k in keys), arrays.num_nodes
    )
    shifted = shift_to_targets(arrays, targets, 20)
    on_cells = route_to_leaf(cells, *(getattr(shifted, k) for k in keys), shifted.num_nodes)
    assert torch.equal(on_relative[arrays.valid], on_cells[arrays.valid])


@pytest.mark.parametrize("dim", [2, 3])
def test_one_evolved_tree_walks_held_out_pairs_on_shortest_paths(dim):
    starts, targets = _random_pairs(30, dim, seed=dim)
    starts[0] = targets[0]  # a pair already at its target takes 0 steps and stops nothing
    result = evolve_goal_conditioned_tree(
        starts, targets, config=EvolutionConfig(population_size=10, generations=2), seed=0
    )
    assert result.reached.all() and torch.equal(result.path_length, (starts - targets).abs().sum(-1))
    assert result.history.shape == (1, 1)  # solved by the initial population: no generation ran
    new_starts, new_targets = _random_pairs(100, dim, seed=100 + dim)
    different = (new_starts != new_targets).any(-1)
    reached, steps = walk_goal_conditioned(result.tree, new_starts[different], new_targets[different])
    assert reached.all() and torch.equal(steps, (new_starts - new_targets).abs().sum(-1)[different])


def test_the_tree_saves_loads_and_steers_the_policy_towards_any_target(tmp_path):
    starts, targets = _random_pairs(20, 2, seed=0)
    tree = evolve_goal_conditioned_tree(starts, targets, config=EvolutionConfig(population_size=10, generations=2)).tree
    tree.save(tmp_path / "tree.pt")
    loaded = DecisionTree.load(tmp_path / "tree.pt")
    policy = TreePolicy(loaded, GoalGrid([0.0, 0.0], 0.1), target_key="target")
    from tensordict import TensorDict

    position = torch.tensor([[0.05, 0.05], [1.55, 0.95], [0.95, 0.95]])
    target = torch.tensor([[1.05, 0.05], [0.55, 0.95], [0.95, 0.15]])  # +x, -x, -y
    out = policy(TensorDict({"achieved_goal": position, "target": target}, [3]))
    assert out["tree_action"].tolist() == [0, 1, 3]
    with pytest.raises(KeyError, match="target"):
        policy(TensorDict({"achieved_goal": position}, [3]))


def test_inside_the_curriculum_every_track_walks_towards_its_own_target():
    from torchrl_herdt.modules.tree_curriculum import TreeCurriculum

    grid = GoalGrid([0.0, 0.0], 0.1)
    starts, targets = _random_pairs(20, 2, seed=1)
    tree = evolve_goal_conditioned_tree(starts, targets, config=EvolutionConfig(population_size=10, generations=2)).tree
    track_starts = torch.tensor([[0.05, 0.05], [1.85, 1.85], [0.05, 1.85]])
    track_targets = torch.tensor([[1.05, 0.05], [1.85, 0.55], [0.05, 0.55]])
    curriculum = TreeCurriculum(
        TreePolicy(tree, grid, target_key="target"), track_starts, track_targets, step=0.1, feedback=False
    )
    for _ in range(30):
        curriculum.assign(track_starts.clone())
    assert curriculum.track_done.all()


def test_batched_policy_routing_matches_a_per_sample_walk():
    from tensordict import TensorDict

    starts, targets = _random_pairs(20, 3, seed=7)
    tree = evolve_goal_conditioned_tree(
        starts, targets, config=EvolutionConfig.authors(population_size=10, generations=2)
    ).tree
    grid = GoalGrid([0.0, 0.0, 0.0], 0.1)
    policy = TreePolicy(tree, grid, target_key="target")
    g = torch.Generator().manual_seed(8)
    position, target = torch.rand(200, 3, generator=g) * 2, torch.rand(200, 3, generator=g) * 2
    batched = policy(TensorDict({"achieved_goal": position, "target": target}, [200]))["tree_action"]

    def walk_one(rel):  # the tree read node by node, one sample at a time
        node = 0 if int(tree.num_nodes[0]) > 0 else -1
        while node >= 0:
            value, threshold = int(rel[int(tree.feature[0, node])]), int(tree.threshold[0, node])
            holds = value < threshold if int(tree.comparison[0, node]) == 0 else value > threshold
            node = int(tree.left[0, node] if holds else tree.right[0, node])
        return int(tree.leaf_action[0, -node - 1])

    rel = relative_cells(grid.to_cell(position), grid.to_cell(target), grid.cells)
    assert batched.tolist() == [walk_one(r) for r in rel]
