"""The warm-up's genetic operators, batched over independent populations [K, P, L]."""

import torch

from torchrl_herdt.trees import EvolutionConfig
from torchrl_herdt.trees.operators import breed, crossover, mutate, tournament


def _gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_tournament_picks_the_fittest_aspirant_of_each_populations_own_members():
    fitness = torch.tensor([[0.0, 1.0, 2.0, 3.0], [3.0, 2.0, 1.0, 0.0]])
    # a tournament as large as many draws of the population almost surely meets its best
    chosen = tournament(fitness, size=64, generator=_gen())
    assert chosen.shape == (2, 4)
    assert (chosen[0] == 3).all() and (chosen[1] == 0).all()  # each population's own best, not the other's
    # with one aspirant there is no selection: the picks spread over the population (200 uniform
    # draws from 200 members meet ~126 of them), the weakest included
    single = tournament(torch.arange(200.0)[None], size=1, generator=_gen())
    assert len(set(single[0].tolist())) > 100 and single.min() < 20


def test_crossover_swaps_the_tails_of_consecutive_pairs_and_keeps_every_codon():
    k, p, length = 3, 6, 12
    first = torch.zeros(k, p // 2, length, dtype=torch.long)
    second = torch.ones(k, p // 2, length, dtype=torch.long)
    parents = torch.empty(k, p, length, dtype=torch.long)
    parents[:, 0::2], parents[:, 1::2] = first, second
    children = crossover(parents, prob=1.0, generator=_gen())
    a, b = children[:, 0::2], children[:, 1::2]
    # one cut per pair: a child is its parent's head, then the partner's tail
    assert ((a + b) == 1).all()  # every position keeps one codon of each parent
    switches = (a[..., 1:] != a[..., :-1]).sum(-1)
    assert (switches == 1).all() and (a[..., 0] == 0).all() and (a[..., -1] == 1).all()
    assert torch.equal(crossover(parents, prob=0.0, generator=_gen()), parents)


def test_mutation_draws_fresh_codons_only_in_mutated_individuals_and_within_range():
    genotypes = torch.full((2, 50, 20), -1, dtype=torch.long)
    mutated = mutate(genotypes, prob=0.5, codon_prob=1.0, codon_max=7, generator=_gen())
    changed = (mutated != -1).all(-1)
    untouched = (mutated == -1).all(-1)
    assert (changed | untouched).all()  # an individual mutates whole (codon_prob=1) or not at all
    assert 0.3 < changed.float().mean() < 0.7
    assert mutated[changed].min() >= 0 and mutated[changed].max() <= 7
    assert torch.equal(mutate(genotypes, prob=0.0, codon_prob=1.0, codon_max=7, generator=_gen()), genotypes)


def test_breed_is_seeded_and_keeps_each_population_apart():
    config = EvolutionConfig(population_size=8)
    population = torch.stack([torch.zeros(8, 10, dtype=torch.long), torch.full((8, 10), 5, dtype=torch.long)])
    fitness = torch.rand(2, 8, generator=_gen(1))
    no_mutation = EvolutionConfig(population_size=8, mutation_prob=0.0)
    offspring = breed(population, fitness, config=no_mutation, generator=_gen())
    # without mutation a population's offspring hold only its own codons
    assert (offspring[0] == 0).all() and (offspring[1] == 5).all()
    again = breed(population, fitness, config=config, generator=_gen(3))
    assert torch.equal(again, breed(population, fitness, config=config, generator=_gen(3)))
