"""Genotype-to-tree mapping of grammatical evolution with the grammar of paper Table 1.

Grammar (one codon is read for every expansion of a non-terminal, including the
single-production ones, the leftmost non-terminal first, production ``codon mod n``)::

    <dt>        ::= <if>                                              (n = 1)
    <if>        ::= if <condition> then <action> else <action>        (n = 1)
    <condition> ::= x_0 <comp_op> <const> | ... | x_{D-1} <comp_op> <const>   (n = D)
    <comp_op>   ::= lt | gt                                           (n = 2)
    <const>     ::= 0 | 1 | ... | 19                                  (n = num_constants)
    <action>    ::= leaf | <if>                                       (n = 2)

``<condition>`` chooses the input variable (Table 1's ``input_var``) and all variables share
the same constants. So the root costs 5 codons (``dt``, ``if``, variable, comparison, constant),
every further internal node 5 (its ``action`` codon choosing ``<if>`` and its own 4) and every
leaf 1; a tree with ``n`` internal nodes reads ``6 n + 1`` codons. There is no wrapping: a
genotype that runs out of codons before the tree is complete, or whose tree needs more than
``capacity`` internal nodes, is *invalid* (flagged, never an error).

Internal nodes are numbered in creation (pre-)order, so a child's index is larger than its
parent's. Children are coded as ``>= 0`` for an internal node and ``-(leaf + 1)`` for a leaf;
leaves are numbered in the order they are created (left to right).
"""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = ["TreeArrays", "map_genotypes", "max_internal_nodes", "CODONS_PER_NODE"]

#: Codons read per internal node (``action``/``dt``, ``if``, variable, comparison, constant and
#: one per leaf); ``6 n + 1`` codons for ``n`` internal nodes.
CODONS_PER_NODE = 6


class TreeArrays(NamedTuple):
    """Fixed-capacity arrays of a batch of trees ``[N, C]`` (``C`` = capacity).

    ``feature``, ``comparison`` (0: ``<``, 1: ``>``), ``threshold``, ``left`` (taken when the
    condition holds), ``right`` are ``long [N, C]``; ``num_nodes``, ``num_leaves``,
    ``codons_used`` are ``long [N]``; ``valid`` is ``bool [N]``. Unused slots hold 0 (nodes) and
    ``-1`` (children).
    """

    feature: torch.Tensor
    comparison: torch.Tensor
    threshold: torch.Tensor
    left: torch.Tensor
    right: torch.Tensor
    num_nodes: torch.Tensor
    num_leaves: torch.Tensor
    codons_used: torch.Tensor
    valid: torch.Tensor


