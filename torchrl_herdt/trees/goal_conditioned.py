"""One goal-conditioned tree for every start/target pair (beyond the paper; DESIGN 4.4).

The paper evolves one tree per (start, target) pair, so a new target means a new evolution. A
*goal-conditioned* tree reads the position relative to the target, per axis in cells,
``relative = cell - target_cell + (cells - 1)`` (in ``[0, 2 cells - 2]``, so the grammar's
non-negative constants can name any offset, ``cells - 1`` being "at the target"), and is
evolved once over many sampled pairs; it then serves every track and any new target with no
further evolution.

Scoring it needs no new machinery: on a pair with target ``t`` the condition
``relative_d < c`` is ``cell_d < c + t_d - (cells - 1)``, so the goal-conditioned tree *is* a
per-pair tree with its thresholds shifted by ``t_d - (cells - 1)`` (clamped to ``[-1, cells]``,
which keeps every condition's truth on the grid). Each individual is scored on all training
pairs at once by the batched fitness (:func:`~torchrl_herdt.trees.fitness.evaluate_trees`,
leaf Q-learning per pair), its fitness is the mean over the pairs, and its leaves act by the
majority of the pairs' ``argmax Q``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_herdt.trees.evolution_config import EvolutionConfig
from torchrl_herdt.trees.fitness import evaluate_trees, greedy_walk, shortest_path_lengths
from torchrl_herdt.trees.grammar import TreeArrays, map_genotypes
from torchrl_herdt.trees.grid_world import check_blocked
from torchrl_herdt.trees.operators import breed
from torchrl_herdt.trees.seeding import bracket_genotypes
from torchrl_herdt.trees.tree import DecisionTree

__all__ = ["GoalConditionedResult", "evolve_goal_conditioned_tree", "relative_cells", "shift_to_targets"]


def relative_cells(cells: torch.Tensor, target_cells: torch.Tensor, grid_cells: int) -> torch.Tensor:
    """The goal-conditioned tree's input: ``cells - target_cells + (grid_cells - 1)``, long ``[*B, D]``.

    Examples:
        >>> relative_cells(torch.tensor([[3, 7]]), torch.tensor([[3, 9]]), 20)
        tensor([[19, 17]])
    """
    return cells.long() - target_cells.long() + (grid_cells - 1)


def shift_to_targets(arrays: TreeArrays, target_cells: torch.Tensor, grid_cells: int) -> TreeArrays:
    """Per-pair trees equal to goal-conditioned trees ``arrays [N, C]`` for targets ``[N, D]``.

    Examples:
        >>> arrays = map_genotypes(torch.tensor([[0, 0, 0, 0, 19, 0, 0]]), input_dim=2, num_constants=39)  # rel_x < 19
        >>> shift_to_targets(arrays, torch.tensor([[5, 2]]), 20).threshold[0, 0].item()  # x < 5
        5
    """
    shift = target_cells.long().gather(1, arrays.feature) - (grid_cells - 1)  # [N, C]
    return arrays._replace(threshold=(arrays.threshold + shift).clamp(-1, grid_cells))


@dataclass
class GoalConditionedResult:
    """Outcome of :func:`evolve_goal_conditioned_tree`.

    Attributes:
        tree (DecisionTree): one track over relative cells (``num_constants = 2 cells - 1``).
        reached (Tensor): bool ``[M]``, its walk reaches each training pair's target (a pair
            that starts on its target counts as reached, in 0 steps).
        path_length (Tensor): long ``[M]`` steps of those walks (-1 where not reached).
        history (Tensor): ``[1, G + 1]`` best mean fitness after each generation (the one
            tree's row, shaped as :class:`~torchrl_herdt.trees.evolution.WarmupResult`'s).
        genotype (Tensor): long ``[L]``.
        config (EvolutionConfig): the resolved configuration.
    """

    tree: DecisionTree
    reached: torch.Tensor
    path_length: torch.Tensor
    history: torch.Tensor
    genotype: torch.Tensor
    config: EvolutionConfig


def evolve_goal_conditioned_tree(
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig | None = None,
    seed: int = 0,
    blocked: torch.Tensor | None = None,
) -> GoalConditionedResult:
    """Evolve one tree over relative cells that walks every (start, target) pair ``[M, D]``.

    The genetic loop of :func:`~torchrl_herdt.trees.evolution.evolve_trees` for one population
    scored on all ``M`` pairs: tournament selection, one-point crossover, mutation, an
    offspring replaces its parent only if its mean fitness over the pairs is strictly better.
    ``config.bracket_share`` seeds that share of the initial population with the bracket
    around relative cell ``cells - 1`` (the target); the evolution stops once a tree walks every
    pair in its fewest steps (``early_stop != "none"``): the Manhattan distance, or the shortest
    path around the ``blocked`` cells. The tree reads only cells relative to the target, so it
    cannot see where an obstacle is; the per-pair trees of
    :func:`~torchrl_herdt.trees.evolution.evolve_trees` can.

    Args:
        starts, targets (Tensor): long ``[M, D]`` cells in ``[0, config.cells)``.

    Keyword Args:
        config (EvolutionConfig, optional): its ``num_constants`` is replaced by
            ``2 cells - 1``; racing is not used. Defaults to ``EvolutionConfig()``.
        seed (int): the random seed.
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters (see
            :func:`~torchrl_herdt.trees.grid_world.grid_world_step`). Defaults to ``None`` (none).

    Examples:
        >>> starts = torch.tensor([[2, 3], [15, 4], [9, 17]])
        >>> targets = torch.tensor([[12, 9], [4, 14], [9, 2]])
        >>> result = evolve_goal_conditioned_tree(starts, targets, config=EvolutionConfig(population_size=10, generations=3))
        >>> result.reached.tolist(), result.tree.num_tracks
        ([True, True, True], 1)
    """
    config = EvolutionConfig() if config is None else config
    starts, targets = torch.as_tensor(starts), torch.as_tensor(targets)
    if starts.ndim != 2 or targets.shape != starts.shape or starts.shape[-1] not in (2, 3):
        raise ValueError(
            f"starts and targets must both have shape [M, 2] or [M, 3], got {tuple(starts.shape)} and {tuple(targets.shape)}."
        )
    if starts.is_floating_point() or targets.is_floating_point():
        raise TypeError("starts and targets must be integer grid cells (map positions with a GoalGrid).")
    m, dim = starts.shape
    cfg = config.resolved(dim)
    cells = cfg.cells
    if starts.numel() and (
        int(torch.cat([starts, targets]).min()) < 0 or int(torch.cat([starts, targets]).max()) >= cells
    ):
        raise ValueError(f"starts and targets must lie in [0, {cells - 1}] (config.cells={cells}).")
    num_constants = 2 * cells - 1
    starts, targets = starts.long(), targets.long()
    generator = torch.Generator(device=starts.device).manual_seed(int(seed))
    p, length = cfg.population_size, cfg.genotype_length
    blocked = check_blocked(blocked, dim=dim, cells=cells)
    fewest = shortest_path_lengths(starts, targets, cells=cells, blocked=blocked, max_steps=cfg.episode_length)
    at_target = fewest == 0  # nothing to walk: counts as walked

    def all_shortest(steps: torch.Tensor) -> torch.Tensor:
        return (((steps == fewest) & (fewest > 0)) | at_target).all(-1)

    def score(genotypes: torch.Tensor):
        """``(mean fitness [P], leaf actions [P, C + 1], walks shortest [P], steps [P, M])``."""
        n = genotypes.shape[0]
        arrays = map_genotypes(genotypes, input_dim=dim, num_constants=num_constants, capacity=cfg.capacity)
        expand = lambda x: x.repeat_interleave(m, 0)  # noqa: E731  (individual-major, pair-minor rows)
        pair_starts, pair_targets = starts.repeat(n, 1), targets.repeat(n, 1)
        per_pair = shift_to_targets(TreeArrays(*map(expand, arrays)), pair_targets, cells)
        fitness, q, _ = evaluate_trees(
            per_pair, pair_starts, pair_targets, config=cfg, generator=generator, blocked=blocked
        )
        votes = torch.nn.functional.one_hot(q.argmax(-1), q.shape[-1]).view(n, m, -1, q.shape[-1]).sum(1)
        leaf_action = votes.argmax(-1)  # [P, C + 1]: the pairs' majority
        _, _, steps = greedy_walk(per_pair, expand(leaf_action), pair_starts, pair_targets, config=cfg, blocked=blocked)
        steps = steps.view(n, m)
        mean_fitness = torch.where(arrays.valid, fitness.view(n, m).mean(1), float("-inf"))
        return mean_fitness, leaf_action, all_shortest(steps), steps

    population = torch.randint(0, cfg.codon_max + 1, (p, length), generator=generator, device=starts.device)
    seeded = round(cfg.bracket_share * p)
    if seeded:
        centre = torch.full((seeded, dim), cells - 1, dtype=torch.long, device=starts.device)
        population[:seeded] = bracket_genotypes(
            centre, genotype_length=length, codon_max=cfg.codon_max, num_constants=num_constants, generator=generator
        )
    fitness, leaves, shortest, steps = score(population)
    best = int(fitness.argmax())
    best_geno, best_leaves, best_steps, best_fit = (
        population[best].clone(),
        leaves[best].clone(),
        steps[best].clone(),
        fitness[best],
    )
    history = [best_fit.clone()]

    def adopt(genotypes, fit, lv, sh, st):
        nonlocal best_geno, best_leaves, best_steps, best_fit
        # a tree that walks every pair shortest beats any that does not, then fitness decides
        rank = torch.where(sh, fit + 1e9, fit)
        i = int(rank.argmax())
        current = best_fit + (1e9 if bool(all_shortest(best_steps)) else 0.0)
        if rank[i] > current:
            best_geno, best_leaves, best_steps, best_fit = genotypes[i].clone(), lv[i].clone(), st[i].clone(), fit[i]

    adopt(population, fitness, leaves, shortest, steps)
    for _ in range(cfg.generations):
        if cfg.early_stop != "none" and bool(all_shortest(best_steps)):
            break
        offspring = breed(population[None], fitness[None], config=cfg, generator=generator)[0]
        off_fit, off_leaves, off_shortest, off_steps = score(offspring)
        better = off_fit > fitness
        population = torch.where(better[:, None], offspring, population)
        fitness = torch.where(better, off_fit, fitness)
        adopt(offspring, off_fit, off_leaves, off_shortest, off_steps)
        history.append(torch.maximum(history[-1], off_fit.max()))

    arrays = map_genotypes(best_geno[None], input_dim=dim, num_constants=num_constants, capacity=cfg.capacity)
    if not bool(arrays.valid.all()):  # a (vanishingly unlikely) invalid best: a single leaf
        arrays = arrays._replace(num_nodes=torch.zeros_like(arrays.num_nodes))
    tree = DecisionTree.from_tree_arrays(arrays, best_leaves[None], input_dim=dim, num_actions=2 * dim)
    return GoalConditionedResult(
        tree=tree,
        reached=(best_steps >= 0) | at_target,
        path_length=torch.where(at_target, 0, best_steps),
        history=torch.stack(history)[None],
        genotype=best_geno,
        config=cfg,
    )


def walk_goal_conditioned(
    tree: DecisionTree,
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig | None = None,
    blocked: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(reached bool [M], steps long [M])``: the deterministic walks of a goal-conditioned tree
    (one track) from ``starts`` to ``targets`` (long ``[M, D]``), with no further learning,
    through the grid's ``blocked`` cells if any (bool ``[cells] * D``).

    Examples:
        >>> starts, targets = torch.tensor([[2, 3], [15, 4]]), torch.tensor([[12, 9], [4, 14]])
        >>> result = evolve_goal_conditioned_tree(starts, targets, config=EvolutionConfig(population_size=10, generations=3))
        >>> walk_goal_conditioned(result.tree, torch.tensor([[0, 0]]), torch.tensor([[19, 19]]))  # a new pair
        (tensor([True]), tensor([38]))
    """
    if tree.num_tracks != 1:
        raise ValueError(f"a goal-conditioned tree has one track, got {tree.num_tracks}.")
    starts, targets = torch.as_tensor(starts).long(), torch.as_tensor(targets).long()
    cfg = (EvolutionConfig() if config is None else config).resolved(starts.shape[-1])
    m = starts.shape[0]
    nodes = {k: getattr(tree, k).expand(m, -1) for k in ("feature", "comparison", "threshold", "left", "right")}
    num_nodes = tree.num_nodes.expand(m)
    arrays = TreeArrays(
        **nodes,
        num_nodes=num_nodes,
        num_leaves=num_nodes + 1,
        codons_used=torch.zeros_like(num_nodes),
        valid=torch.ones(m, dtype=torch.bool, device=num_nodes.device),
    )
    per_pair = shift_to_targets(arrays, targets, cfg.cells)
    _, reached, steps = greedy_walk(
        per_pair, tree.leaf_action.expand(m, -1), starts, targets, config=cfg, blocked=blocked
    )
    return reached, steps
