"""Target-informed genotypes for the warm-up's initial population (beyond the paper; DESIGN 4.4).

The authors draw the initial population at random. In 3-D a random genotype rarely encodes
conditions at the target's coordinates, which a tree needs to stop at the target, so at their
budget most 3-D trees never arrive (benchmarks/studies/warm-up.md). A *bracket*
genotype encodes the chain

    if x_0 < t_0: leaf  elif x_0 > t_0: leaf  elif x_1 < t_1: leaf  elif ...  elif x_{D-1} < t_{D-1}: leaf  else: leaf

around the pair's target ``t``: ``2 D - 1`` conditions and ``2 D`` leaves, whose actions leaf
Q-learning then learns as for any other individual (the tree only fixes the regions). Seeding a
share of the population with it gives the evolution a tree that can walk a shortest path; the
rest of the population stays random, and selection decides.

Where an obstacle stands between a start and its target the bracket's walk stops at it. A
*detour* genotype splits the grid at the obstacle's far side along the axis it has to be
passed on, ``if x_v > b: <bracket around the target> else: <bracket around a waypoint>``
(``<`` when the target lies below), the waypoint being where a shortest path around the
obstacle crosses that side (:func:`detour_plans`, :func:`detour_genotypes`).
"""

from __future__ import annotations

import torch

from torchrl_herdt.trees.grammar import CODONS_PER_NODE

__all__ = ["bracket_genotypes", "bracket_length", "detour_genotypes", "detour_plans"]


def bracket_length(input_dim: int) -> int:
    """Codons a bracket genotype reads: ``6 n + 1`` for its ``n = 2 D - 1`` conditions."""
    return CODONS_PER_NODE * (2 * input_dim - 1) + 1


