"""Bracket genotypes: the tree they map to, and what seeding them does to the warm-up."""

import pytest
import torch

from torchrl_herdt.trees import EvolutionConfig, evolve_trees, map_genotypes, route_to_leaf
from torchrl_herdt.trees.seeding import bracket_genotypes, bracket_length


@pytest.mark.parametrize("dim", [2, 3])
def test_bracket_maps_to_the_chain_around_the_target(dim):
    gen = torch.Generator().manual_seed(0)
    targets = torch.randint(0, 20, (64, dim), generator=gen)
    genotypes = bracket_genotypes(targets, genotype_length=100, codon_max=40000, num_constants=20, generator=gen)
    assert genotypes.shape == (64, 100) and int(genotypes.min()) >= 0 and int(genotypes.max()) <= 40000
    assert len({tuple(g[: bracket_length(dim)].tolist()) for g in genotypes}) == 64  # codons differ
    arrays = map_genotypes(genotypes, input_dim=dim)
    n = 2 * dim - 1
    assert arrays.valid.all() and (arrays.num_nodes == n).all() and (arrays.codons_used == bracket_length(dim)).all()
    # every cell lands in the leaf of its first axis off the target (below: 2 d, above: 2 d + 1),
    # the target itself in the last leaf
    axes = torch.meshgrid(*[torch.arange(20)] * dim, indexing="ij")
    cells = torch.stack([a.reshape(-1) for a in axes], -1)  # [G, D]
    for row in range(0, 64, 21):
        t = targets[row]
        leaf = route_to_leaf(
            cells,
            *(
                getattr(arrays, k)[row].expand(len(cells), -1)
                for k in ("feature", "comparison", "threshold", "left", "right")
            ),
            arrays.num_nodes[row].expand(len(cells)),
        )
        off = cells != t
        first = torch.where(off.any(-1), off.float().argmax(-1), dim - 1)
        above = cells[torch.arange(len(cells)), first] > t[first]
        expected = (2 * first + above.long()).clamp_max(2 * dim - 1)
        expected[~off.any(-1)] = 2 * dim - 1
        assert torch.equal(leaf, expected)


def test_bracket_rejects_what_it_cannot_encode():
    with pytest.raises(ValueError, match="genotype_length"):
        bracket_genotypes(torch.zeros(1, 3, dtype=torch.long), genotype_length=20, codon_max=100, num_constants=20)
    with pytest.raises(ValueError, match="constants"):
        bracket_genotypes(torch.full((1, 2), 25), genotype_length=40, codon_max=100, num_constants=20)
    with pytest.raises(ValueError, match="cells"):
        bracket_genotypes(torch.rand(1, 2), genotype_length=40, codon_max=100, num_constants=20)


def test_seeded_warm_up_reaches_far_3d_targets_the_random_one_misses():
    # far pairs across the cube: the authors' random initial population rarely holds the
    # thresholds a 3-D tree needs to stop at its target
    starts = torch.tensor([[3, 4, 2], [14, 4, 5], [4, 15, 14], [13, 12, 4]])
    targets = torch.tensor([[12, 11, 10], [5, 12, 13], [12, 6, 6], [5, 5, 12]])
    manhattan = (starts - targets).abs().sum(-1)
    base = dict(population_size=50, generations=10)
    random_init = evolve_trees(starts, targets, config=EvolutionConfig.authors(**base), seed=0)
    seeded = evolve_trees(starts, targets, config=EvolutionConfig(**base), seed=0)  # the default: half seeded
    assert seeded.reached.all() and torch.equal(seeded.path_length, manhattan)
    assert int(random_init.reached.sum()) < int(seeded.reached.sum())
    # with the default stop at a shortest walk, the seeded pairs need few generations
    assert int(seeded.stopped_at.max()) <= 3


def test_bracket_share_needs_a_threshold_per_cell():
    with pytest.raises(ValueError, match="num_constants"):
        evolve_trees(
            torch.zeros(1, 2, dtype=torch.long),
            torch.ones(1, 2, dtype=torch.long),
            config=EvolutionConfig(bracket_share=0.5, cells=30, num_constants=20),
        )


def test_grids_larger_than_twenty_cells_get_a_constant_per_cell():
    # the default num_constants follows the grid, so bracket seeding works on a 30-cell grid
    # and the seeded tree can stop at a target beyond the paper's constants 0..19
    cfg = EvolutionConfig(cells=30, population_size=10, generations=5)
    assert cfg.num_constants == 30
    result = evolve_trees(torch.tensor([[2, 3]]), torch.tensor([[27, 24]]), config=cfg, seed=0)
    assert result.reached.tolist() == [True]
