"""Warm-up stage: goal grid, grid world, grammar, decision trees and their evolution.

One concept per module: :mod:`~torchrl_herdt.trees.goal_grid` (world coordinates to cells),
:mod:`~torchrl_herdt.trees.grid_world` (the grid step and its reward, paper Table 2 / Eq. 5),
:mod:`~torchrl_herdt.trees.grammar` (genotype to tree, Table 1),
:mod:`~torchrl_herdt.trees.tree` (the trees), :mod:`~torchrl_herdt.trees.evolution_config`
(the settings), :mod:`~torchrl_herdt.trees.fitness` (leaf Q-learning, Eq. 6, and the
deterministic walk; :mod:`~torchrl_herdt.trees.leaf_q_kernel` is its compiled backend),
:mod:`~torchrl_herdt.trees.operators` (selection, crossover, mutation),
:mod:`~torchrl_herdt.trees.evolution` (the genetic loop),
:mod:`~torchrl_herdt.trees.seeding` (bracket genotypes), :mod:`~torchrl_herdt.trees.goal_conditioned`
(one tree over cells relative to the target, for every pair) and
:mod:`~torchrl_herdt.trees.warmup` (robot pairs to trees).
"""

from torchrl_herdt.trees.evolution import WarmupResult, evolve_trees
from torchrl_herdt.trees.evolution_config import EARLY_STOP_MODES, EVALUATION_BACKENDS, EvolutionConfig
from torchrl_herdt.trees.fitness import evaluate_trees, greedy_walk, optimal_returns, q_learning_update
from torchrl_herdt.trees.goal_conditioned import (
    GoalConditionedResult,
    evolve_goal_conditioned_tree,
    relative_cells,
    walk_goal_conditioned,
)
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.grammar import TreeArrays, map_genotypes, max_internal_nodes
from torchrl_herdt.trees.grid_world import (
    ACTION_DIRECTIONS,
    DEFAULT_GRID_REWARD,
    GRID_REWARDS,
    GridWorld,
    default_episode_length,
    grid_reward,
    grid_world_step,
)
from torchrl_herdt.trees.tree import ACTION_NAMES, DecisionTree, leaf_boxes, route_to_leaf
from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up

__all__ = [
    "ACTION_DIRECTIONS",
    "ACTION_NAMES",
    "DEFAULT_GRID_REWARD",
    "EARLY_STOP_MODES",
    "EVALUATION_BACKENDS",
    "GRID_REWARDS",
    "DecisionTree",
    "EvolutionConfig",
    "GoalConditionedResult",
    "GoalGrid",
    "GridWorld",
    "TreeArrays",
    "WarmupResult",
    "default_episode_length",
    "evaluate_trees",
    "evolve_goal_conditioned_tree",
    "evolve_trees",
    "greedy_walk",
    "grid_for_pairs",
    "grid_reward",
    "grid_world_step",
    "leaf_boxes",
    "map_genotypes",
    "max_internal_nodes",
    "optimal_returns",
    "q_learning_update",
    "relative_cells",
    "route_to_leaf",
    "sample_start_target_pairs",
    "walk_goal_conditioned",
    "warm_up",
]
