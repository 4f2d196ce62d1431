"""Plain reference warm-up: one individual at a time, one grid step at a time.

The same algorithm as ``torchrl_herdt.trees.evolution.evolve_trees`` (same grammar, operators,
Q-learning, fitness and early stop) written the straightforward way, as a per-pair Python
loop over individuals and steps with numpy for the Q-tables -- the style of the authors'
code. Kept only as the peer of the speed comparison in ``bench_warmup.py``; it uses its own
random stream, so its trees differ from the vectorised ones.
"""

from __future__ import annotations

import math

import numpy as np

MOVES = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def decode(genotype, dim, num_constants=20, capacity=16):
    """Leftmost GE mapping; returns (nodes, num_leaves) or None when invalid."""
    nodes = []  # [feature, comparison, threshold, then_child, else_child]
    pos = [5]
    num_leaves = [0]
    if len(genotype) < 5:
        return None
    nodes.append([genotype[2] % dim, genotype[3] % 2, genotype[4] % num_constants, None, None])

    def expand(node):
        for side in (3, 4):
            if pos[0] >= len(genotype):
                return False
            if genotype[pos[0]] % 2 == 0:
                nodes[node][side] = -(num_leaves[0] + 1)
                num_leaves[0] += 1
                pos[0] += 1
            else:
                if pos[0] + 4 >= len(genotype) or len(nodes) >= capacity:
                    return False
                g = genotype
                p = pos[0]
                nodes.append([g[p + 2] % dim, g[p + 3] % 2, g[p + 4] % num_constants, None, None])
                child = len(nodes) - 1
                nodes[node][side] = child
                pos[0] += 5
                if not expand(child):
                    return False
        return True

    return (nodes, num_leaves[0]) if expand(0) else None


def route(nodes, cell):
    code = 0
    while code >= 0:
        f, c, t, a, b = nodes[code]
        x = cell[f]
        code = a if (x < t if c == 0 else x > t) else b
    return -code - 1


def reward(cell, target):
    d = math.sqrt(sum((c - g) ** 2 for c, g in zip(cell, target)))
    return (1.0, True) if d == 0 else (-1.0 / (10.0 * d), False)


def evaluate(tree, start, target, rng, *, episodes, horizon, eps=0.05, gamma=0.9, cells=20):
    if tree is None:
        return -math.inf, None
    nodes, num_leaves = tree
    dim = len(start)
    num_actions = 2 * dim
    q = rng.uniform(-10, 10, size=(num_leaves, num_actions))
    visits = np.zeros_like(q)
    total = 0.0
    for _ in range(episodes):
        cell = list(start)
        leaf = route(nodes, cell)
        for _ in range(horizon):
            a = int(rng.integers(num_actions)) if rng.random() < eps else int(np.argmax(q[leaf]))
            m = MOVES[a]
            cell = [min(max(cell[d] + m[d], 0), cells - 1) for d in range(dim)]
            r, done = reward(cell, target)
            nxt = route(nodes, cell)
            visits[leaf, a] += 1
            boot = 0.0 if done else gamma * float(np.max(q[nxt]))
            q[leaf, a] += (r + boot - q[leaf, a]) / visits[leaf, a]
            total += r
            leaf = nxt
            if done:
                break
    return total / episodes, q


def greedy_return(tree, q, start, target, horizon, cells=20):
    if tree is None:
        return -math.inf
    nodes, _ = tree
    cell = list(start)
    ret = 0.0
    for _ in range(horizon):
        a = int(np.argmax(q[route(nodes, cell)]))
        m = MOVES[a]
        cell = [min(max(cell[d] + m[d], 0), cells - 1) for d in range(len(cell))]
        r, done = reward(cell, target)
        ret += r
        if done:
            return ret
    return -math.inf


def evolve_pair(
    start,
    target,
    best_possible,
    *,
    seed,
    population=50,
    generations=40,
    episodes=50,
    horizon=100,
    length=100,
    codon_max=40000,
    cx=0.5,
    mut=0.5,
    mut_codon=0.1,
):
    """Evolve one tree for one pair; returns (best fitness, generations run, solved)."""
    rng = np.random.default_rng(seed)
    dim = len(start)
    pop = [list(rng.integers(0, codon_max + 1, size=length)) for _ in range(population)]
    fits = []
    for g in pop:
        tree = decode(g, dim)
        f, q = evaluate(tree, start, target, rng, episodes=episodes, horizon=horizon)
        fits.append(f)
        if q is not None and greedy_return(tree, q, start, target, horizon) >= best_possible - 1e-4:
            return max(fits), 0, True
    for gen in range(1, generations + 1):
        off = []
        for _ in range(population):
            a, b = rng.integers(population, size=2)
            off.append(list(pop[a] if fits[a] >= fits[b] else pop[b]))
        for i in range(0, population, 2):
            if rng.random() < cx:
                cut = int(rng.integers(1, length))
                off[i][cut:], off[i + 1][cut:] = off[i + 1][cut:], off[i][cut:]
        for o in off:
            if rng.random() < mut:
                for j in range(length):
                    if rng.random() < mut_codon:
                        o[j] = int(rng.integers(0, codon_max + 1))
        for i, o in enumerate(off):
            tree = decode(o, dim)
            f, q = evaluate(tree, start, target, rng, episodes=episodes, horizon=horizon)
            if f > fits[i]:
                pop[i], fits[i] = o, f
            if q is not None and greedy_return(tree, q, start, target, horizon) >= best_possible - 1e-4:
                return max(fits), gen, True
    return max(fits), generations, False
