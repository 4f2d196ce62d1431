import pytest
import torch

from torchrl_herdt.trees import (
    EvolutionConfig,
    evaluate_trees,
    evolve_trees,
    greedy_walk,
    optimal_returns,
    q_learning_update,
)
from torchrl_herdt.trees import leaf_q_kernel
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.grammar import map_genotypes
from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up

BACKENDS = [
    "torch",
    pytest.param("numba", marks=pytest.mark.skipif(not leaf_q_kernel.numba_available(), reason="needs numba")),
]


def test_config_defaults_and_validation():
    cfg = EvolutionConfig()
    assert (cfg.population_size, cfg.genotype_length, cfg.codon_max, cfg.tournament_size) == (50, 100, 40000, 2)
    assert (cfg.crossover_prob, cfg.mutation_prob, cfg.mutation_codon_prob) == (0.5, 0.5, 0.1)
    assert (cfg.episodes, cfg.epsilon, cfg.gamma, cfg.q_init) == (50, 0.05, 0.9, (-10.0, 10.0))
    assert cfg.resolved(2).generations == 40 and cfg.resolved(3).generations == 50
    assert cfg.resolved(2).episode_length == 100 and cfg.resolved(3).episode_length == 50
    for kwargs, field in [
        ({"population_size": 0}, "population_size"),
        ({"epsilon": 1.5}, "epsilon"),
        ({"reward": "x"}, "reward"),
        ({"early_stop": "y"}, "early_stop"),
        ({"q_init": (1, -1)}, "q_init"),
        ({"population_size": 7}, "population_size"),
        ({"generations": -1}, "generations"),
        ({"gamma": 2.0}, "gamma"),
        ({"backend": "jax"}, "backend"),
    ]:
        with pytest.raises(ValueError, match=field):
            EvolutionConfig(**kwargs)


def test_q_learning_update_hand_computed():
    q = torch.zeros(2, 3, 4)
    q[0, 0] = torch.tensor([1.0, 2.0, 3.0, 4.0])
    q[0, 2] = torch.tensor([0.0, 5.0, -1.0, 2.0])
    visits = torch.zeros(2, 3, 4)
    visits[0, 0, 3] = 1.0  # second visit -> alpha = 1/2
    before = q.clone()
    q_learning_update(
        q,
        visits,
        torch.tensor([0, 1]),
        torch.tensor([3, 0]),
        torch.tensor([-0.1, 1.0]),
        torch.tensor([2, 0]),
        torch.tensor([False, True]),
        gamma=0.9,
    )
    # 4 + 1/2 * (-0.1 + 0.9 * 5 - 4) = 4.2
    assert q[0, 0, 3].item() == pytest.approx(4.2)
    # terminal: 0 + 1 * (1 + 0 - 0) = 1
    assert q[1, 1, 0].item() == pytest.approx(1.0)
    assert visits[0, 0, 3] == 2 and visits[1, 1, 0] == 1
    changed = (q != before).nonzero().tolist()
    assert changed == [[0, 0, 3], [1, 1, 0]]


def _plain_q_learning(tree_genotype, start, target, q_init, cfg):
    """Per-step reference of evaluate_trees with epsilon = 0 (greedy, deterministic)."""
    arrays = map_genotypes(torch.tensor([tree_genotype]), input_dim=2)
    f, c, t, left, right = (
        getattr(arrays, n)[0].tolist() for n in ("feature", "comparison", "threshold", "left", "right")
    )

    def leaf(cell):
        code = 0
        while code >= 0:
            x = cell[f[code]]
            code = left[code] if (x < t[code] if c[code] == 0 else x > t[code]) else right[code]
        return -code - 1

    q = [row[:] for row in q_init]
    visits = [[0] * 4 for _ in q]
    moves = [(1, 0), (-1, 0), (0, 1), (0, -1)]
    total = 0.0
    for _ in range(cfg.episodes):
        pos = list(start)
        for _ in range(cfg.episode_length):
            lf = leaf(pos)
            a = max(range(4), key=lambda i: (q[lf][i], -i))
            pos = [min(max(pos[0] + moves[a][0], 0), 19), min(max(pos[1] + moves[a][1], 0), 19)]
            d = ((pos[0] - target[0]) ** 2 + (pos[1] - target[1]) ** 2) ** 0.5
            reached = d == 0
            r = 1.0 if reached else -1.0 / (10 * d)
            boot = 0.0 if reached else cfg.gamma * max(q[leaf(pos)])
            visits[lf][a] += 1
            q[lf][a] += (r + boot - q[lf][a]) / visits[lf][a]
            total += r
            if reached:
                break
    return total / cfg.episodes, q


