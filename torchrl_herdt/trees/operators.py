"""The genetic operators of the warm-up's grammatical evolution (paper Table 1; DESIGN 4.4), batched
over ``K`` independent populations of ``P`` genotypes ``[K, P, L]``."""

from __future__ import annotations

import torch

from torchrl_herdt.trees.evolution_config import EvolutionConfig

__all__ = ["breed", "crossover", "mutate", "tournament"]


def tournament(fitness: torch.Tensor, size: int, generator) -> torch.Tensor:
    k, p = fitness.shape
    aspirants = torch.randint(p, (k, p, size), generator=generator, device=fitness.device)
    fit = torch.gather(fitness[:, None, :].expand(k, p, p), 2, aspirants)
    best = fit.argmax(-1, keepdim=True)
    return torch.gather(aspirants, 2, best).squeeze(-1)  # [K, P]


def crossover(genotypes: torch.Tensor, prob: float, generator) -> torch.Tensor:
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


def mutate(genotypes: torch.Tensor, prob: float, codon_prob: float, codon_max: int, generator) -> torch.Tensor:
    k, p, length = genotypes.shape
    device = genotypes.device
    individual = torch.rand(k, p, 1, generator=generator, device=device) < prob
    codon = torch.rand(k, p, length, generator=generator, device=device) < codon_prob
    fresh = torch.randint(0, codon_max + 1, (k, p, length), generator=generator, device=device)
    return torch.where(individual & codon, fresh, genotypes)


def breed(population: torch.Tensor, fitness: torch.Tensor, *, config: EvolutionConfig, generator) -> torch.Tensor:
    """Offspring ``[K, P, L]`` of populations ``[K, P, L]`` with fitness ``[K, P]``: tournament
    selection, one-point crossover of consecutive offspring, uniform integer mutation.

    Examples:
        >>> gen = torch.Generator().manual_seed(0)
        >>> population = torch.randint(0, 100, (2, 4, 10), generator=gen)
        >>> breed(population, torch.rand(2, 4, generator=gen), config=EvolutionConfig(), generator=gen).shape
        torch.Size([2, 4, 10])
    """
    chosen = tournament(fitness, config.tournament_size, generator)
    offspring = torch.gather(population, 1, chosen[..., None].expand(-1, -1, population.shape[-1]))
    offspring = crossover(offspring, config.crossover_prob, generator)
    return mutate(offspring, config.mutation_prob, config.mutation_codon_prob, config.codon_max, generator)
