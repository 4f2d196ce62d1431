"""Warm-up stage: goal grid, grammar, decision trees and their evolution."""
from torchrl_herdt.trees.evolution import (
    EVALUATION_BACKENDS,
    EvolutionConfig,
    WarmupResult,
    evaluate_trees,
    evolve_trees,
    greedy_walk,
    optimal_returns,
    q_learning_update,
)
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.grammar import TreeArrays, map_genotypes, max_internal_nodes
from torchrl_herdt.trees.tree import ACTION_NAMES, DecisionTree, leaf_boxes, route_to_leaf
from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up

__all__ = [
    "ACTION_NAMES",
    "EVALUATION_BACKENDS",
    "DecisionTree",
    "EvolutionConfig",
    "GoalGrid",
    "TreeArrays",
    "WarmupResult",
    "evaluate_trees",
    "evolve_trees",
    "greedy_walk",
    "grid_for_pairs",
    "leaf_boxes",
    "map_genotypes",
    "max_internal_nodes",
    "optimal_returns",
    "q_learning_update",
    "route_to_leaf",
    "sample_start_target_pairs",
    "warm_up",
]
