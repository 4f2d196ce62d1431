"""Fitness of grid-walking decision trees by leaf Q-learning, and their deterministic walks (DESIGN 4.5).

Everything is batched over ``N`` trees: the ``N`` grid agents, their epsilon-greedy leaf
actions and their Q-learning updates run either in a compiled kernel where every agent is its
own loop (``backend="numba"``, :mod:`torchrl_herdt.trees.leaf_q_kernel`) or as one loop of
tensor steps over all agents (``backend="torch"``, any device). Both backends move and reward
through the same tables, built from :func:`~torchrl_herdt.trees.grid_world.grid_world_step`;
a grid's blocked cells (``blocked=``, an obstacle's) are in its move table, where a move into
one stays put, so both backends, the walks and the optimal returns honour them alike.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from torchrl_herdt.trees import leaf_q_kernel
from torchrl_herdt.trees.evolution_config import EVALUATION_BACKENDS, EvolutionConfig
from torchrl_herdt.trees.grammar import TreeArrays, map_genotypes  # noqa: F401 (map_genotypes: the examples)
from torchrl_herdt.trees.grid_world import (
    DEFAULT_GRID_REWARD,
    check_blocked,
    default_episode_length,
    grid_reward,
    grid_world_step,
)
from torchrl_herdt.trees.tree import leaf_boxes

__all__ = ["evaluate_trees", "greedy_walk", "optimal_returns", "q_learning_update", "shortest_path_lengths"]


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
        diff = torch.zeros(n, side**dim, dtype=torch.int32, device=device)
        strides = [side ** (dim - 1 - d) for d in range(dim)]
        # Inclusion-exclusion over the 2**dim corners of every box.
        for corner in range(2**dim):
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
        table = diff[(slice(None),) + (slice(0, cells),) * dim].reshape(n, cells**dim)
        rows = torch.arange(n, device=device, dtype=torch.int32)[:, None] * num_leaves
        self.table = (table + rows).reshape(-1).contiguous()
        self.offset = torch.arange(n, device=device) * (cells**dim)

    def __call__(self, cell_id: torch.Tensor) -> torch.Tensor:
        return self.table.take(self.offset + cell_id).to(torch.long)


def _cell_ids(cells_tensor: torch.Tensor, cells: int) -> torch.Tensor:
    dim = cells_tensor.shape[-1]
    strides = torch.tensor([cells ** (dim - 1 - d) for d in range(dim)], device=cells_tensor.device)
    return (cells_tensor * strides).sum(-1)


def _grid_cells(dim: int, cells: int, device) -> torch.Tensor:
    """Every cell of the grid, ``[G, D]`` long, in cell-id order."""
    axes = torch.meshgrid(*[torch.arange(cells, device=device)] * dim, indexing="ij")
    return torch.stack([a.reshape(-1) for a in axes], -1)


def _next_cells(dim: int, cells: int, device, blocked=None) -> tuple[torch.Tensor, torch.Tensor]:
    """``(next cell [G, A, D], states [G, D])``: :func:`grid_world_step` from every cell with every action."""
    states = _grid_cells(dim, cells, device)
    num_actions = 2 * dim
    position = states[:, None, :].expand(-1, num_actions, -1)
    action = torch.arange(num_actions, device=device).expand(states.shape[0], -1)
    # the target is irrelevant to the move
    nxt, _, _ = grid_world_step(position, action, position, cells=cells, blocked=blocked)
    return nxt, states


def _move_table(dim: int, cells: int, device, blocked=None) -> tuple[torch.Tensor, torch.Tensor]:
    """Next cell id of every (cell id, action), flattened ``[G * A]``, and the cells ``[G, D]``.

    Built from :func:`grid_world_step`, the one implementation of a grid move: the torch
    backend, the numba kernel and :func:`optimal_returns` all move through this table
    (``blocked``: bool ``[cells] * dim``, cells a move stays out of).
    """
    nxt, states = _next_cells(dim, cells, device, blocked)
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
    blocked: torch.Tensor | None = None,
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
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters (an obstacle's;
            a move into one stays put). Defaults to ``None`` (none).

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
    world = _GridTables.build(starts, targets, config=config, blocked=check_blocked(blocked, dim=dim, cells=cells))

    low, high = float(config.q_init[0]), float(config.q_init[1])
    # Q is laid out action-major [A, N * L]: reductions over actions run along dim 0.
    q = torch.rand(num_actions, nl, generator=generator, device=device) * (high - low) + low
    if backend == "numba":
        return _evaluate_numba(
            arrays, q, world, config=config, generator=generator, race_against=race_against, best_return=best_return
        )
    lookup = _LeafLookup(arrays, dim=dim, cells=cells, num_leaves=num_leaves)
    q_flat = q.view(-1)
    visits = torch.zeros(num_actions * nl, device=device)
    score = torch.arange(num_actions, 0, -1, device=device, dtype=q.dtype)[:, None]
    action_offset = nl
    move, reward_table, target_offset = world.move, world.reward, world.target_offset

    cell = world.start_cell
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


class _GridTables(NamedTuple):
    """The grid world of ``N`` (start, target) pairs as tables, built once per evaluation or walk:
    what the torch loop steps through and, as numpy views (:meth:`kernel_inputs`), the inputs
    both numba kernels begin with."""

    states: torch.Tensor  # [G, D] every cell, in cell-id order
    move: torch.Tensor  # [G * A] next cell id of every (cell id, action)
    reward: torch.Tensor  # [U * G] reward of arriving at each cell, per distinct target
    target_offset: torch.Tensor  # [N] each pair's row of ``reward``
    start_cell: torch.Tensor  # [N] start cell ids

    @classmethod
    def build(cls, starts: torch.Tensor, targets: torch.Tensor, *, config: EvolutionConfig, blocked) -> _GridTables:
        """``blocked``: checked (:func:`check_blocked`), ``None`` for none."""
        dim, cells = starts.shape[-1], config.cells
        move, states = _move_table(dim, cells, starts.device, blocked)
        reward, target_offset = _reward_table(states, targets, config.reward, cells)
        return cls(states, move, reward, target_offset, _cell_ids(starts, cells))

    def kernel_inputs(self, arrays: TreeArrays) -> tuple[np.ndarray, ...]:
        """``(nodes, num_nodes, coords, move, reward, target_offset, start_cell)``: the leading
        arguments of :func:`~torchrl_herdt.trees.leaf_q_kernel.leaf_q_learning` and
        :func:`~torchrl_herdt.trees.leaf_q_kernel.greedy_walk`, with ``arrays``' trees packed
        as ``nodes`` int64 ``[N, C, 5]`` (feature, comparison, threshold, left, right)."""
        nodes = torch.stack([arrays.feature, arrays.comparison, arrays.threshold, arrays.left, arrays.right], -1)
        return (
            nodes.to(torch.long).contiguous().numpy(),
            arrays.num_nodes.to(torch.long).contiguous().numpy(),
            self.states.contiguous().numpy(),
            self.move.contiguous().numpy(),
            self.reward.contiguous().numpy(),
            self.target_offset.contiguous().numpy(),
            self.start_cell.to(torch.long).contiguous().numpy(),
        )


def _evaluate_numba(arrays, q, world: _GridTables, *, config, generator, race_against, best_return):
    """The numba branch of :func:`evaluate_trees`: tables built in torch, numpy views passed in,
    trees routed inside the kernel (tabulating every cell of every tree costs more than the
    whole evaluation in 3-D)."""
    num_actions, nl = q.shape
    n = world.start_cell.shape[0]
    episodes = config.episodes
    # One draw per evaluation keys the kernel's counter-based stream: a seeded evolution is
    # reproducible whatever the thread count.
    seed = int(torch.randint(0, 2**62, (1,), generator=generator).item())
    q = q.view(num_actions, nl).t().contiguous()  # [N * L, A], actions contiguous per leaf
    left = torch.where(arrays.valid, episodes, 0).to(torch.long)
    to_beat = bound = None
    if race_against is not None:
        to_beat = (race_against.to(torch.float32) * episodes).contiguous().numpy()
        bound = None if best_return is None else best_return.to(torch.float32).contiguous().numpy()
    total, raced = leaf_q_kernel.leaf_q_learning(
        *world.kernel_inputs(arrays),
        left.numpy(),
        q.numpy(),
        horizon=config.episode_length,
        epsilon=float(config.epsilon),
        gamma=float(config.gamma),
        seed=seed,
        to_beat=to_beat,
        bound=bound,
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
    blocked: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Deterministic walk of ``N`` trees (leaf actions ``[N, C + 1]``) from their starts.

    Args:
        arrays (TreeArrays): trees ``[N, C]``.
        leaf_action (Tensor): long ``[N, C + 1]``.
        starts, targets (Tensor): long ``[N, D]`` cells.

    Keyword Args:
        config (EvolutionConfig): a resolved config (cells, episode length, reward).
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters. Defaults to
            ``None`` (none).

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
    blocked = check_blocked(blocked, dim=dim, cells=config.cells)
    if _resolve_backend(config.backend, device) == "numba":
        world = _GridTables.build(starts, targets, config=config, blocked=blocked)
        ret, steps = leaf_q_kernel.greedy_walk(
            *world.kernel_inputs(arrays),
            _cell_ids(targets, config.cells).contiguous().numpy(),
            arrays.valid.contiguous().numpy(),
            leaf_action.to(torch.long).contiguous().numpy(),
            horizon=config.episode_length,
        )
        steps = torch.from_numpy(steps)
        return torch.from_numpy(ret), steps >= 0, steps
    lookup = _LeafLookup(arrays, dim=dim, cells=config.cells, num_leaves=num_leaves)
    move, _ = _move_table(dim, config.cells, device, blocked)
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
    blocked: torch.Tensor | None = None,
) -> torch.Tensor:
    """Maximum possible episode return of each (start, target) pair (finite-horizon DP).

    This is the maximum fitness: no policy's mean episode return can exceed it.

    Args:
        starts, targets (Tensor): long ``[K, D]`` cells.

    Keyword Args:
        cells (int, optional): cells per dimension. Defaults to 20.
        episode_length (int, optional): horizon; defaults to 100 (2-D) / 50 (3-D).
        reward (str, optional): see :data:`~torchrl_herdt.trees.grid_world.GRID_REWARDS`.
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters. Defaults to
            ``None`` (none).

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
    nxt, states = _next_cells(dim, cells, device, check_blocked(blocked, dim=dim, cells=cells))  # [G, A, D]
    nxt_index = _cell_ids(nxt, cells)  # [G, A]
    r, reached = grid_reward(nxt[None], targets[:, None, None, :], reward=reward)  # [K, G, A]
    value = torch.zeros(k, states.shape[0], device=device)
    for _ in range(horizon):
        cont = value[:, nxt_index]  # [K, G, A]
        value = torch.where(reached, r, r + cont).amax(-1)
    return value[torch.arange(k, device=device), _cell_ids(starts, cells)]


