"""Compiled (numba) backend of the leaf Q-learning evaluation of :func:`evaluate_trees`.

The torch backend steps all ``N`` grid agents together, so every step costs a few dozen small
tensor ops over all agents and the loop runs until the slowest agent finishes. Here every
agent is an independent loop (its ``episodes`` episodes run one after the other and it stops
as soon as it is done or raced), and the agents run in parallel with ``numba.prange``.

Randomness is counter-based: the draw of agent ``i`` at its step ``s`` is
``splitmix64(key_i + s * golden)`` with ``key_i = splitmix64(seed ^ splitmix64(i))``, so the
result depends on ``(seed, i, s)`` only -- not on the thread schedule, the number of threads,
or whether other agents were raced. One 64-bit draw per step gives both the exploration coin
(its top 24 bits) and the random action (its low 32 bits, Lemire's multiply-shift).

Agents move only through the ``move`` table (next cell of every cell and action), which the
caller builds from the grid step (:func:`torchrl_herdt.trees.fitness._move_table`, one tensor
op over all cells): a grid's blocked cells are in it, a move into one leading back to the cell
it left, so the kernel honours an obstacle with no per-step test.

numba is imported lazily: the package works without it (:func:`numba_available` is then
``False`` and :func:`evaluate_trees` uses the torch backend). The kernel is compiled with
``cache=True``, so the compile cost (a few seconds) is paid once per machine.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["numba_available", "leaf_q_learning", "greedy_walk", "kernel_compile_seconds"]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S24 = np.uint64(24)
_S27 = np.uint64(27)
_S30 = np.uint64(30)
_S31 = np.uint64(31)
_S32 = np.uint64(32)
_S40 = np.uint64(40)
_LOW32 = np.uint64(0xFFFFFFFF)
_TWO_POW_M24 = np.float32(1.0 / 16777216.0)

# Replaced by numba.prange / the jitted mixer when the kernel is built (numba resolves globals
# at compile time); plain Python before that.
prange = range

_STATE = {"kernel": None, "available": None, "compile_seconds": None}


def _splitmix64(x):
    x = x + _GOLDEN
    x = (x ^ (x >> _S30)) * _MIX1
    x = (x ^ (x >> _S27)) * _MIX2
    return x ^ (x >> _S31)


_mix = _splitmix64
_route = None  # the jitted _route_leaf once built


def _route_leaf(nodes, num_nodes, coords, i, cell):
    # nodes[i, j] = (feature, comparison, threshold, then child, else child); a child < 0 is
    # leaf -(child + 1). A tree without internal nodes is the single leaf 0.
    if num_nodes[i] == 0:
        return 0
    code = 0
    while code >= 0:
        x = coords[cell, nodes[i, code, 0]]
        threshold = nodes[i, code, 2]
        if nodes[i, code, 1] == 0:
            holds = x < threshold
        else:
            holds = x > threshold
        code = nodes[i, code, 3] if holds else nodes[i, code, 4]
    return -code - 1


def _leaf_q_agents(
    nodes,
    num_nodes,
    coords,
    move,
    reward,
    target_offset,
    start_cell,
    episodes_left,
    q,
    visits,
    to_beat,
    bound,
    num_leaves,
    num_actions,
    horizon,
    epsilon,
    gamma,
    seed,
    racing,
    total,
    raced,
):
    n = start_cell.shape[0]
    for i in prange(n):
        left = episodes_left[i]
        tot = np.float32(0.0)
        if left > 0:
            key = _mix(seed ^ _mix(np.uint64(i)))
            base = i * num_leaves
            t_off = target_offset[i]
            start = start_cell[i]
            start_row = base + _route(nodes, num_nodes, coords, i, start)
            cell = start
            row = start_row
            t = 0
            step = 0
            while left > 0:
                z = _mix(key + np.uint64(step) * _GOLDEN)
                qrow = row * num_actions
                best = q[qrow]
                action = 0
                for a in range(1, num_actions):
                    if q[qrow + a] > best:  # strict: ties go to the lowest action, as in torch
                        best = q[qrow + a]
                        action = a
                if np.float32(z >> _S40) * _TWO_POW_M24 < epsilon:
                    action = np.int64(((z & _LOW32) * np.uint64(num_actions)) >> _S32)
                new_cell = move[cell * num_actions + action]
                r = reward[t_off + new_cell]
                reached = r > np.float32(0.5)
                next_row = base + _route(nodes, num_nodes, coords, i, new_cell)
                idx = qrow + action
                visits[idx] += np.float32(1.0)
                alpha = np.float32(1.0) / visits[idx]
                boot = np.float32(0.0)
                if not reached:
                    nrow = next_row * num_actions
                    nbest = q[nrow]
                    for a in range(1, num_actions):
                        if q[nrow + a] > nbest:
                            nbest = q[nrow + a]
                    boot = gamma * nbest
                current = q[idx]
                q[idx] = current + alpha * (r + boot - current)
                tot += r
                t += 1
                if reached or t >= horizon:
                    left -= 1
                    t = 0
                    cell = start
                    row = start_row
                else:
                    cell = new_cell
                    row = next_row
                # Racing every 8 steps, on the same schedule as the torch backend.
                if racing and step % 8 == 7 and left > 0:
                    upper = tot + np.float32(1.0) + np.float32(max(left - 1, 0)) * bound[i]
                    if upper <= to_beat[i]:
                        tot = upper
                        left = 0
                        raced[i] = True
                step += 1
        total[i] = tot


def _greedy_walk_agents(
    nodes,
    num_nodes,
    coords,
    move,
    reward,
    target_offset,
    start_cell,
    goal_cell,
    valid,
    leaf_action,
    horizon,
    num_actions,
    ret,
    steps,
):
    n = start_cell.shape[0]
    for i in prange(n):
        steps[i] = -1
        if not valid[i]:
            ret[i] = -np.inf
            continue
        cell = start_cell[i]
        tot = np.float32(0.0)
        for s in range(horizon):
            cell = move[cell * num_actions + leaf_action[i, _route(nodes, num_nodes, coords, i, cell)]]
            tot += reward[target_offset[i] + cell]
            if cell == goal_cell[i]:
                steps[i] = s + 1
                break
        ret[i] = tot


def numba_available() -> bool:
    """Whether numba can be imported (the result is cached)."""
    if _STATE["available"] is None:
        try:
            import numba  # noqa: F401
        except ImportError:
            _STATE["available"] = False
        else:
            _STATE["available"] = True
    return _STATE["available"]


def _kernels():
    if _STATE["kernel"] is None:
        if not numba_available():
            raise ImportError("the numba backend needs numba (pip install numba); use backend='torch'.")
        import numba
        import torch

        # numba's OpenMP threading layer shares libgomp with torch, and launching its pool
        # can undo torch.set_num_threads: restore torch's setting afterwards.
        torch_threads = torch.get_num_threads()
        g = globals()
        g["prange"] = numba.prange
        g["_mix"] = numba.njit(cache=True, inline="always")(_splitmix64)
        g["_route"] = numba.njit(cache=True)(_route_leaf)
        learn = numba.njit(cache=True, parallel=True, nogil=True)(_leaf_q_agents)
        walk = numba.njit(cache=True, parallel=True, nogil=True)(_greedy_walk_agents)
        t0 = time.perf_counter()
        # Compile (or load from the cache) with the exact argument types of real calls.
        i64, f32 = np.zeros(1, np.int64), np.zeros(1, np.float32)
        nodes, coords = np.zeros((1, 1, 5), np.int64), np.zeros((1, 1), np.int64)
        learn(
            nodes,
            i64,
            coords,
            i64,
            f32,
            i64,
            i64,
            i64,
            f32.copy(),
            f32.copy(),
            f32,
            f32,
            1,
            1,
            1,
            np.float32(0.0),
            np.float32(0.0),
            np.uint64(0),
            False,
            f32.copy(),
            np.zeros(1, np.bool_),
        )
        walk(
            nodes,
            i64,
            coords,
            i64,
            f32,
            i64,
            i64,
            i64,
            np.zeros(1, np.bool_),
            np.zeros((1, 1), np.int64),
            1,
            1,
            f32.copy(),
            i64.copy(),
        )
        _STATE["compile_seconds"] = time.perf_counter() - t0
        torch.set_num_threads(torch_threads)
        _STATE["kernel"] = (learn, walk)
    return _STATE["kernel"]


def kernel_compile_seconds() -> float | None:
    """Seconds this process spent compiling the kernel, or loading it from numba's cache
    (``None`` before the first call)."""
    return _STATE["compile_seconds"]


def _check(**arrays):
    for name, (arr, dtype, ndim) in arrays.items():
        if not isinstance(arr, np.ndarray) or arr.dtype != dtype or arr.ndim != ndim or not arr.flags.c_contiguous:
            got = f"{arr.dtype} {arr.ndim}-D" if isinstance(arr, np.ndarray) else type(arr).__name__
            raise TypeError(f"{name} must be a C-contiguous {ndim}-D {np.dtype(dtype).name} array, got {got}.")


def leaf_q_learning(
    nodes: np.ndarray,
    num_nodes: np.ndarray,
    coords: np.ndarray,
    move: np.ndarray,
    reward: np.ndarray,
    target_offset: np.ndarray,
    start_cell: np.ndarray,
    episodes_left: np.ndarray,
    q: np.ndarray,
    *,
    horizon: int,
    epsilon: float,
    gamma: float,
    seed: int,
    to_beat: np.ndarray | None = None,
    bound: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Run every agent's episodes of leaf Q-learning; ``q`` is updated in place.

    Agent ``i`` starts each episode at cell ``start_cell[i]``; its tree ``nodes[i]`` routes a
    cell (coordinates ``coords[cell]``) to a leaf ``l`` whose Q-values are row ``i * L + l`` of
    ``q``; action ``a`` moves it to ``move[cell * A + a]`` and earns
    ``reward[target_offset[i] + next]`` (``> 0.5`` means the target is reached). Eq. 6 with
    ``alpha = 1 / visits``; the bootstrap is the next cell's leaf (0 on reaching the target); an
    episode ends on reaching or after ``horizon`` steps. Greedy ties go to the lowest action.

    Args:
        nodes (ndarray): int64 ``[N, C, 5]`` (feature, comparison 0: ``<`` / 1: ``>``, threshold,
            then child, else child) per internal node; a child ``< 0`` is leaf ``-(child + 1)``.
        num_nodes (ndarray): int64 ``[N]`` internal nodes (0: the single leaf 0).
        coords (ndarray): int64 ``[G, D]`` coordinates of every cell id.
        move (ndarray): int64 ``[G * A]`` next cell of every (cell, action) (the cell itself
            where a move is blocked, by the border or an obstacle).
        reward (ndarray): float32 ``[U * G]`` reward of arriving at a cell, per distinct target.
        target_offset (ndarray): int64 ``[N]`` offset of each agent's target in ``reward``.
        start_cell (ndarray): int64 ``[N]``.
        episodes_left (ndarray): int64 ``[N]`` episodes to run (0 for an invalid tree).
        q (ndarray): float32 ``[N * L, A]`` initial leaf Q-values, updated in place.

    Keyword Args:
        horizon (int): episode step limit.
        epsilon (float): exploration probability.
        gamma (float): discount.
        seed (int): key of the counter-based random stream (taken mod ``2**64``).
        to_beat (ndarray, optional): float32 ``[N]`` return sum to beat (racing): every 8 steps
            an agent stops once ``sum so far + 1 + (episodes left - 1) * bound <= to_beat``, its
            sum set to that bound. ``bound`` (float32 ``[N]``, the best episode return) defaults to 1.

    Returns:
        ``(return sum float32 [N], raced bool [N])``.

    Examples:
        >>> import numpy as np
        >>> nodes = np.zeros((1, 1, 5), np.int64); coords = np.array([[0], [1]])
        >>> move = np.array([1, 0, 1, 0])  # 2 cells on a line, actions +x / -x
        >>> reward = np.array([-0.1, 1.0], np.float32)  # target: cell 1
        >>> q = np.zeros((1, 2), np.float32)
        >>> total, raced = leaf_q_learning(nodes, np.array([0]), coords, move, reward, np.array([0]), np.array([0]),
        ...                                np.array([3]), q, horizon=5, epsilon=0.0, gamma=0.9, seed=0)
        >>> total.tolist(), q.tolist()
        ([3.0], [[1.0, 0.0]])
    """
    n = start_cell.shape[0]
    _check(
        nodes=(nodes, np.int64, 3),
        num_nodes=(num_nodes, np.int64, 1),
        coords=(coords, np.int64, 2),
        move=(move, np.int64, 1),
        reward=(reward, np.float32, 1),
        target_offset=(target_offset, np.int64, 1),
        start_cell=(start_cell, np.int64, 1),
        episodes_left=(episodes_left, np.int64, 1),
        q=(q, np.float32, 2),
    )
    num_actions = q.shape[1]
    if nodes.shape[0] != n or q.shape[0] % max(n, 1) or (n == 0 and q.shape[0]):
        raise ValueError(
            f"nodes [N, C, 5] and q [N * L, A] must match start_cell's N={n}, got {nodes.shape} and {q.shape}."
        )
    if move.shape[0] != coords.shape[0] * num_actions:
        raise ValueError(f"move must have G * A = {coords.shape[0] * num_actions} entries, got {move.shape[0]}.")
    racing = to_beat is not None
    if racing:
        to_beat = np.ascontiguousarray(to_beat, dtype=np.float32)
        bound = np.ones(n, np.float32) if bound is None else np.ascontiguousarray(bound, dtype=np.float32)
    else:
        to_beat = bound = np.zeros(n, np.float32)
    total = np.zeros(n, np.float32)
    raced = np.zeros(n, np.bool_)
    visits = np.zeros(q.size, np.float32)
    learn, _ = _kernels()
    learn(
        nodes,
        num_nodes,
        coords,
        move,
        reward,
        target_offset,
        start_cell,
        episodes_left,
        q.reshape(-1),
        visits,
        to_beat,
        bound,
        q.shape[0] // max(n, 1),
        int(num_actions),
        int(horizon),
        np.float32(epsilon),
        np.float32(gamma),
        np.uint64(int(seed) % (1 << 64)),
        bool(racing),
        total,
        raced,
    )
    return total, raced