def bracket_genotypes(
    targets: torch.Tensor,
    *,
    genotype_length: int,
    codon_max: int,
    num_constants: int,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Genotypes ``long [K, L]`` whose trees bracket each target cell (see the module docs).

    Each codon is drawn at random among the values in ``[0, codon_max]`` that select the
    wanted production (``codon mod n``), so seeded genotypes differ in their codons while they
    map to the same tree; the codons past the tree are random.

    Args:
        targets (Tensor): long ``[K, D]`` target cells, each in ``[0, num_constants)``.

    Keyword Args:
        genotype_length (int): ``L``, at least :func:`bracket_length`.
        codon_max (int): codons lie in ``[0, codon_max]``.
        num_constants (int): the grammar's constants ``0..num_constants - 1``.
        generator (torch.Generator, optional): the random source.

    Examples:
        >>> from torchrl_herdt.trees.grammar import map_genotypes
        >>> g = bracket_genotypes(torch.tensor([[3, 7]]), genotype_length=30, codon_max=40000, num_constants=20)
        >>> arrays = map_genotypes(g, input_dim=2)
        >>> arrays.num_nodes.item(), arrays.feature[0, :3].tolist(), arrays.comparison[0, :3].tolist()
        (3, [0, 0, 1], [0, 1, 0])
        >>> arrays.threshold[0, :3].tolist()
        [3, 3, 7]
    """
    targets = torch.as_tensor(targets)
    if targets.ndim != 2 or targets.is_floating_point():
        raise ValueError(f"targets must be integer cells [K, D], got {tuple(targets.shape)} {targets.dtype}.")
    k, dim = targets.shape
    if genotype_length < bracket_length(dim):
        raise ValueError(f"a {dim}-D bracket needs genotype_length >= {bracket_length(dim)}, got {genotype_length}.")
    if targets.numel() and (int(targets.min()) < 0 or int(targets.max()) >= num_constants):
        raise ValueError(f"target cells must lie in [0, {num_constants - 1}] (the grammar's constants).")
    device = targets.device
    # (variable, comparison) of the chain's conditions: lt and gt per axis, lt alone on the last
    conditions = [(d, c) for d in range(dim) for c in (0, 1)][:-1]

    # the production each codon must select, and how many productions its non-terminal has
    # (0 = any: a single-production non-terminal); column j of `wanted` is codon j
    wanted, choices = [], []

    def codon(value, n):
        wanted.append(value)
        choices.append(n)

    for i, (var, comp) in enumerate(conditions):
        if i == 0:
            codon(0, 1)  # <dt> ::= <if>
        else:
            codon(0, 2)  # the previous node's then-branch: a leaf
            codon(1, 2)  # its else-branch: <if>, this node
        codon(0, 1)  # <if> ::= if <condition> then <action> else <action>
        codon(var, dim)
        codon(comp, 2)
        codon(-1, num_constants)  # the constant: the target's coordinate on this axis, below
    codon(0, 2)  # the last node's then-branch: a leaf
    codon(0, 2)  # and its else-branch
    n = torch.tensor(choices, device=device)
    value = torch.tensor(wanted, device=device).expand(k, -1).clone()
    const_columns = [j for j, (w, c) in enumerate(zip(wanted, choices)) if w == -1]
    value[:, const_columns] = targets[:, [var for var, _ in conditions]].to(value.dtype)
    # a random codon in [0, codon_max] with codon mod n == value
    room = (codon_max - value) // n + 1
    draw = (torch.rand(k, len(wanted), generator=generator, device=device) * room).long()
    genotypes = torch.randint(0, codon_max + 1, (k, genotype_length), generator=generator, device=device)
    genotypes[:, : len(wanted)] = value + n * draw
    return genotypes


def _bracket_tree(target: torch.Tensor, dim: int, last_axis: torch.Tensor | None = None):
    """The bracket chain around ``target`` (``[K, D]``) as nested ``(var, comp, const, then,
    else)`` nodes (``[K]`` each, ``None`` being a leaf). Its axes come in order, except that
    ``last_axis`` (``[K]``, optional) is moved to the end: its walk moves along that axis last."""
    k = target.shape[0]
    axes = torch.arange(dim, device=target.device).expand(k, dim)
    if last_axis is not None:
        axes = torch.where(axes == last_axis[:, None], dim, axes).argsort(-1)
    conditions = [(axes[:, j], c) for j in range(dim) for c in (0, 1)][:-1]
    node = None
    for var, comp in reversed(conditions):
        node = (var, torch.full_like(var, comp), target.gather(1, var[:, None]).squeeze(1), None, node)
    return node


def _tree_genotypes(tree, k: int, *, dim: int, genotype_length: int, codon_max: int, num_constants: int, generator):
    """Genotypes ``long [K, L]`` mapping to the nested ``tree`` (constants ``[K]`` per node)."""
    wanted, choices = [], []

    def codon(value, n):
        wanted.append(value if isinstance(value, torch.Tensor) else torch.full((k,), value))
        choices.append(n)

    def expand(node):
        var, comp, const, then, other = node
        codon(0, 1)  # <if> ::= if <condition> then <action> else <action>
        codon(var, dim)
        codon(comp, 2)
        codon(const.long(), num_constants)
        for child in (then, other):  # leftmost first: the then-branch's subtree before the else-branch
            if child is None:
                codon(0, 2)  # <action> ::= leaf
            else:
                codon(1, 2)  # <action> ::= <if>
                expand(child)

    codon(0, 1)  # <dt> ::= <if>
    expand(tree)
    if len(wanted) > genotype_length:
        raise ValueError(f"the tree needs {len(wanted)} codons, more than genotype_length={genotype_length}.")
    value = torch.stack([w.to(torch.long) for w in wanted], -1)
    n = torch.tensor(choices, device=value.device)
    # a random codon in [0, codon_max] with codon mod n == value, as for the bracket
    room = (codon_max - value) // n + 1
    draw = (torch.rand(k, len(wanted), generator=generator, device=value.device) * room).long()
    genotypes = torch.randint(0, codon_max + 1, (k, genotype_length), generator=generator, device=value.device)
    genotypes[:, : len(wanted)] = value + n * draw
    return genotypes


def detour_genotypes(
    axis: torch.Tensor,
    comparison: torch.Tensor,
    threshold: torch.Tensor,
    waypoints: torch.Tensor,
    targets: torch.Tensor,
    *,
    genotype_length: int,
    codon_max: int,
    num_constants: int,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """Genotypes ``long [K, L]`` of ``if x_axis <comparison> threshold: <bracket(target)> else:
    <bracket(waypoint)>`` (comparison 0: ``<``, 1: ``>``), one per row; the waypoint's bracket
    takes the split axis last.

    Args:
        axis, comparison, threshold (Tensor): long ``[K]``, the split.
        waypoints, targets (Tensor): long ``[K, D]`` cells in ``[0, num_constants)``.

    Keyword Args:
        genotype_length, codon_max, num_constants, generator: as :func:`bracket_genotypes`
            (a detour reads ``12 D - 5`` codons: 43 in 2-D, 67 in 3-D).

    Examples:
        >>> from torchrl_herdt.trees.grammar import map_genotypes
        >>> g = detour_genotypes(torch.tensor([1]), torch.tensor([1]), torch.tensor([8]), torch.tensor([[15, 8]]),
        ...                      torch.tensor([[13, 9]]), genotype_length=100, codon_max=40000, num_constants=20)
        >>> arrays = map_genotypes(g, input_dim=2)
        >>> arrays.num_nodes.item(), arrays.threshold[0, :7].tolist()  # the split, the target's chain, the waypoint's
        (7, [8, 13, 13, 9, 15, 15, 8])
    """
    targets, waypoints = torch.as_tensor(targets), torch.as_tensor(waypoints)
    if targets.ndim != 2 or waypoints.shape != targets.shape or targets.is_floating_point():
        raise ValueError(
            f"targets and waypoints must be integer cells [K, D], got {tuple(targets.shape)} and {tuple(waypoints.shape)}."
        )
    k, dim = targets.shape
    for name, value in (("targets", targets), ("waypoints", waypoints), ("threshold", threshold)):
        if value.numel() and (int(value.min()) < 0 or int(value.max()) >= num_constants):
            raise ValueError(f"{name} must lie in [0, {num_constants - 1}] (the grammar's constants).")
    tree = (
        axis.long(),
        comparison.long(),
        threshold.long(),
        _bracket_tree(targets, dim),
        # towards the waypoint along the split axis last: first round the obstacle's side
        # (the waypoint's other coordinates), then up to it
        _bracket_tree(waypoints, dim, last_axis=axis.long()),
    )
    return _tree_genotypes(
        tree,
        k,
        dim=dim,
        genotype_length=genotype_length,
        codon_max=codon_max,
        num_constants=num_constants,
        generator=generator,
    )


def detour_plans(starts: torch.Tensor, targets: torch.Tensor, *, cells: int, blocked: torch.Tensor):
    """Where each pair's detour tree splits the grid, from where the bracket's walk is stopped.

    The bracket's walk moves along the first axis on which it is off the target (x, then y,
    then z). Where that walk runs into a blocked cell while moving along axis ``v``, the split
    is at the obstacle's far side on ``v``, ``b`` (the last blocked coordinate straight on from
    there): ``x_v > b`` when the walk was moving up, ``x_v < b`` when down. The waypoint is where
    a shortest path around the obstacle last crosses from the near side to the far side. A pair
    gets a plan where its bracket walk is stopped and a shortest path exists.

    Args:
        starts, targets (Tensor): long ``[K, D]`` cells.

    Keyword Args:
        cells (int): cells per dimension.
        blocked (Tensor): bool ``[cells] * D``.

    Returns:
        ``(has_plan bool [K], axis long [K], comparison long [K], threshold long [K],
        waypoint long [K, D])``; rows without a plan hold zeros.

    Examples:
        >>> wall = torch.zeros(20, 20, dtype=torch.bool)
        >>> wall[12:15, 7:9] = True  # the FetchPush box on the authors' grid
        >>> ok, axis, comp, b, w = detour_plans(torch.tensor([[13, 6]]), torch.tensor([[13, 9]]), cells=20, blocked=wall)
        >>> ok.tolist(), axis.tolist(), comp.tolist(), b.tolist(), w.tolist()
        ([True], [1], [1], [8], [[15, 8]])
    """
    from torchrl_herdt.trees.fitness import _cell_ids, _next_cells, _target_distances

    k, dim = starts.shape
    device = starts.device
    rows = torch.arange(k, device=device)
    # the bracket's walk, all pairs together, until it arrives or runs into a blocked cell
    cell = starts.clone()
    stopped = torch.zeros(k, dtype=torch.bool, device=device)
    axis = torch.zeros(k, dtype=torch.long, device=device)
    step = torch.zeros(k, dtype=torch.long, device=device)
    wall = torch.zeros_like(starts)
    for _ in range(int((targets - starts).abs().sum(-1).max()) if k else 0):
        off = cell != targets
        moving = off.any(-1) & ~stopped
        if not moving.any():
            break
        d = off.to(torch.int8).argmax(-1)
        sign = torch.sign(targets[rows, d] - cell[rows, d])
        ahead = cell.clone()
        ahead[rows, d] += sign
        hit = moving & blocked[ahead.unbind(-1)]
        axis, step = torch.where(hit, d, axis), torch.where(hit, sign, step)
        wall = torch.where(hit[:, None], ahead, wall)
        stopped |= hit
        cell = torch.where((moving & ~hit)[:, None], ahead, cell)
    # the obstacle's far side: straight on from the first blocked cell while blocked
    far = wall[rows, axis].clone()
    probe = wall.clone()
    probing = stopped.clone()
    for _ in range(cells):
        probe[rows, axis] = (probe[rows, axis] + step).clamp(0, cells - 1)
        probing &= (probe[rows, axis] != far) & blocked[probe.unbind(-1)]
        if not probing.any():
            break
        far = torch.where(probing, probe[rows, axis], far)
    up = step > 0
    distance = _target_distances(targets, cells=cells, blocked=blocked, limit=cells**dim)  # [K, G]
    neighbours = _cell_ids(_next_cells(dim, cells, device, blocked)[0], cells)  # [G, A]
    strides = torch.tensor([cells ** (dim - 1 - d) for d in range(dim)], device=device)
    here_id = _cell_ids(starts, cells)
    has_plan = stopped & (distance[rows, here_id] <= cells**dim)
    waypoint = torch.zeros_like(starts)
    # follow a shortest path (the first neighbour one step closer) and note where it crosses
    for _ in range(int(distance[rows, here_id][has_plan].max()) if has_plan.any() else 0):
        here = distance[rows, here_id]
        options = neighbours[here_id]  # [K, A]
        closer = distance[rows[:, None], options] == (here - 1)[:, None]
        next_id = torch.where(here > 0, options[rows, closer.to(torch.int8).argmax(-1)], here_id)
        now = (here_id[:, None] // strides) % cells
        then = (next_id[:, None] // strides) % cells
        near_side = torch.where(up, now[rows, axis] <= far, now[rows, axis] >= far)
        far_side = torch.where(up, then[rows, axis] > far, then[rows, axis] < far)
        crossing = has_plan & (here > 0) & near_side & far_side
        waypoint = torch.where(crossing[:, None], now, waypoint)
        here_id = next_id
    return (
        has_plan,
        torch.where(has_plan, axis, 0),
        torch.where(has_plan, up.long(), 0),
        torch.where(has_plan, far, 0),
        torch.where(has_plan[:, None], waypoint, 0),
    )
