"""The numba backend of the warm-up evaluation against the torch backend and hand-computed cases."""

import dataclasses
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from torchrl_herdt.trees import leaf_q_kernel
from torchrl_herdt.trees import EvolutionConfig, evaluate_trees, evolve_trees, greedy_walk, optimal_returns
from torchrl_herdt.trees.grammar import map_genotypes

numba = pytest.importorskip("numba")


def _random_case(n, dim, seed, spread=4):
    gen = torch.Generator().manual_seed(seed)
    genotypes = torch.randint(0, 40001, (n, 100), generator=gen)
    arrays = map_genotypes(genotypes, input_dim=dim, capacity=16)
    starts = torch.randint(0, 20, (n, dim), generator=gen)
    targets = (starts + torch.randint(-spread, spread + 1, (n, dim), generator=gen)).clamp(0, 19)
    return arrays, starts, targets


def _evaluate(arrays, starts, targets, cfg, seed, **kwargs):
    return evaluate_trees(arrays, starts, targets, config=cfg, generator=torch.Generator().manual_seed(seed), **kwargs)


@pytest.mark.parametrize("dim, reward", [(2, "inverse_distance"), (3, "negative_distance"), (3, "inverse_distance")])
def test_backends_agree_exactly_when_greedy(dim, reward):
    arrays, starts, targets = _random_case(300, dim, seed=dim)
    assert 0 < arrays.valid.sum() < 300  # invalid trees are part of the case
    out = {}
    for backend in ("torch", "numba"):
        cfg = EvolutionConfig(epsilon=0.0, episodes=12, reward=reward, backend=backend).resolved(dim)
        out[backend] = _evaluate(arrays, starts, targets, cfg, seed=7)
    (f_t, q_t, r_t), (f_n, q_n, r_n) = out["torch"], out["numba"]
    # Same Q init from the generator, same float32 arithmetic, same tie-breaking: bit-identical.
    assert torch.equal(f_t, f_n) and torch.equal(q_t, q_n)
    assert not r_t.any() and not r_n.any()
    assert torch.isinf(f_n[~arrays.valid]).all() and torch.isfinite(f_n[arrays.valid]).all()


def test_backends_agree_exactly_with_racing_when_greedy():
    dim = 2
    arrays, starts, targets = _random_case(150, dim, seed=11)
    cfg = EvolutionConfig(epsilon=0.0, episodes=5, reward="negative_distance").resolved(dim)
    best = optimal_returns(starts, targets, reward=cfg.reward)
    full, _, _ = _evaluate(arrays, starts, targets, dataclasses.replace(cfg, backend="numba"), seed=3)
    # Thresholds around the achieved fitness: some agents are raced, some are not.
    race = torch.where(torch.isfinite(full), full + torch.linspace(-2.0, 2.0, 150), 0.0)
    out = {
        b: _evaluate(
            arrays, starts, targets, dataclasses.replace(cfg, backend=b), seed=3, race_against=race, best_return=best
        )
        for b in ("torch", "numba")
    }
    assert out["numba"][2].any() and not out["numba"][2].all()
    for a, b in zip(out["torch"], out["numba"]):
        assert torch.equal(a, b)


def test_racing_keeps_exactly_the_better_offspring():
    # Exploring (epsilon > 0): the numba stream depends only on (seed, agent, step), so a raced
    # evaluation follows the full one step for step until it stops.
    dim = 3
    arrays, starts, targets = _random_case(400, dim, seed=5, spread=2)
    cfg = EvolutionConfig(episodes=20, reward="negative_distance", backend="numba").resolved(dim)
    best = None  # the default bound of 1 per episode; the optimal returns are tested in 2-D
    full, q_full, _ = _evaluate(arrays, starts, targets, cfg, seed=9)
    race = torch.where(
        torch.isfinite(full), full[torch.randperm(400, generator=torch.Generator().manual_seed(0))], -1.0
    )
    race = torch.where(torch.isfinite(race), race, -1.0)
    fit, q, raced = _evaluate(arrays, starts, targets, cfg, seed=9, race_against=race, best_return=best)
    assert 20 < raced.sum() < 380
    assert torch.equal(fit > race, full > race)  # the same offspring replace their parents
    assert torch.equal(fit[~raced], full[~raced]) and torch.equal(q[~raced], q_full[~raced])
    assert (fit[raced] <= race[raced]).all() and (full[raced] <= race[raced]).all()
    assert (fit[raced] >= full[raced] - 1e-5).all()  # the reported value is an upper bound