@pytest.mark.parametrize("backend", BACKENDS)
def test_evaluation_matches_plain_reference_when_greedy(backend):
    # the reference computes Eq. 5's reward
    cfg = EvolutionConfig(
        epsilon=0.0, episodes=6, q_init=(-1.0, 1.0), reward="inverse_distance", backend=backend
    ).resolved(2)
    genotype = [0, 0, 0, 0, 9, 1, 0, 1, 1, 11, 0, 0, 0]
    arrays = map_genotypes(torch.tensor([genotype]), input_dim=2, capacity=16)
    start, target = [8, 10], [9, 16]
    gen = torch.Generator().manual_seed(3)
    fitness, q, raced = evaluate_trees(arrays, torch.tensor([start]), torch.tensor([target]), config=cfg, generator=gen)
    # Same initial Q as the batched evaluation drew.
    gen = torch.Generator().manual_seed(3)
    q0 = (torch.rand(4, 17, generator=gen) * 2 - 1).t().tolist()
    ref_fit, ref_q = _plain_q_learning(genotype, start, target, q0, cfg)
    assert fitness.item() == pytest.approx(ref_fit, abs=1e-5)
    assert torch.allclose(q[0], torch.tensor(ref_q), atol=1e-5)
    assert not raced.item()


@pytest.mark.parametrize("backend", BACKENDS)
def test_invalid_gets_worst_fitness(backend):
    cfg = EvolutionConfig(episodes=2, backend=backend).resolved(2)
    arrays = map_genotypes(torch.tensor([[0, 0, 0, 0, 9, 1, 0, 0] + [0] * 0]), input_dim=2, capacity=16)
    fit, _, _ = evaluate_trees(arrays, torch.tensor([[1, 1]]), torch.tensor([[2, 2]]), config=cfg)
    assert fit.item() == float("-inf")


def test_optimal_returns_hand_computed():
    # (0,0) -> (2,0): -1/10 then +1 ; (0,0)->(1,1): via a neighbour at distance 1.
    eq5 = {"reward": "inverse_distance"}
    out = optimal_returns(torch.tensor([[0, 0], [0, 0]]), torch.tensor([[2, 0], [1, 1]]), **eq5)
    assert torch.allclose(out, torch.tensor([0.9, 0.9]))
    # L-shaped path is optimal for Eq. 5: close the smaller offset first.
    out = optimal_returns(torch.tensor([[0, 0]]), torch.tensor([[1, 3]]), **eq5)
    assert out.item() == pytest.approx(1 - 0.1 * (1 / 3 + 1 / 2 + 1), abs=1e-5)
    # the default, -||s - g||: (0,0) -> (2,0) is -1 then +1
    out = optimal_returns(torch.tensor([[0, 0]]), torch.tensor([[2, 0]]))
    assert out.item() == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dim", [2, 3])
def test_evolution_solves_easy_pairs_and_is_reproducible(dim, backend):
    # Easy pairs: the target lies 1-3 cells away along one axis.
    gen = torch.Generator().manual_seed(0)
    starts = torch.randint(6, 12, (4, dim), generator=gen)
    targets = starts.clone()
    targets[0, 0] += 2
    targets[1, 1] -= 3
    targets[2, dim - 1] += 1
    targets[3, 0] -= 2
    cfg = EvolutionConfig(population_size=16, generations=8, episodes=10, backend=backend)
    result = evolve_trees(starts, targets, config=cfg, seed=1)
    assert result.trees.num_tracks == 4
    assert result.reached.all()
    manhattan = (targets - starts).abs().sum(-1)
    ok = result.reached
    assert torch.all(result.path_length[ok] >= manhattan[ok])
    assert torch.all(result.history[:, 1:] >= result.history[:, :-1])  # hall of fame is monotone
    # The trees walk as reported.
    _, reached, steps = greedy_walk(
        map_genotypes(result.genotypes, input_dim=dim), result.trees.leaf_action, starts, targets, config=result.config
    )
    assert torch.equal(reached, result.reached) and torch.equal(steps, result.path_length)
    again = evolve_trees(starts, targets, config=cfg, seed=1)
    assert torch.equal(again.history, result.history) and torch.equal(again.genotypes, result.genotypes)
    assert torch.equal(again.trees.leaf_action, result.trees.leaf_action)


@pytest.mark.parametrize("backend", BACKENDS)
def test_early_stop_whole_run(backend):
    cfg = EvolutionConfig(population_size=10, generations=30, episodes=5, backend=backend)
    result = evolve_trees(torch.tensor([[5, 5]]), torch.tensor([[6, 5]]), config=cfg, seed=0)
    assert result.stopped_at.item() >= 0 and result.generations_run == result.stopped_at.item()
    assert result.reached.item() and result.path_length.item() == 1


def test_warm_up_with_point_env():
    from torchrl_herdt.envs.point import PointGoalEnv

    env = PointGoalEnv(2, batch_size=(4,), seed=0)
    starts, targets = sample_start_target_pairs(env, 6)
    assert starts.shape == (6, 2) and targets.shape == (6, 2)
    grid = grid_for_pairs(starts, targets)
    assert (grid.to_cell(starts) >= 0).all()
    result = warm_up(
        starts, targets, grid, config=EvolutionConfig(population_size=6, generations=1, episodes=2), seed=0
    )
    assert result.trees.num_tracks == 6
    with pytest.raises(ValueError, match="dims"):
        warm_up(starts, targets, GoalGrid.authors_preset(3))
    with pytest.raises(KeyError, match="nope"):
        sample_start_target_pairs(env, 2, achieved_goal_key="nope")
