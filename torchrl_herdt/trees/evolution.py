"""Grammatical evolution of grid-walking decision trees, one per (start, target) pair (DESIGN 4.4).

Everything is batched over ``K`` (start, target) pairs and a population of ``P`` individuals
per pair: one tensor program maps all ``K * P`` genotypes and one call of
:func:`~torchrl_herdt.trees.fitness.evaluate_trees` scores them all.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_herdt.trees.evolution_config import EvolutionConfig
from torchrl_herdt.trees.fitness import evaluate_trees, greedy_walk, optimal_returns, shortest_path_lengths
from torchrl_herdt.trees.grammar import map_genotypes
from torchrl_herdt.trees.grid_world import check_blocked
from torchrl_herdt.trees.operators import breed
from torchrl_herdt.trees.seeding import bracket_genotypes, detour_genotypes, detour_plans
from torchrl_herdt.trees.tree import DecisionTree

__all__ = ["WarmupResult", "evolve_trees"]


@dataclass
class WarmupResult:
    """Outcome of :func:`evolve_trees` for ``K`` pairs.

    Attributes:
        trees (DecisionTree): one track per pair, leaves set to ``argmax Q``.
        history (Tensor): best fitness so far ``[K, G + 1]`` (column 0: initial population;
            a column per generation run; a stopped pair repeats its last value).
        reached (Tensor): bool ``[K]``, the deterministic walk of the tree reaches its target
            within the episode limit.
        fitness (Tensor): ``[K]`` learning fitness of each returned tree.
        optimal_return (Tensor): ``[K]`` the maximum possible episode return of each pair.
        path_length (Tensor): long ``[K]`` steps of the deterministic walk (-1 if not reached).
        stopped_at (Tensor): long ``[K]`` generation at which each pair reached the maximum
            (-1 if it never did).
        genotypes (Tensor): long ``[K, L]`` genotypes of the returned trees.
        config (EvolutionConfig): the resolved configuration.

    Examples:
        >>> import torch
        >>> from torchrl_herdt.trees import GoalGrid, warm_up
        >>> grid = GoalGrid([0.0, 0.0], 0.1)
        >>> starts, targets = torch.tensor([[0.25, 0.25], [0.05, 0.05]]), torch.tensor([[0.45, 0.25], [0.05, 0.35]])
        >>> result = warm_up(starts, targets, grid, config=EvolutionConfig(population_size=8, generations=3, episodes=5))
        >>> result.trees.num_tracks, result.reached.shape, result.history.shape[0]
        (2, torch.Size([2]), 2)
    """

    trees: DecisionTree
    history: torch.Tensor
    reached: torch.Tensor
    fitness: torch.Tensor
    optimal_return: torch.Tensor
    path_length: torch.Tensor
    stopped_at: torch.Tensor
    genotypes: torch.Tensor
    config: EvolutionConfig

    @property
    def generations_run(self) -> int:
        return self.history.shape[-1] - 1


# ---------------------------------------------------------------------------------- main loop
def evolve_trees(
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig | None = None,
    seed: int = 0,
    blocked: torch.Tensor | None = None,
) -> WarmupResult:
    """Evolve one decision tree per (start, target) pair, all pairs and individuals together.

    Per pair and generation (DESIGN 4.4): tournament selection, one-point crossover of
    consecutive offspring, uniform integer mutation, evaluation by leaf Q-learning
    (:func:`evaluate_trees`), then offspring ``i`` replaces population member ``i`` only if its
    fitness is strictly better; a hall of fame keeps the best tree seen (with its learned
    Q-values). Each evaluated tree is also walked deterministically with its leaves set to
    ``argmax Q``. A pair returns the first tree whose walk attains the maximum return if any;
    otherwise the tree with the best walk that reaches the target; otherwise its hall of fame. Pairs that reach the maximum fitness stop changing; the run stops when all
    pairs have (see ``config.early_stop``). Same seed, same inputs: same trees and history.

    With ``blocked`` cells (an obstacle's) every grid world, walk and maximum return goes
    around them, ``early_stop="shortest"`` waits for a walk as short as the shortest path
    around them (:func:`~torchrl_herdt.trees.fitness.shortest_path_lengths`), and where a
    pair has to go around one, half of its bracket-seeded trees are detour trees instead
    (:func:`~torchrl_herdt.trees.seeding.detour_genotypes`).

    Args:
        starts (Tensor): long ``[K, D]`` start cells (D in {2, 3}).
        targets (Tensor): long ``[K, D]`` target cells.

    Keyword Args:
        config (EvolutionConfig, optional): defaults to the authors' settings.
        seed (int, optional): seed of the evolution's own generator. Defaults to 0.
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters; no start or
            target may lie in one. Defaults to ``None`` (none).

    Returns:
        :class:`WarmupResult`.

    Examples:
        >>> cfg = EvolutionConfig(population_size=8, generations=3, episodes=5)
        >>> result = evolve_trees(torch.tensor([[2, 2]]), torch.tensor([[4, 2]]), config=cfg, seed=0)
        >>> result.trees.num_tracks, result.history.shape[0]
        (1, 1)
    """
    config = EvolutionConfig() if config is None else config
    starts = torch.as_tensor(starts)
    targets = torch.as_tensor(targets)
    if starts.ndim != 2 or starts.shape[-1] not in (2, 3):
        raise ValueError(f"starts must have shape [K, 2] or [K, 3], got {tuple(starts.shape)}.")
    if targets.shape != starts.shape:
        raise ValueError(f"targets must have the shape of starts {tuple(starts.shape)}, got {tuple(targets.shape)}.")
    if starts.is_floating_point() or targets.is_floating_point():
        raise TypeError("starts and targets must be integer grid cells (map positions with a GoalGrid).")
    for name, value in (("starts", starts), ("targets", targets)):
        if value.numel() and ((value < 0).any() or (value >= config.cells).any()):
            raise ValueError(f"{name} must lie in [0, {config.cells - 1}] (config.cells={config.cells}).")
    k, dim = starts.shape
    cfg = config.resolved(dim)
    device = starts.device
    starts = starts.to(torch.long)
    targets = targets.to(torch.long)
    if check_blocked(blocked, dim=dim, cells=cfg.cells) is not None:
        blocked = blocked.to(device)
        for name, value in (("starts", starts), ("targets", targets)):
            inside = blocked[value.unbind(-1)]
            if inside.any():
                raise ValueError(
                    f"{int(inside.sum())} of the {name} lie in blocked cells, e.g. {value[inside][0].tolist()}: "
                    "no walk can start or end inside an obstacle."
                )
    generator = torch.Generator(device=device)
    generator.manual_seed(int(seed))
    p, length = cfg.population_size, cfg.genotype_length
    num_leaves = cfg.capacity + 1
    num_actions = 2 * dim

    def evaluate(genotypes: torch.Tensor, pair_index: torch.Tensor, race_against=None):
        kk = genotypes.shape[0]
        flat = genotypes.reshape(kk * p, length)
        arrays = map_genotypes(flat, input_dim=dim, num_constants=cfg.num_constants, capacity=cfg.capacity)
        s = starts[pair_index].repeat_interleave(p, 0)
        g = targets[pair_index].repeat_interleave(p, 0)
        fitness, q, raced = evaluate_trees(
            arrays,
            s,
            g,
            config=cfg,
            generator=generator,
            race_against=None if race_against is None else race_against.reshape(-1),
            best_return=best_possible[pair_index].repeat_interleave(p, 0),
            blocked=blocked,
        )
        leaf_action = q.argmax(-1)
        greedy_return, walk_reached, walk_steps = greedy_walk(arrays, leaf_action, s, g, config=cfg, blocked=blocked)
        # Walks that miss the target rank below every walk that reaches it.
        greedy_return = torch.where(raced | ~walk_reached, float("-inf"), greedy_return)
        return (
            fitness.view(kk, p),
            q.view(kk, p, num_leaves, num_actions),
            greedy_return.view(kk, p),
            torch.where(raced, -1, walk_steps).view(kk, p),
        )

    best_possible = optimal_returns(
        starts, targets, cells=cfg.cells, episode_length=cfg.episode_length, reward=cfg.reward, blocked=blocked
    )
    tol = 1e-4
    # a shortest walk: the Manhattan distance without obstacles, around them with (0 steps:
    # already there; -1: none within the episode, which no walk can then match)
    shortest = shortest_path_lengths(starts, targets, cells=cfg.cells, blocked=blocked, max_steps=cfg.episode_length)
    all_pairs = torch.arange(k, device=device)
    population = torch.randint(0, cfg.codon_max + 1, (k, p, length), generator=generator, device=device)
    seeded = round(cfg.bracket_share * p)
    if seeded:
        if cfg.cells > cfg.num_constants:
            raise ValueError(
                f"bracket_share needs thresholds at every cell: cells ({cfg.cells}) must not exceed "
                f"num_constants ({cfg.num_constants})."
            )
        brackets = bracket_genotypes(
            targets.repeat_interleave(seeded, 0),
            genotype_length=length,
            codon_max=cfg.codon_max,
            num_constants=cfg.num_constants,
            generator=generator,
        )
        population[:, :seeded] = brackets.view(k, seeded, length)
        if blocked is not None:
            # a bracket's walk stops at an obstacle in its way: where a pair has to go around
            # one, half of its seeded trees split the grid at the obstacle's far side instead
            has_plan, axis, comparison, far, waypoint = detour_plans(starts, targets, cells=cfg.cells, blocked=blocked)
            planned = has_plan.nonzero().squeeze(-1)
            detours = max(1, seeded // 2)
            if planned.numel():
                repeat = lambda x: x[planned].repeat_interleave(detours, 0)  # noqa: E731
                population[planned, :detours] = detour_genotypes(
                    repeat(axis),
                    repeat(comparison),
                    repeat(far),
                    repeat(waypoint),
                    repeat(targets),
                    genotype_length=length,
                    codon_max=cfg.codon_max,
                    num_constants=cfg.num_constants,
                    generator=generator,
                ).view(planned.numel(), detours, length)
    pop_fit, pop_q, pop_greedy, pop_steps = evaluate(population, all_pairs)

    hof_fit, hof_i = pop_fit.max(1)
    hof_geno = population[all_pairs, hof_i].clone()
    hof_q = pop_q[all_pairs, hof_i].clone()
    solved = torch.zeros(k, dtype=torch.bool, device=device)
    stopped_at = torch.full((k,), -1, dtype=torch.long, device=device)
    # The tree a solved pair returns: the first evaluated tree attaining the maximum.
    final_geno = hof_geno.clone()
    final_q = hof_q.clone()
    final_fit = hof_fit.clone()

    walk_ret = torch.full((k,), float("-inf"), device=device)
    walk_geno = hof_geno.clone()
    walk_q = hof_q.clone()
    walk_fit = hof_fit.clone()

    def check_solved(gen, pair_index, fit, q, greedy, steps, genotypes):
        best_walk, wi = greedy.max(1)
        better_walk = best_walk > walk_ret[pair_index]
        wu = pair_index[better_walk]
        if wu.numel():
            walk_ret[wu] = best_walk[better_walk]
            walk_geno[wu] = genotypes[better_walk, wi[better_walk]]
            walk_q[wu] = q[better_walk, wi[better_walk]]
            walk_fit[wu] = fit[better_walk, wi[better_walk]]
        if cfg.early_stop == "none":
            return
        if cfg.early_stop == "shortest":
            target_steps = shortest[pair_index, None]
            hit = ((steps == target_steps) & (target_steps > 0)) | (target_steps == 0)  # [Ka, P]
        else:
            score = greedy if cfg.early_stop == "greedy" else fit
            hit = score >= best_possible[pair_index, None] - tol  # [Ka, P]
        # Prefer the hit with the best learning fitness.
        masked = torch.where(hit, fit, float("-inf"))
        best = masked.argmax(1)
        newly = hit.any(1) & ~solved[pair_index]
        idx = pair_index[newly]
        if idx.numel():
            sel = best[newly]
            final_geno[idx] = genotypes[newly, sel]
            final_q[idx] = q[newly, sel]
            final_fit[idx] = fit[newly, sel]
            stopped_at[idx] = gen
            solved[idx] = True

    check_solved(0, all_pairs, pop_fit, pop_q, pop_greedy, pop_steps, population)
    history = [hof_fit.clone()]
    for gen in range(1, cfg.generations + 1):
        live = (~solved).nonzero().squeeze(-1)
        if live.numel() == 0:
            break
        parents_fit = pop_fit[live]
        offspring = breed(population[live], parents_fit, config=cfg, generator=generator)
        off_fit, off_q, off_greedy, off_steps = evaluate(offspring, live, parents_fit if cfg.racing else None)

        better = off_fit > parents_fit
        population[live] = torch.where(better[..., None], offspring, population[live])
        pop_fit[live] = torch.where(better, off_fit, parents_fit)

        best_fit, best_i = off_fit.max(1)
        improved = best_fit > hof_fit[live]
        upd = live[improved]
        if upd.numel():
            hof_fit[upd] = best_fit[improved]
            hof_geno[upd] = offspring[improved, best_i[improved]]
            hof_q[upd] = off_q[improved, best_i[improved]]
        check_solved(gen, live, off_fit, off_q, off_greedy, off_steps, offspring)
        history.append(hof_fit.clone())

    # Unsolved pairs return the evaluated tree with the best deterministic walk that reaches
    # the target, else their hall of fame.
    use_walk = ~solved & torch.isfinite(walk_ret)
    use_hof = ~solved & ~use_walk
    final_geno[use_walk], final_q[use_walk], final_fit[use_walk] = (
        walk_geno[use_walk],
        walk_q[use_walk],
        walk_fit[use_walk],
    )
    final_geno[use_hof], final_q[use_hof], final_fit[use_hof] = hof_geno[use_hof], hof_q[use_hof], hof_fit[use_hof]
    arrays = map_genotypes(final_geno, input_dim=dim, num_constants=cfg.num_constants, capacity=cfg.capacity)
    leaf_action = final_q.argmax(-1)
    # A (vanishingly unlikely) invalid hall of fame becomes a single leaf.
    invalid = ~arrays.valid
    if invalid.any():
        arrays = arrays._replace(num_nodes=torch.where(invalid, 0, arrays.num_nodes))
    trees = DecisionTree.from_tree_arrays(arrays, leaf_action, input_dim=dim, num_actions=num_actions)
    arrays = arrays._replace(valid=torch.ones_like(arrays.valid))
    _, reached, steps = greedy_walk(arrays, leaf_action, starts, targets, config=cfg, blocked=blocked)
    return WarmupResult(
        trees=trees,
        history=torch.stack(history, 1),
        reached=reached,
        fitness=final_fit,
        optimal_return=best_possible,
        path_length=steps,
        stopped_at=stopped_at,
        genotypes=final_geno,
        config=cfg,
    )