def test_racing_does_not_change_the_evolution():
    gen = torch.Generator().manual_seed(2)
    starts = torch.randint(4, 16, (6, 2), generator=gen)
    targets = (starts + torch.randint(-4, 5, (6, 2), generator=gen)).clamp(0, 19)
    base = EvolutionConfig(population_size=12, generations=6, episodes=8, early_stop="fitness", backend="numba")
    on = evolve_trees(starts, targets, config=base, seed=4)
    off = evolve_trees(starts, targets, config=dataclasses.replace(base, racing=False), seed=4)
    assert torch.equal(on.history, off.history) and torch.equal(on.stopped_at, off.stopped_at)
    solved = on.stopped_at >= 0
    assert torch.equal(on.genotypes[solved], off.genotypes[solved])


@pytest.mark.parametrize("dim", [2, 3])
def test_exploring_backends_agree_in_distribution(dim):
    # Different random streams, same process: the mean fitness over many agents must agree.
    n = 1000
    arrays, starts, targets = _random_case(n, dim, seed=20 + dim, spread=2)
    cfg = EvolutionConfig(epsilon=0.3, episodes=4, reward="negative_distance").resolved(dim)
    fits = {}
    for backend in ("torch", "numba"):
        f, _, _ = _evaluate(arrays, starts, targets, dataclasses.replace(cfg, backend=backend), seed=1)
        fits[backend] = f[arrays.valid]
    # Paired by tree (same Q init): the per-tree difference has mean 0.
    diff = fits["numba"] - fits["torch"]
    assert diff.abs().max() > 0  # the streams do differ
    se = diff.std() / diff.numel() ** 0.5
    assert diff.mean().abs() < 4 * se + 1e-6


def test_exploration_is_uniform_and_at_rate_epsilon():
    # Single-leaf trees, one step from (10, 10) towards a far target, Q init 0: the greedy
    # action is 0 (ties go to the lowest action), and the one updated Q entry (r < 0) shows
    # which action was taken.
    n = 4000
    arrays = map_genotypes(torch.zeros(n, 7, dtype=torch.long), input_dim=2)
    arrays = arrays._replace(num_nodes=torch.zeros(n, dtype=torch.long))
    starts, targets = torch.full((n, 2), 10), torch.full((n, 2), 19)
    for eps in (0.0, 0.25, 1.0):
        cfg = EvolutionConfig(
            epsilon=eps, episodes=1, episode_length=1, q_init=(0.0, 0.0), reward="negative_distance", backend="numba"
        ).resolved(2)
        _, q, _ = _evaluate(arrays, starts, targets, cfg, seed=0)
        moved = q[:, 0] != 0
        assert (moved.sum(-1) == 1).all()
        counts = torch.bincount(moved.float().argmax(-1), minlength=4).float()
        expected = (1 - eps) + eps / 4
        assert abs(counts[0] / n - expected) <= 4 * (expected * (1 - expected) / n) ** 0.5
        if eps == 1.0:
            assert (counts - n / 4).abs().max() < 4 * (n * 0.25 * 0.75) ** 0.5


