"""Settings of the warm-up's grammatical evolution and leaf Q-learning (paper Table 1; DESIGN 4.4-4.5)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from torchrl_herdt.trees.grammar import max_internal_nodes
from torchrl_herdt.trees.grid_world import DEFAULT_GRID_REWARD, GRID_REWARDS, default_episode_length

__all__ = ["EARLY_STOP_MODES", "EVALUATION_BACKENDS", "EvolutionConfig"]

#: When a track's evolution stops before its last generation (``EvolutionConfig.early_stop``).
EARLY_STOP_MODES = ("greedy", "shortest", "fitness", "none")
#: ``"auto"``: numba when it is importable and the tensors are on the CPU, else torch.
EVALUATION_BACKENDS = ("auto", "numba", "torch")


@dataclass(frozen=True)
class EvolutionConfig:
    """Settings of the warm-up evolution (DESIGN 4.4-4.5).

    The defaults are the authors' budget and operators with two measured changes (50 random
    start/target pairs per grid, benchmarks/studies/warm-up.md): half of each
    initial population is seeded with a bracket tree around the pair's target, and a pair
    stops once a tree walks a shortest path to its target; in 3-D that takes the share of
    trees reaching their targets from 0.40 to 1.00 at a seventh of the time.
    :meth:`authors` gives the paper's all-random initial population (and the earlier stop
    at the maximum return).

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
        num_constants (int | None): grammar constants ``0..num_constants-1``; ``None`` (the
            default): one per cell, ``cells`` (the paper's 20 for its 20-cell grid), so a
            condition can name every cell of any grid.
        capacity (int | None): maximum internal nodes; ``None``: the most a genotype can encode.
        early_stop (str): ``"greedy"``: a pair stops once an evaluated tree whose
            leaves are set to ``argmax Q`` walks deterministically to the target with the
            maximum possible return; ``"fitness"``: once the best (epsilon-greedy, learning)
            fitness reaches that maximum; ``"shortest"``: once such a walk reaches the target
            in the Manhattan number of steps (a shortest path, whatever the reward ranks
            among shortest paths; -distance prefers staircases to axis-by-axis walks, so a
            bracket tree's walk is shortest but rarely of maximum return; the default);
            ``"none"``.
        racing (bool): stop evaluating an offspring as soon as it can no longer beat the
            member it would replace (see :func:`evaluate_trees`). Default True.
        bracket_share (float): share of each pair's initial population seeded with a bracket
            genotype around the pair's target (:mod:`~torchrl_herdt.trees.seeding`; beyond the
            paper, whose initial population is all random: 0). Default 0.5.
        backend (str): fitness evaluation backend, one of :data:`EVALUATION_BACKENDS`:
            ``"numba"`` (compiled, CPU, an independent loop per agent), ``"torch"`` (tensor
            steps over all agents, any device) or ``"auto"`` (default: numba when importable
            and the tensors are on the CPU). The backends compute the same thing but draw
            their exploration from different random streams.

    Examples:
        >>> cfg = EvolutionConfig(population_size=10, generations=5, reward="negative_distance")
        >>> cfg.population_size, cfg.tournament_size, cfg.num_constants
        (10, 2, 20)
        >>> EvolutionConfig(cells=30).num_constants  # a constant for every cell
        30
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
    num_constants: int | None = None
    capacity: int | None = None
    early_stop: str = "shortest"
    racing: bool = True
    bracket_share: float = 0.5
    backend: str = "auto"

    def __post_init__(self) -> None:
        def positive_int(name, allow_none=False, minimum=1):
            value = getattr(self, name)
            if value is None and allow_none:
                return
            if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
                raise ValueError(f"{name} must be an int >= {minimum}, got {value!r}.")

        if self.num_constants is None:
            object.__setattr__(self, "num_constants", self.cells)  # frozen: resolved once, here
        for name in (
            "population_size",
            "genotype_length",
            "codon_max",
            "tournament_size",
            "episodes",
            "cells",
            "num_constants",
        ):
            positive_int(name)
        positive_int("generations", allow_none=True, minimum=0)
        positive_int("episode_length", allow_none=True)
        positive_int("capacity", allow_none=True)
        if self.population_size % 2:
            raise ValueError(f"population_size must be even (crossover pairs), got {self.population_size}.")
        if self.genotype_length < 7:
            raise ValueError(f"genotype_length must be >= 7 (one node and two leaves), got {self.genotype_length}.")
        for name in ("crossover_prob", "mutation_prob", "mutation_codon_prob", "epsilon", "bracket_share"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not 0.0 <= float(value) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}.")
        if not isinstance(self.gamma, (int, float)) or not 0.0 <= float(self.gamma) <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma!r}.")
        if (
            not isinstance(self.q_init, (tuple, list))
            or len(self.q_init) != 2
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

    @classmethod
    def authors(cls, **overrides) -> "EvolutionConfig":
        """The paper's evolution: an all-random initial population, a pair stopping once a
        tree's walk attains the maximum return; ``overrides`` as the constructor's.

        Examples:
            >>> EvolutionConfig.authors().bracket_share, EvolutionConfig.authors(generations=5).early_stop
            (0.0, 'greedy')
        """
        return cls(**{"bracket_share": 0.0, "early_stop": "greedy", **overrides})

    def resolved(self, dim: int) -> "EvolutionConfig":
        """A copy with the dimension-dependent defaults filled in for a ``dim``-D grid."""
        return dataclasses.replace(
            self,
            generations=(40 if dim == 2 else 50) if self.generations is None else self.generations,
            episode_length=default_episode_length(dim) if self.episode_length is None else self.episode_length,
            capacity=max(1, max_internal_nodes(self.genotype_length)) if self.capacity is None else self.capacity,
        )