def shortest_path_lengths(
    starts: torch.Tensor,
    targets: torch.Tensor,
    *,
    cells: int = 20,
    blocked: torch.Tensor | None = None,
    max_steps: int | None = None,
) -> torch.Tensor:
    """Fewest grid moves from each start to its target, walking around blocked cells.

    Breadth-first from every target at once: each round lowers a cell's distance to one more
    than the least of its neighbours' (through the move table, so a move into a blocked cell
    is no move). Without blocked cells it is the Manhattan distance.

    Args:
        starts, targets (Tensor): long ``[K, D]`` cells.

    Keyword Args:
        cells (int, optional): cells per dimension. Defaults to 20.
        blocked (Tensor, optional): bool ``[cells] * D`` cells no move enters. Defaults to
            ``None`` (none: the Manhattan distance, computed directly).
        max_steps (int, optional): search no further (an episode's length); a target further
            away, or walled off, gets -1. Defaults to ``cells ** D`` (no limit).

    Returns:
        long ``[K]``: the number of moves, 0 where a start is its target, -1 where there is none.

    Examples:
        >>> wall = torch.zeros(5, 5, dtype=torch.bool)
        >>> wall[1:, 2] = True  # a wall across y = 2, open at x = 0
        >>> shortest_path_lengths(torch.tensor([[3, 0]]), torch.tensor([[3, 4]]), cells=5, blocked=wall)
        tensor([10])
    """
    k, dim = starts.shape
    manhattan = (starts - targets).abs().sum(-1)
    limit = cells**dim if max_steps is None else int(max_steps)
    if check_blocked(blocked, dim=dim, cells=cells) is None:
        return torch.where(manhattan <= limit, manhattan, -1)
    distance = _target_distances(targets, cells=cells, blocked=blocked, limit=limit)
    found = distance[torch.arange(k, device=starts.device), _cell_ids(starts, cells)]
    return torch.where(found <= limit, found, -1)


def _target_distances(targets: torch.Tensor, *, cells: int, blocked: torch.Tensor, limit: int) -> torch.Tensor:
    """Fewest moves from every cell to each target, long ``[K, G]`` (``G + 1`` where more than
    ``limit`` or none): breadth-first from all targets at once through the move table."""
    k, dim = targets.shape
    nxt, _ = _next_cells(dim, cells, targets.device, blocked)
    neighbours = _cell_ids(nxt, cells)  # [G, A]
    distance = torch.full((k, cells**dim), cells**dim + 1, dtype=torch.long, device=targets.device)
    distance[torch.arange(k, device=targets.device), _cell_ids(targets, cells)] = 0
    for _ in range(limit):
        # moves between open cells are reversible (a blocked move stays put), so the distance
        # to the target is the distance from it
        updated = torch.minimum(distance, distance[:, neighbours].amin(-1) + 1)
        if torch.equal(updated, distance):
            break
        distance = updated
    return distance