def greedy_walk(
    nodes: np.ndarray,
    num_nodes: np.ndarray,
    coords: np.ndarray,
    move: np.ndarray,
    reward: np.ndarray,
    target_offset: np.ndarray,
    start_cell: np.ndarray,
    goal_cell: np.ndarray,
    valid: np.ndarray,
    leaf_action: np.ndarray,
    *,
    horizon: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic walks of ``N`` trees with fixed leaf actions (inputs as in :func:`leaf_q_learning`).

    Args:
        goal_cell (ndarray): int64 ``[N]`` target cell ids.
        valid (ndarray): bool ``[N]``; invalid trees get return ``-inf``.
        leaf_action (ndarray): int64 ``[N, L]`` action of every leaf.

    Keyword Args:
        horizon (int): step limit.

    Returns:
        ``(return float32 [N], steps int64 [N])``: the return up to and including the target
        (or over ``horizon`` steps); steps is -1 where the target is not reached.

    Examples:
        >>> import numpy as np
        >>> nodes = np.zeros((1, 1, 5), np.int64); coords = np.array([[0], [1], [2]])
        >>> move = np.array([1, 0, 2, 0, 2, 1])  # 3 cells on a line, actions +x / -x
        >>> reward = np.array([-0.2, -0.1, 1.0], np.float32)  # target: cell 2
        >>> ret, steps = greedy_walk(nodes, np.array([0]), coords, move, reward, np.array([0]), np.array([0]),
        ...                          np.array([2]), np.array([True]), np.array([[0]]), horizon=5)
        >>> [round(v, 4) for v in ret.tolist()], steps.tolist()
        ([0.9], [2])
    """
    n = start_cell.shape[0]
    _check(
        nodes=(nodes, np.int64, 3),
        num_nodes=(num_nodes, np.int64, 1),
        coords=(coords, np.int64, 2),
        move=(move, np.int64, 1),
        reward=(reward, np.float32, 1),
        target_offset=(target_offset, np.int64, 1),
        start_cell=(start_cell, np.int64, 1),
        goal_cell=(goal_cell, np.int64, 1),
        valid=(valid, np.bool_, 1),
        leaf_action=(leaf_action, np.int64, 2),
    )
    if leaf_action.shape[0] != n or nodes.shape[0] != n:
        raise ValueError(f"nodes and leaf_action must have N={n} rows, got {nodes.shape} and {leaf_action.shape}.")
    num_actions = move.shape[0] // max(coords.shape[0], 1)
    ret = np.zeros(n, np.float32)
    steps = np.zeros(n, np.int64)
    _, walk = _kernels()
    walk(
        nodes,
        num_nodes,
        coords,
        move,
        reward,
        target_offset,
        start_cell,
        goal_cell,
        valid,
        leaf_action,
        int(horizon),
        int(num_actions),
        ret,
        steps,
    )
    return ret, steps
