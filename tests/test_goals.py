"""The sparse goal reward (paper Eq. 1), success and the leading indicators."""

import numpy as np
import pytest
import torch

from torchrl_herdt.goals import SparseGoalReward, episode_progress, goal_distance


def test_reward_matches_gymnasium_robotics_compute_reward():
    # the Fetch envs' own rule: -(||ag - g|| > 0.05) as float, the threshold inclusive on success
    gen = torch.Generator().manual_seed(0)
    ag = torch.rand(1000, 3, generator=gen) * 0.2
    g = torch.rand(1000, 3, generator=gen) * 0.2
    d = np.linalg.norm(ag.numpy() - g.numpy(), axis=-1)
    expected = -(d > 0.05).astype(np.float32)
    np.testing.assert_array_equal(SparseGoalReward(0.05)(ag, g).numpy(), expected)
    assert 0 < (expected == 0).sum() < 1000  # both outcomes occur


def test_boundary_and_batch_shapes():
    reward = SparseGoalReward(0.5)
    ag = torch.zeros(2, 4, 2)
    g = torch.zeros(2, 4, 2)
    g[..., 0] = 0.5  # exactly on the threshold: success
    assert reward(ag, g).shape == (2, 4) and bool((reward(ag, g) == 0).all())
    assert reward(torch.zeros(3, 2, dtype=torch.long), torch.ones(3, 2, dtype=torch.long)).dtype == torch.float32
    assert reward(ag.double(), g.double()).dtype == torch.float64
    # broadcasting one goal over a batch
    assert goal_distance(torch.zeros(5, 3), torch.ones(3)).shape == (5,)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="last"):
        goal_distance(torch.zeros(4, 3), torch.zeros(4, 2))
    with pytest.raises(ValueError, match="positive"):
        SparseGoalReward(0.0)


def test_episode_progress_splits_movement_and_progress():
    start = torch.zeros(3, 2)
    goal = torch.tensor([[1.0, 0.0]]).expand(3, 2)
    end = torch.tensor([[0.3, 0.4], [-0.2, 0.0], [0.0, 0.0]])
    moved, towards = episode_progress(start, end, goal)
    torch.testing.assert_close(moved, torch.tensor([0.5, 0.2, 0.0]))
    torch.testing.assert_close(towards, torch.tensor([0.3, -0.2, 0.0]))  # away from the goal counts negative
    # a goal at the start gives no direction: progress 0, no NaN
    _, towards = episode_progress(start[:1], end[:1], start[:1])
    assert torch.isfinite(towards).all()