def max_internal_nodes(genotype_length: int) -> int:
    """Largest number of internal nodes a genotype of this length can encode (``(L-1)//6``)."""
    return max(0, (int(genotype_length) - 1) // CODONS_PER_NODE)


def map_genotypes(
    genotypes: torch.Tensor,
    *,
    input_dim: int,
    num_constants: int = 20,
    capacity: int | None = None,
) -> TreeArrays:
    """Map integer genotypes to decision trees, all individuals at once.

    The leftmost-derivation state machine advances every genotype by one ``<action>`` per
    iteration (at most ``2 * capacity`` iterations); each iteration is a handful of tensor
    operations over the whole batch.

    Args:
        genotypes (Tensor): non-negative integer codons ``[*B, L]``.

    Keyword Args:
        input_dim (int): number of input variables ``D`` (2 or 3 for the grid).
        num_constants (int, optional): constants ``0..num_constants-1``. Defaults to ``20``.
        capacity (int, optional): maximum number of internal nodes; defaults to the most a
            genotype of length ``L`` can encode, :func:`max_internal_nodes`.

    Returns:
        :class:`TreeArrays` with batch shape ``[*B]`` (flattened internally).

    Examples:
        >>> # dt, if, x_1, gt, 7, then: leaf, else: leaf
        >>> arrays = map_genotypes(torch.tensor([[0, 0, 1, 1, 7, 0, 0]]), input_dim=2)
        >>> arrays.feature[0, 0].item(), arrays.comparison[0, 0].item(), arrays.threshold[0, 0].item()
        (1, 1, 7)
        >>> arrays.left[0, 0].item(), arrays.right[0, 0].item(), arrays.valid.item()
        (-1, -2, True)
    """
    if not isinstance(genotypes, torch.Tensor) or genotypes.ndim < 1:
        raise ValueError("genotypes must be an integer tensor of shape [*B, L].")
    if genotypes.is_floating_point():
        raise TypeError(f"genotypes must be integer codons, got dtype {genotypes.dtype}.")
    if input_dim < 1:
        raise ValueError(f"input_dim must be positive, got {input_dim}.")
    if num_constants < 1:
        raise ValueError(f"num_constants must be positive, got {num_constants}.")
    batch_shape = genotypes.shape[:-1]
    length = genotypes.shape[-1]
    if capacity is None:
        capacity = max(1, max_internal_nodes(length))
    if capacity < 1:
        raise ValueError(f"capacity must be positive, got {capacity}.")
    device = genotypes.device
    g = genotypes.reshape(-1, length).to(torch.long)
    if (g < 0).any():
        raise ValueError("genotypes must be non-negative codons.")
    n = g.shape[0]
    rows = torch.arange(n, device=device)
    # Pad so that reads past the end are harmless; an out-of-range read invalidates the row.
    g = torch.cat([g, torch.zeros(n, 5, dtype=torch.long, device=device)], dim=1)

    feature = torch.zeros(n, capacity, dtype=torch.long, device=device)
    comparison = torch.zeros_like(feature)
    threshold = torch.zeros_like(feature)
    # children[:, node, side]: side 0 = then (left), 1 = else (right); -1 placeholder.
    children = torch.full((n, capacity, 2), -1, dtype=torch.long, device=device)
    stack = torch.zeros(n, capacity + 2, dtype=torch.long, device=device)

    # Root: dt (codon 0), if (1), variable (2), comparison (3), constant (4).
    valid = torch.full((n,), length >= 5, dtype=torch.bool, device=device)
    feature[:, 0] = g[:, 2] % input_dim
    comparison[:, 0] = g[:, 3] % 2
    threshold[:, 0] = g[:, 4] % num_constants
    num_nodes = torch.ones(n, dtype=torch.long, device=device)
    num_leaves = torch.zeros(n, dtype=torch.long, device=device)
    ptr = torch.full((n,), 5, dtype=torch.long, device=device)
    # Pending action slots, coded node * 2 + side; the "then" slot is on top (leftmost first).
    stack[:, 0] = 1
    stack[:, 1] = 0
    depth = torch.full((n,), 2, dtype=torch.long, device=device)

    for _ in range(2 * capacity):
        active = valid & (depth > 0)
        if not bool(active.any()):
            break
        top = (depth - 1).clamp_min(0)
        slot = stack[rows, top]
        depth = torch.where(active, depth - 1, depth)
        out_of_codons = active & (ptr >= length)
        valid = valid & ~out_of_codons
        active = active & ~out_of_codons
        is_if = (g[rows, ptr] % 2) == 1
        grow = active & is_if
        # A new internal node needs its 4 further codons and a free slot.
        short = grow & (ptr + 4 >= length)
        full = grow & (num_nodes >= capacity)
        valid = valid & ~short & ~full
        active = active & ~short & ~full
        grow = grow & active
        leaf = active & ~is_if

        new_node = num_nodes.clamp_max(capacity - 1)
        child = torch.where(grow, new_node, -(num_leaves + 1))
        parent, side = slot // 2, slot % 2
        current = children[rows, parent, side]
        children[rows, parent, side] = torch.where(active, child, current)

        sel = torch.where(grow, new_node, torch.zeros_like(new_node))
        feature[rows, sel] = torch.where(grow, g[rows, ptr + 2] % input_dim, feature[rows, sel])
        comparison[rows, sel] = torch.where(grow, g[rows, ptr + 3] % 2, comparison[rows, sel])
        threshold[rows, sel] = torch.where(grow, g[rows, ptr + 4] % num_constants, threshold[rows, sel])
        # Push else then then for a new node.
        d0 = depth.clamp_max(capacity + 1)
        stack[rows, d0] = torch.where(grow, new_node * 2 + 1, stack[rows, d0])
        d1 = (depth + 1).clamp_max(capacity + 1)
        stack[rows, d1] = torch.where(grow, new_node * 2, stack[rows, d1])
        depth = depth + 2 * grow.long()

        num_nodes = num_nodes + grow.long()
        num_leaves = num_leaves + leaf.long()
        ptr = ptr + torch.where(grow, 5, torch.where(leaf, 1, 0))

    valid = valid & (depth == 0)
    shape = (*batch_shape, capacity)
    return TreeArrays(
        feature=feature.reshape(shape),
        comparison=comparison.reshape(shape),
        threshold=threshold.reshape(shape),
        left=children[..., 0].reshape(shape),
        right=children[..., 1].reshape(shape),
        num_nodes=num_nodes.reshape(batch_shape),
        num_leaves=num_leaves.reshape(batch_shape),
        codons_used=ptr.reshape(batch_shape),
        valid=valid.reshape(batch_shape),
    )