def test_numba_deterministic_across_threads_and_runs():
    arrays, starts, targets = _random_case(500, 3, seed=1)
    cfg = EvolutionConfig(episodes=10, backend="numba").resolved(3)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _evaluate(arrays, starts, targets, cfg, seed=5)
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = _evaluate(arrays, starts, targets, cfg, seed=5)
    finally:
        numba.set_num_threads(before)
    again = _evaluate(arrays, starts, targets, cfg, seed=5)
    other = _evaluate(arrays, starts, targets, cfg, seed=6)
    for a, b, c in zip(one, many, again):
        assert torch.equal(a, b) and torch.equal(a, c)
    assert not torch.equal(one[1], other[1])


@pytest.mark.parametrize("dim", [2, 3])
def test_greedy_walk_backends_agree(dim):
    arrays, starts, targets = _random_case(400, dim, seed=30 + dim, spread=3)
    leaf_action = torch.randint(0, 2 * dim, (400, 17), generator=torch.Generator().manual_seed(1))
    cfg = EvolutionConfig(reward="inverse_distance").resolved(dim)
    ret_t, reached_t, steps_t = greedy_walk(
        arrays, leaf_action, starts, targets, config=dataclasses.replace(cfg, backend="torch")
    )
    ret_n, reached_n, steps_n = greedy_walk(
        arrays, leaf_action, starts, targets, config=dataclasses.replace(cfg, backend="numba")
    )
    assert reached_t.any() and torch.equal(reached_t, reached_n) and torch.equal(steps_t, steps_n)
    assert torch.equal(torch.isinf(ret_t), torch.isinf(ret_n))
    finite = torch.isfinite(ret_t)
    assert torch.allclose(ret_t[finite], ret_n[finite], atol=1e-5)


def test_kernel_hand_computed_two_steps():
    # 3 cells on a line, start 0, target 2, one leaf, Q init [0, 0]: greedy ties take +x.
    nodes = np.zeros((1, 1, 5), np.int64)
    coords = np.array([[0], [1], [2]])
    move = np.array([1, 0, 2, 0, 2, 1])
    reward = np.array([-0.5, -0.1, 1.0], np.float32)
    q = np.zeros((1, 2), np.float32)
    total, raced = leaf_q_kernel.leaf_q_learning(
        nodes,
        np.array([0]),
        coords,
        move,
        reward,
        np.array([0]),
        np.array([0]),
        np.array([2]),
        q,
        horizon=10,
        epsilon=0.0,
        gamma=0.5,
        seed=0,
    )
    # Episode 1: Q(+x) = -0.1 + 0.5 * 0 = -0.1 (first visit, alpha 1); then max is Q(-x) = 0,
    # so the agent steps back: Q(-x) = -0.5 + 0.5 * 0 = -0.5; then +x: alpha 1/2,
    # Q(+x) = -0.1 + (-0.1 + 0.5 * -0.1 - -0.1) / 2 = -0.125; +x again: reaches, alpha 1/3,
    # Q(+x) = -0.125 + (1 - -0.125) / 3 = 0.25. Return -0.1 - 0.5 - 0.1 + 1 = 0.3.
    # Episode 2: +x (Q 0.25 > -0.5): alpha 1/4, Q = 0.25 + (-0.1 + 0.5 * 0.25 - 0.25) / 4
    # = 0.19375; +x reaches: alpha 1/5, Q = 0.19375 + (1 - 0.19375) / 5 = 0.355. Return 0.9.
    assert total[0] == pytest.approx(1.2, abs=1e-6) and not raced[0]
    assert q[0].tolist() == pytest.approx([0.355, -0.5], abs=1e-6)


def test_kernel_rejects_bad_arrays():
    nodes = np.zeros((1, 1, 5), np.int64)
    ok = dict(
        num_nodes=np.array([0]),
        coords=np.array([[0], [1]]),
        move=np.array([1, 0, 1, 0]),
        reward=np.array([-0.1, 1.0], np.float32),
        target_offset=np.array([0]),
        start_cell=np.array([0]),
        episodes_left=np.array([1]),
        q=np.zeros((1, 2), np.float32),
    )
    with pytest.raises(TypeError, match="reward"):
        leaf_q_kernel.leaf_q_learning(
            nodes, **{**ok, "reward": ok["reward"].astype(np.float64)}, horizon=3, epsilon=0.0, gamma=0.9, seed=0
        )
    with pytest.raises(ValueError, match="move"):
        leaf_q_kernel.leaf_q_learning(
            nodes, **{**ok, "move": np.array([1, 0])}, horizon=3, epsilon=0.0, gamma=0.9, seed=0
        )


