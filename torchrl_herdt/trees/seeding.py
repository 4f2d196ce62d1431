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
"""

from __future__ import annotations

import torch

from torchrl_herdt.trees.grammar import CODONS_PER_NODE

__all__ = ["bracket_genotypes", "bracket_length"]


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
