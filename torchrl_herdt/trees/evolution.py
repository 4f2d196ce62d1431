"""Grammatical evolution of grid-walking decision trees with leaf Q-learning (DESIGN 4.4-4.5).

Everything is batched over ``K`` (start, target) pairs and a population of ``P`` individuals
per pair: one tensor program maps all ``K * P`` genotypes. The ``K * P`` grid agents, their
epsilon-greedy leaf actions and their Q-learning updates run either in a compiled kernel where
every agent is its own loop (``backend="numba"``, :mod:`torchrl_herdt.trees.leaf_q_kernel`) or
as one loop of tensor steps over all agents (``backend="torch"``, any device).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from torchrl_herdt.envs.grid_world import (
    ACTION_DIRECTIONS,
    DEFAULT_GRID_REWARD,
    GRID_REWARDS,
    default_episode_length,
    grid_reward,
)
from torchrl_herdt.trees import leaf_q_kernel
from torchrl_herdt.trees.grammar import TreeArrays, map_genotypes, max_internal_nodes
from torchrl_herdt.trees.tree import DecisionTree, leaf_boxes

__all__ = [
    "EvolutionConfig",
    "WarmupResult",
    "evolve_trees",
    "evaluate_trees",
    "greedy_walk",
    "optimal_returns",
    "q_learning_update",
    "EARLY_STOP_MODES",
    "EVALUATION_BACKENDS",
]

EARLY_STOP_MODES = ("greedy", "fitness", "none")
#: ``"auto"``: numba when it is importable and the tensors are on the CPU, else torch.
EVALUATION_BACKENDS = ("auto", "numba", "torch")


@dataclass(frozen=True)
class EvolutionConfig:
    """Settings of the warm-up evolution; the defaults are the authors' (DESIGN 4.4-4.5).

    Keyword Args:
        population_size (int): individuals per (start, target) pair. Default 50.
        generations (int | None): generations after the initial population; ``None`` means
            the authors' 40 in 2-D and 50 in 3-D.
        genotype_length (int): codons per genotype. Default 100.
        codon_max (int): codons are drawn uniformly in ``[0, codon_max]``. Default 40000.
        crossover_prob (float): probability that a pair of offspring is crossed (one point).
            Default 0.5.
        mutation_prob (float): probability that an offspring is mutated. Default 0.5.
        mutation_codon_prob (float): per-codon replacement probability of a mutation.
            Default 0.1.
        tournament_size (int): aspirants per tournament. Default 2.
        episodes (int): episodes per fitness evaluation (leaves learn throughout). Default 50.
        episode_length (int | None): grid step limit; ``None``: 100 (2-D) / 50 (3-D).
        epsilon (float): epsilon-greedy exploration on the leaf Q-values. Default 0.05.
        gamma (float): Q-learning discount. Default 0.9.
        q_init (tuple[float, float]): uniform initial leaf Q-values. Default ``(-10, 10)``.
        reward (str): ``"negative_distance"`` (``-||s - g||``, the default, measured best) or
            ``"inverse_distance"`` (Eq. 5 as the paper writes it).
        cells (int): grid cells per dimension. Default 20.
        num_constants (int): grammar constants ``0..num_constants-1``. Default 20.
        capacity (int | None): maximum internal nodes; ``None``: the most a genotype can encode.
        early_stop (str): ``"greedy"`` (default): a pair stops once an evaluated tree whose
            leaves are set to ``argmax Q`` walks deterministically to the target with the
            maximum possible return; ``"fitness"``: once the best (epsilon-greedy, learning)
            fitness reaches that maximum; ``"none"``.
        racing (bool): stop evaluating an offspring as soon as it can no longer beat the
            member it would replace (see :func:`evaluate_trees`). Default True.
        backend (str): fitness evaluation backend, one of :data:`EVALUATION_BACKENDS`:
            ``"numba"`` (compiled, CPU, an independent loop per agent), ``"torch"`` (tensor
            steps over all agents, any device) or ``"auto"`` (default: numba when importable
            and the tensors are on the CPU). The backends compute the same thing but draw
            their exploration from different random streams.

    Examples:
        >>> cfg = EvolutionConfig(population_size=10, generations=5, reward="negative_distance")
        >>> cfg.population_size, cfg.tournament_size
        (10, 2)
        >>> EvolutionConfig(crossover_prob=1.5)
        Traceback (most recent call last):
            ...
        ValueError: crossover_prob must lie in [0, 1], got 1.5.
    """

    population_size: int = 50
    generations: int | None = None
    genotype_length: int = 100
    codon_max: int = 40000
    crossover_prob: float = 0.5
    mutation_prob: float = 0.5
    mutation_codon_prob: float = 0.1
    tournament_size: int = 2
    episodes: int = 50
    episode_length: int | None = None
    epsilon: float = 0.05
    gamma: float = 0.9
    q_init: tuple = (-10.0, 10.0)
    reward: str = DEFAULT_GRID_REWARD
    cells: int = 20
    num_constants: int = 20
    capacity: int | None = None
    early_stop: str = "greedy"
    racing: bool = True
    backend: str = "auto"

    def __post_init__(self) -> None:
        def positive_int(name, allow_none=False, minimum=1):
            value = getattr(self, name)
            if value is None and allow_none:
                return
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}.")

        for name in ("population_size", "genotype_length", "codon_max", "tournament_size", "episodes",
                     "cells", "num_constants"):
            positive_int(name)
        positive_int("generations", allow_none=True, minimum=0)
        positive_int("episode_length", allow_none=True)
        positive_int("capacity", allow_none=True)
        if self.population_size % 2:
            raise ValueError(f"population_size must be even (crossover pairs), got {self.population_size}.")
        if self.genotype_length < 7:
            raise ValueError(f"genotype_length must be >= 7 (one node and two leaves), got {self.genotype_length}.")
        for name in ("crossover_prob", "mutation_prob", "mutation_codon_prob", "epsilon"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}.")
        if not isinstance(self.gamma, (int, float)) or not 0.0 <= float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma!r}.")
        if (
            not isinstance(self.q_init, (tuple, list)) or len(self.q_init) != 2
            or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in self.q_init)
            or self.q_init[0] > self.q_init[1]
        ):
            raise ValueError(f"q_init must be a (low, high) pair with low <= high, got {self.q_init!r}.")
        if self.reward not in GRID_REWARDS:
            raise ValueError(f"reward must be one of {GRID_REWARDS}, got {self.reward!r}.")
        if self.early_stop not in EARLY_STOP_MODES:
            raise ValueError(f"early_stop must be one of {EARLY_STOP_MODES}, got {self.early_stop!r}.")
        if self.backend not in EVALUATION_BACKENDS:
            raise ValueError(f"backend must be one of {EVALUATION_BACKENDS}, got {self.backend!r}.")

    def resolved(self, dim: int) -> "EvolutionConfig":
        """A copy with the dimension-dependent defaults filled in for a ``dim``-D grid."""
        return dataclasses.replace(
            self,
            generations=(40 if dim == 2 else 50) if self.generations is None else self.generations,
            episode_length=default_episode_length(dim) if self.episode_length is None else self.episode_length,
            capacity=max(1, max_internal_nodes(self.genotype_length)) if self.capacity is None else self.capacity,
        )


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


# ---------------------------------------------------------------------------------- helpers


class _LeafLookup:
    """Routing table of grid cells to leaf rows for many trees, built once per evaluation.

    The leaves of a tree tile the grid with disjoint boxes (:func:`leaf_boxes`), so painting
    each box's leaf id into a difference array and taking cumulative sums along every axis
    gives the leaf of every cell at once; a step then routes all agents with one gather. The
    table stores ``tree * num_leaves + leaf`` (the row of the tree's leaf Q-table).
    """

    def __init__(self, arrays: TreeArrays, *, dim: int, cells: int, num_leaves: int) -> None:
        lo, hi = leaf_boxes(arrays, input_dim=dim, cells=cells)
        n, total_leaves, _ = lo.shape
        device = lo.device
        used = int(torch.where(arrays.num_nodes > 0, arrays.num_nodes + 1, 1).max()) if n else 1
        lo, hi = lo[:, :used], hi[:, :used]
        nonempty = (hi > lo).all(-1)  # [N, L']
        ids = torch.arange(used, device=device, dtype=torch.int32).expand(n, used)
        side = cells + 1
        diff = torch.zeros(n, side ** dim, dtype=torch.int32, device=device)
        strides = [side ** (dim - 1 - d) for d in range(dim)]
        # Inclusion-exclusion over the 2**dim corners of every box.
        for corner in range(2 ** dim):
            index = torch.zeros_like(ids, dtype=torch.long)
            sign = 1
            for d in range(dim):
                upper = (corner >> d) & 1
                index = index + (hi[..., d] if upper else lo[..., d]) * strides[d]
                sign = -sign if upper else sign
            value = torch.where(nonempty, ids * sign, 0)
            diff.scatter_add_(1, index, value)
        diff = diff.view(n, *([side] * dim))
        for d in range(dim):
            diff.cumsum_(d + 1)
        table = diff[(slice(None),) + (slice(0, cells),) * dim].reshape(n, cells ** dim)
        rows = torch.arange(n, device=device, dtype=torch.int32)[:, None] * num_leaves
        self.table = (table + rows).reshape(-1).contiguous()
        self.offset = torch.arange(n, device=device) * (cells ** dim)

    def __call__(self, cell_id: torch.Tensor) -> torch.Tensor:
        return self.table.take(self.offset + cell_id).to(torch.long)


def _cell_ids(cells_tensor: torch.Tensor, cells: int) -> torch.Tensor:
    dim = cells_tensor.shape[-1]
    strides = torch.tensor([cells ** (dim - 1 - d) for d in range(dim)], device=cells_tensor.device)
    return (cells_tensor * strides).sum(-1)


def _move_table(dim: int, cells: int, device) -> torch.Tensor:
    """Next cell id of every (cell id, action), flattened ``[G * A]`` (border-clipped)."""
    axes = torch.meshgrid(*[torch.arange(cells, device=device)] * dim, indexing="ij")
    states = torch.stack([a.reshape(-1) for a in axes], -1)
    directions = ACTION_DIRECTIONS.to(device)[: 2 * dim, :dim]
    nxt = (states[:, None, :] + directions[None]).clamp(0, cells - 1)
    return _cell_ids(nxt, cells).reshape(-1), states


def q_learning_update(
    q: torch.Tensor,
    visits: torch.Tensor,
    leaf: torch.Tensor,
    action: torch.Tensor,
    reward: torch.Tensor,
    next_leaf: torch.Tensor,
    terminal: torch.Tensor,
    *,
    gamma: float,
    mask: torch.Tensor | None = None,
) -> None:
    """In-place leaf Q-learning step (paper Eq. 6) for a batch of trees.

    ``Q(l, a) += alpha * (r + gamma * max_a' Q(l', a') - Q(l, a))`` with ``alpha = 1 /
    visits(l, a)`` (counted after this visit) and a 0 bootstrap on terminal transitions.

    Args:
        q (Tensor): ``[N, L, A]`` leaf Q-values, updated in place.
        visits (Tensor): ``[N, L, A]`` visit counts (float), updated in place.
        leaf, action, next_leaf (Tensor): long ``[N]``.
        reward (Tensor): ``[N]``.
        terminal (Tensor): bool ``[N]``.

    Keyword Args:
        gamma (float): discount.
        mask (Tensor, optional): bool ``[N]``; rows where it is False are left unchanged.

    Examples:
        >>> q = torch.zeros(1, 2, 4); visits = torch.zeros(1, 2, 4); q[0, 1] = torch.tensor([0., 5., 0., 0.])
        >>> q_learning_update(q, visits, torch.tensor([0]), torch.tensor([2]), torch.tensor([-0.1]),
        ...                   torch.tensor([1]), torch.tensor([False]), gamma=0.9)
        >>> round(q[0, 0, 2].item(), 4)
        4.4
    """
    n, num_leaves, num_actions = q.shape
    rows = torch.arange(n, device=q.device)
    qf = q.view(n * num_leaves, num_actions)
    vf = visits.view(-1)
    base = rows * num_leaves
    flat = (base + leaf) * num_actions + action
    weight = torch.ones_like(reward) if mask is None else mask.to(reward.dtype)
    vf.index_add_(0, flat, weight)
    alpha = weight / vf[flat].clamp_min(1.0)
    boot = torch.where(terminal, torch.zeros_like(reward), gamma * qf[base + next_leaf].amax(-1))
    current = q.view(-1)[flat]
    q.view(-1).index_copy_(0, flat, current + alpha * (reward + boot - current))


def evaluate_trees(
    arrays: TreeArrays,
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig,
    generator: torch.Generator | None = None,
    race_against: torch.Tensor | None = None,
    best_return: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Fitness of ``N`` trees by leaf Q-learning in their grid worlds, all at once.

    Each tree runs ``config.episodes`` episodes from its start: the agent's cell is routed to
    a leaf, the action is epsilon-greedy on that leaf's Q-values (initialised uniformly in
    ``config.q_init``), and Eq. 6 updates ``Q(l, a)`` with ``alpha = 1 / visits(l, a)``,
    bootstrapping on the leaf the next cell routes to (0 on reaching the target; a truncated
    episode still bootstraps). Leaves learn throughout the episodes. Fitness is the **mean
    episode return** over the episodes (DESIGN 4.5's reading of the paper's "average reward");
    invalid trees get ``-inf``.

    Backends (``config.backend``): ``"torch"`` steps all ``N`` agents together (finished agents
    are frozen) and draws its exploration from ``generator``; ``"numba"`` runs every agent as
    its own loop in a compiled kernel, parallel over agents, with a counter-based stream keyed
    by one seed drawn from ``generator`` and the agent's index and step, so results do not
    depend on the thread schedule. Both draw the initial Q-values the same way from
    ``generator`` (first, ``[A, N * (C + 1)]`` uniform), break greedy ties towards the lowest
    action and run the same float32 arithmetic: with ``epsilon = 0`` they agree exactly.

    Racing (``race_against``): an offspring is only kept if its fitness is strictly better than
    the member it would replace, so an agent whose return so far plus an upper bound of what
    it can still collect (``+1`` for the current episode, ``best_return`` for each later one)
    cannot beat ``race_against`` is stopped early; its fitness is reported as that upper bound
    (still not better) and flagged in the third output. Selection, replacement and the hall of
    fame are the same as with full evaluations.

    Args:
        arrays (TreeArrays): mapped genotypes ``[N, C]``.
        starts (Tensor): long ``[N, D]`` start cells.
        targets (Tensor): long ``[N, D]`` target cells.

    Keyword Args:
        config (EvolutionConfig): a resolved config (see :meth:`EvolutionConfig.resolved`).
        generator (torch.Generator, optional): source of the Q init and of the exploration
            draws (torch backend) or of the kernel's stream seed (numba backend).
        race_against (Tensor, optional): ``[N]`` fitness to beat (``-inf``: no racing).
        best_return (Tensor, optional): ``[N]`` maximum episode return (:func:`optimal_returns`);
            defaults to 1 (the reward bound).

    Returns:
        ``(fitness [N], q [N, C + 1, A], raced bool [N])``.

    Examples:
        >>> cfg = EvolutionConfig(episodes=4, epsilon=0.0).resolved(2)
        >>> arrays = map_genotypes(torch.tensor([[0, 0, 0, 0, 5, 0, 0]]), input_dim=2)  # x < 5 ?
        >>> fitness, q, raced = evaluate_trees(arrays, torch.tensor([[4, 0]]), torch.tensor([[5, 0]]),
        ...                                    config=cfg, generator=torch.Generator().manual_seed(0))
        >>> q.shape, raced.tolist()
        (torch.Size([1, 2, 4]), [False])
    """
    n, dim = starts.shape
    device = starts.device
    num_actions = 2 * dim
    cells = config.cells
    horizon = config.episode_length
    episodes = config.episodes
    num_leaves = arrays.feature.shape[1] + 1
    nl = n * num_leaves
    backend = _resolve_backend(config.backend, device)
    move, states = _move_table(dim, cells, device)
    reward_table, target_offset = _reward_table(states, targets, config.reward, config.cells)

    low, high = float(config.q_init[0]), float(config.q_init[1])
    # Q is laid out action-major [A, N * L]: reductions over actions run along dim 0.
    q = torch.rand(num_actions, nl, generator=generator, device=device) * (high - low) + low
    if backend == "numba":
        return _evaluate_numba(
            arrays, q, states, move, reward_table, target_offset, _cell_ids(starts, cells), config=config,
            generator=generator, race_against=race_against, best_return=best_return,
        )
    lookup = _LeafLookup(arrays, dim=dim, cells=cells, num_leaves=num_leaves)
    q_flat = q.view(-1)
    visits = torch.zeros(num_actions * nl, device=device)
    score = torch.arange(num_actions, 0, -1, device=device, dtype=q.dtype)[:, None]
    action_offset = nl

    cell = _cell_ids(starts, cells)
    start_cell = cell.clone()
    start_row = lookup(cell)
    row = start_row.clone()
    left = torch.where(arrays.valid, episodes, 0)
    active = left > 0
    weight = active.to(q.dtype)
    t = torch.zeros(n, dtype=torch.long, device=device)
    total = torch.zeros(n, device=device)
    raced = torch.zeros(n, dtype=torch.bool, device=device)
    racing = race_against is not None
    if racing:
        bound = torch.ones(n, device=device) if best_return is None else best_return.to(total.dtype)
        to_beat = race_against.to(total.dtype) * episodes
    eps = float(config.epsilon)
    gamma = float(config.gamma)
    chunk = 64
    for step in range(episodes * horizon):
        if step % chunk == 0:
            if step and not bool(active.any()):
                break
            explore_chunk = torch.rand(chunk, n, generator=generator, device=device) < eps
            random_chunk = torch.randint(num_actions, (chunk, n), generator=generator, device=device)
        q_cur = q.index_select(1, row)  # [A, N]
        best = q_cur.amax(0)
        greedy = num_actions - (q_cur == best).to(q.dtype).mul_(score).amax(0).to(torch.long)
        action = torch.where(explore_chunk[step % chunk], random_chunk[step % chunk], greedy)
        new_cell = move.take(cell * num_actions + action)
        r = reward_table.take(target_offset + new_cell)
        reached = r > 0.5
        next_row = lookup(new_cell)
        # Eq. 6 with alpha = 1 / visits(l, a); frozen (weight 0) for finished agents.
        flat = action * action_offset + row
        visits.index_add_(0, flat, weight)
        alpha = weight / visits.take(flat).clamp_min(1.0)
        boot = q.index_select(1, next_row).amax(0).mul_(gamma).masked_fill_(reached, 0.0)
        current = q_cur.gather(0, action[None]).squeeze(0)
        q_flat.index_copy_(0, flat, current + alpha * (r + boot - current))

        total += r * weight
        t += 1
        done = reached | (t >= horizon)
        left -= (done & active).to(left.dtype)
        t.masked_fill_(done, 0)
        cell = torch.where(done, start_cell, new_cell)
        row = torch.where(done, start_row, next_row)
        active = left > 0
        if racing and step % 8 == 7:
            upper = total + 1.0 + (left - 1).clamp_min(0) * bound
            lost = active & (upper <= to_beat)
            raced |= lost
            total = torch.where(lost, upper, total)
            left.masked_fill_(lost, 0)
            active = active & ~lost
        weight = active.to(q.dtype)
    fitness = torch.where(arrays.valid, total / episodes, float("-inf"))
    q = q.view(num_actions, n, num_leaves).permute(1, 2, 0).contiguous()
    return fitness, q, raced


def _resolve_backend(backend: str, device) -> str:
    if backend not in EVALUATION_BACKENDS:
        raise ValueError(f"backend must be one of {EVALUATION_BACKENDS}, got {backend!r}.")
    on_cpu = torch.device(device).type == "cpu"
    if backend == "auto":
        return "numba" if on_cpu and leaf_q_kernel.numba_available() else "torch"
    if backend == "numba":
        if not on_cpu:
            raise ValueError(f"backend='numba' needs CPU tensors, got device {device}; use backend='torch'.")
        if not leaf_q_kernel.numba_available():
            raise ImportError("backend='numba' needs numba (pip install numba); use backend='torch' or 'auto'.")
    return backend


def _reward_table(states: torch.Tensor, targets: torch.Tensor, reward: str, cells: int):
    """Reward of arriving at each cell per distinct target, flat ``[U * G]``, and each row's offset."""
    # Unique over cell ids: much cheaper than torch.unique(dim=0) over coordinate rows.
    unique_ids, target_index = torch.unique(_cell_ids(targets, cells), return_inverse=True)
    table, _ = grid_reward(states[None], states[unique_ids][:, None], reward=reward)
    return table.reshape(-1).contiguous(), (target_index * states.shape[0]).to(torch.long)


def _packed_nodes(arrays: TreeArrays):
    """``(nodes int64 [N, C, 5], num_nodes int64 [N])`` numpy views for the numba kernels."""
    nodes = torch.stack([arrays.feature, arrays.comparison, arrays.threshold, arrays.left, arrays.right], -1)
    return nodes.to(torch.long).contiguous().numpy(), arrays.num_nodes.to(torch.long).contiguous().numpy()


def _evaluate_numba(arrays, q, states, move, reward_table, target_offset, start_cell, *, config, generator,
                    race_against, best_return):
    """The numba branch of :func:`evaluate_trees`: tables built in torch, numpy views passed in,
    trees routed inside the kernel (tabulating every cell of every tree costs more than the
    whole evaluation in 3-D)."""
    num_actions, nl = q.shape
    n = start_cell.shape[0]
    episodes = config.episodes
    # One draw per evaluation keys the kernel's counter-based stream: a seeded evolution is
    # reproducible whatever the thread count.
    seed = int(torch.randint(0, 2 ** 62, (1,), generator=generator).item())
    q = q.view(num_actions, nl).t().contiguous()  # [N * L, A], actions contiguous per leaf
    left = torch.where(arrays.valid, episodes, 0).to(torch.long)
    to_beat = bound = None
    if race_against is not None:
        to_beat = (race_against.to(torch.float32) * episodes).contiguous().numpy()
        bound = None if best_return is None else best_return.to(torch.float32).contiguous().numpy()
    nodes, num_nodes = _packed_nodes(arrays)
    total, raced = leaf_q_kernel.leaf_q_learning(
        nodes, num_nodes, states.contiguous().numpy(), move.contiguous().numpy(), reward_table.numpy(),
        target_offset.contiguous().numpy(), start_cell.to(torch.long).contiguous().numpy(), left.numpy(), q.numpy(),
        horizon=config.episode_length, epsilon=float(config.epsilon), gamma=float(config.gamma), seed=seed,
        to_beat=to_beat, bound=bound,
    )
    total = torch.from_numpy(total)
    fitness = torch.where(arrays.valid, total / episodes, float("-inf"))
    return fitness, q.view(n, nl // max(n, 1), num_actions), torch.from_numpy(raced)


def greedy_walk(
    arrays: TreeArrays,
    leaf_action: torch.Tensor,
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Deterministic walk of ``N`` trees (leaf actions ``[N, C + 1]``) from their starts.

    Args:
        arrays (TreeArrays): trees ``[N, C]``.
        leaf_action (Tensor): long ``[N, C + 1]``.
        starts, targets (Tensor): long ``[N, D]`` cells.

    Keyword Args:
        config (EvolutionConfig): a resolved config (cells, episode length, reward).

    Returns:
        ``(episode_return [N], reached bool [N], steps long [N])``; steps is -1 if the target
        was not reached within ``config.episode_length`` steps. Invalid trees get ``-inf``.
        ``config.backend`` picks the implementation (the returns may differ in the last bit:
        the numba backend sums the rewards in step order, torch with a reduction).

    Examples:
        >>> cfg = EvolutionConfig().resolved(2)
        >>> arrays = map_genotypes(torch.tensor([[0, 0, 0, 0, 5, 0, 0]]), input_dim=2)  # x < 5 ?
        >>> ret, reached, steps = greedy_walk(arrays, torch.tensor([[0, 0]]), torch.tensor([[3, 0]]),
        ...                                   torch.tensor([[5, 0]]), config=cfg)  # always +x
        >>> reached.tolist(), steps.tolist(), round(ret.item(), 4)  # -1 then +1 (the default reward)
        ([True], [2], 0.0)
    """
    n, dim = starts.shape
    device = starts.device
    num_leaves = arrays.feature.shape[1] + 1
    if _resolve_backend(config.backend, device) == "numba":
        move, states = _move_table(dim, config.cells, device)
        reward_table, target_offset = _reward_table(states, targets, config.reward, config.cells)
        nodes, num_nodes = _packed_nodes(arrays)
        ret, steps = leaf_q_kernel.greedy_walk(
            nodes, num_nodes, states.contiguous().numpy(), move.contiguous().numpy(), reward_table.numpy(),
            target_offset.contiguous().numpy(), _cell_ids(starts, config.cells).contiguous().numpy(),
            _cell_ids(targets, config.cells).contiguous().numpy(), arrays.valid.contiguous().numpy(),
            leaf_action.to(torch.long).contiguous().numpy(), horizon=config.episode_length,
        )
        steps = torch.from_numpy(steps)
        return torch.from_numpy(ret), steps >= 0, steps
    lookup = _LeafLookup(arrays, dim=dim, cells=config.cells, num_leaves=num_leaves)
    move, _ = _move_table(dim, config.cells, device)
    actions = leaf_action.reshape(-1)
    cell = _cell_ids(starts, config.cells)
    goal = _cell_ids(targets, config.cells)
    running = arrays.valid.clone()
    visited = torch.zeros(n, config.episode_length, dtype=torch.long, device=device)
    steps = torch.full((n,), -1, dtype=torch.long, device=device)
    for step in range(config.episode_length):
        cell = move.take(cell * 2 * dim + actions.take(lookup(cell)))
        visited[:, step] = cell
        reached = cell == goal
        steps = torch.where(running & reached, step + 1, steps)
        running = running & ~reached
    # Return of the walk: rewards of the cells visited up to (and including) the target.
    strides = torch.tensor([config.cells ** (dim - 1 - d) for d in range(dim)], device=device)
    coords = (visited[..., None] // strides) % config.cells
    r, _ = grid_reward(coords, targets[:, None, :], reward=config.reward)
    limit = torch.where(steps > 0, steps, config.episode_length)
    keep = torch.arange(config.episode_length, device=device)[None] < limit[:, None]
    ret = (r * keep).sum(1)
    ret = torch.where(arrays.valid, ret, float("-inf"))
    return ret, steps >= 0, steps


def optimal_returns(
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    cells: int = 20,
    episode_length: int | None = None,
    reward: str = DEFAULT_GRID_REWARD,
) -> torch.Tensor:
    """Maximum possible episode return of each (start, target) pair (finite-horizon DP).

    This is the maximum fitness: no policy's mean episode return can exceed it.

    Args:
        starts, targets (Tensor): long ``[K, D]`` cells.

    Keyword Args:
        cells (int, optional): cells per dimension. Defaults to 20.
        episode_length (int, optional): horizon; defaults to 100 (2-D) / 50 (3-D).
        reward (str, optional): see :data:`~torchrl_herdt.envs.grid_world.GRID_REWARDS`.

    Returns:
        ``[K]`` float32.

    Examples:
        >>> optimal_returns(torch.tensor([[0, 0]]), torch.tensor([[2, 0]]))  # -1 then +1
        tensor([0.])
        >>> optimal_returns(torch.tensor([[0, 0]]), torch.tensor([[2, 0]]), reward="inverse_distance")  # Eq. 5
        tensor([0.9000])
    """
    k, dim = starts.shape
    horizon = default_episode_length(dim) if episode_length is None else episode_length
    device = starts.device
    axes = torch.meshgrid(*[torch.arange(cells, device=device)] * dim, indexing="ij")
    states = torch.stack([a.reshape(-1) for a in axes], -1)  # [G, D]
    directions = ACTION_DIRECTIONS.to(device)[: 2 * dim, :dim]
    nxt = (states[:, None, :] + directions[None]).clamp(0, cells - 1)  # [G, A, D]
    strides = torch.tensor([cells ** (dim - 1 - d) for d in range(dim)], device=device)
    nxt_index = (nxt * strides).sum(-1)  # [G, A]
    r, reached = grid_reward(nxt[None], targets[:, None, None, :], reward=reward)  # [K, G, A]
    value = torch.zeros(k, states.shape[0], device=device)
    for _ in range(horizon):
        cont = value[:, nxt_index]  # [K, G, A]
        value = torch.where(reached, r, r + cont).amax(-1)
    return value[torch.arange(k, device=device), (starts * strides).sum(-1)]


# ---------------------------------------------------------------------------------- operators
def _tournament(fitness: torch.Tensor, size: int, generator) -> torch.Tensor:
    k, p = fitness.shape
    aspirants = torch.randint(p, (k, p, size), generator=generator, device=fitness.device)
    fit = torch.gather(fitness[:, None, :].expand(k, p, p), 2, aspirants)
    best = fit.argmax(-1, keepdim=True)
    return torch.gather(aspirants, 2, best).squeeze(-1)  # [K, P]


def _crossover(genotypes: torch.Tensor, prob: float, generator) -> torch.Tensor:
    k, p, length = genotypes.shape
    first, second = genotypes[:, 0::2], genotypes[:, 1::2]
    do = torch.rand(k, p // 2, 1, generator=generator, device=genotypes.device) < prob
    cut = torch.randint(1, length, (k, p // 2, 1), generator=generator, device=genotypes.device)
    head = torch.arange(length, device=genotypes.device) < cut
    swap = do & ~head
    child1 = torch.where(swap, second, first)
    child2 = torch.where(swap, first, second)
    out = torch.empty_like(genotypes)
    out[:, 0::2], out[:, 1::2] = child1, child2
    return out


def _mutate(genotypes: torch.Tensor, prob: float, codon_prob: float, codon_max: int, generator) -> torch.Tensor:
    k, p, length = genotypes.shape
    device = genotypes.device
    individual = torch.rand(k, p, 1, generator=generator, device=device) < prob
    codon = torch.rand(k, p, length, generator=generator, device=device) < codon_prob
    fresh = torch.randint(0, codon_max + 1, (k, p, length), generator=generator, device=device)
    return torch.where(individual & codon, fresh, genotypes)


# ---------------------------------------------------------------------------------- main loop
def evolve_trees(
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    config: EvolutionConfig | None = None,
    seed: int = 0,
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

    Args:
        starts (Tensor): long ``[K, D]`` start cells (D in {2, 3}).
        targets (Tensor): long ``[K, D]`` target cells.

    Keyword Args:
        config (EvolutionConfig, optional): defaults to the authors' settings.
        seed (int, optional): seed of the evolution's own generator. Defaults to 0.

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
            arrays, s, g, config=cfg, generator=generator,
            race_against=None if race_against is None else race_against.reshape(-1),
            best_return=best_possible[pair_index].repeat_interleave(p, 0),
        )
        leaf_action = q.argmax(-1)
        greedy_return, walk_reached, _ = greedy_walk(arrays, leaf_action, s, g, config=cfg)
        # Walks that miss the target rank below every walk that reaches it.
        greedy_return = torch.where(raced | ~walk_reached, float("-inf"), greedy_return)
        return (
            fitness.view(kk, p),
            q.view(kk, p, num_leaves, num_actions),
            greedy_return.view(kk, p),
        )

    best_possible = optimal_returns(starts, targets, cells=cfg.cells, episode_length=cfg.episode_length,
                                    reward=cfg.reward)
    tol = 1e-4
    all_pairs = torch.arange(k, device=device)
    population = torch.randint(0, cfg.codon_max + 1, (k, p, length), generator=generator, device=device)
    pop_fit, pop_q, pop_greedy = evaluate(population, all_pairs)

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

    def check_solved(gen, pair_index, fit, q, greedy, genotypes):
        nonlocal solved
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

    check_solved(0, all_pairs, pop_fit, pop_q, pop_greedy, population)
    history = [hof_fit.clone()]
    for gen in range(1, cfg.generations + 1):
        live = (~solved).nonzero().squeeze(-1)
        if live.numel() == 0:
            break
        parents_fit = pop_fit[live]
        chosen = _tournament(parents_fit, cfg.tournament_size, generator)
        offspring = torch.gather(population[live], 1, chosen[..., None].expand(-1, -1, length))
        offspring = _crossover(offspring, cfg.crossover_prob, generator)
        offspring = _mutate(offspring, cfg.mutation_prob, cfg.mutation_codon_prob, cfg.codon_max, generator)
        off_fit, off_q, off_greedy = evaluate(offspring, live, parents_fit if cfg.racing else None)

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
        check_solved(gen, live, off_fit, off_q, off_greedy, offspring)
        history.append(hof_fit.clone())

    # Unsolved pairs return the evaluated tree with the best deterministic walk that reaches
    # the target, else their hall of fame.
    use_walk = ~solved & torch.isfinite(walk_ret)
    use_hof = ~solved & ~use_walk
    final_geno[use_walk], final_q[use_walk], final_fit[use_walk] = walk_geno[use_walk], walk_q[use_walk], walk_fit[use_walk]
    final_geno[use_hof], final_q[use_hof], final_fit[use_hof] = hof_geno[use_hof], hof_q[use_hof], hof_fit[use_hof]
    arrays = map_genotypes(final_geno, input_dim=dim, num_constants=cfg.num_constants, capacity=cfg.capacity)
    leaf_action = final_q.argmax(-1)
    # A (vanishingly unlikely) invalid hall of fame becomes a single leaf.
    invalid = ~arrays.valid
    if invalid.any():
        arrays = arrays._replace(num_nodes=torch.where(invalid, 0, arrays.num_nodes))
    trees = DecisionTree.from_tree_arrays(arrays, leaf_action, input_dim=dim, num_actions=num_actions)
    arrays = arrays._replace(valid=torch.ones_like(arrays.valid))
    _, reached, steps = greedy_walk(arrays, leaf_action, starts, targets, config=cfg)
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