def test_backend_resolution(monkeypatch):
    arrays, starts, targets = _random_case(20, 2, seed=0)
    cfg = EvolutionConfig(episodes=2, epsilon=0.0).resolved(2)
    auto = _evaluate(arrays, starts, targets, cfg, seed=0)
    numba_out = _evaluate(arrays, starts, targets, dataclasses.replace(cfg, backend="numba"), seed=0)
    assert all(torch.equal(a, b) for a, b in zip(auto, numba_out))
    monkeypatch.setitem(leaf_q_kernel._STATE, "available", False)
    torch_out = _evaluate(arrays, starts, targets, cfg, seed=0)  # auto falls back to torch
    assert all(torch.equal(a, b) for a, b in zip(auto, torch_out))
    with pytest.raises(ImportError, match="numba"):
        _evaluate(arrays, starts, targets, dataclasses.replace(cfg, backend="numba"), seed=0)
    monkeypatch.undo()
    with pytest.raises(ValueError, match="CPU"):
        greedy_walk(
            arrays,
            torch.zeros(20, 17, dtype=torch.long),
            starts.to("meta"),
            targets.to("meta"),
            config=dataclasses.replace(cfg, backend="numba"),
        )


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_package_works_without_numba():
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import torch\n"
        "from torchrl_herdt.trees import EvolutionConfig, evolve_trees\n"
        "from torchrl_herdt.trees import leaf_q_kernel\n"
        "assert not leaf_q_kernel.numba_available()\n"
        "r = evolve_trees(torch.tensor([[5, 5]]), torch.tensor([[6, 5]]),"
        " config=EvolutionConfig(population_size=4, generations=2, episodes=3), seed=0)\n"
        "print(r.trees.num_tracks)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "1"


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("reward", ["negative_distance", "inverse_distance"])
def test_kernel_walks_as_the_grid_world_steps(dim, reward):
    # The numba kernel moves and rewards through tables; stepping the one grid step
    # (grid_world_step) with the trees routed by route_to_leaf must give the same walks.
    from torchrl_herdt.trees import grid_world_step, route_to_leaf

    n = 300
    arrays, starts, targets = _random_case(n, dim, seed=50 + dim, spread=3)
    leaf_action = torch.randint(0, 2 * dim, (n, 17), generator=torch.Generator().manual_seed(2))
    cfg = dataclasses.replace(EvolutionConfig(reward=reward).resolved(dim), backend="numba")
    ret_kernel, reached_kernel, steps_kernel = greedy_walk(arrays, leaf_action, starts, targets, config=cfg)

    position, total = starts.clone(), torch.zeros(n)
    running = arrays.valid.clone()
    steps = torch.full((n,), -1, dtype=torch.long)
    for step in range(cfg.episode_length):
        leaf = route_to_leaf(
            position, arrays.feature, arrays.comparison, arrays.threshold, arrays.left, arrays.right, arrays.num_nodes
        )
        action = leaf_action.gather(1, leaf[:, None]).squeeze(1)
        position, r, reached = grid_world_step(position, action, targets, cells=cfg.cells, reward=reward)
        total = total + torch.where(running, r, 0.0)
        steps = torch.where(running & reached, step + 1, steps)
        running = running & ~reached
    assert reached_kernel.any() and (~reached_kernel & arrays.valid).any()
    assert torch.equal(steps_kernel, torch.where(arrays.valid, steps, -1))
    assert torch.equal(reached_kernel, steps >= 0)
    valid = arrays.valid
    assert torch.allclose(ret_kernel[valid], total[valid], atol=1e-4)
