"""EpisodeEnergyTransform: the HGG trajectory energy, batched, and energy-prioritised HER buffers."""

from __future__ import annotations

import math

import pytest
import torch
from tensordict import TensorDict

from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.transforms.her import HERRelabelTransform


def reference_energy(ag_seq, clip=0.5, dt=0.04, g=9.81, m=1.0, height=2):
    """One episode's energy from its achieved goals ag_0..ag_T, step by step in Python."""
    total, previous = 0.0, 0.0
    for t in range(1, len(ag_seq)):
        v2 = sum((a - b) ** 2 for a, b in zip(ag_seq[t], ag_seq[t - 1])) / dt**2
        e = 0.5 * m * v2 + (g * m * (ag_seq[t][height] - ag_seq[0][height]) if height is not None else 0.0)
        total += min(max(e - previous, 0.0), clip)
        previous = e
    return total


def episodes(lengths, dim=3, seed=0, scale=0.01):
    """Rows of episodes with random-walk achieved goals, one trajectory id per episode."""
    gen = torch.Generator().manual_seed(seed)
    ag, ag_next, done, traj, seqs = [], [], [], [], []
    for i, n in enumerate(lengths):
        seq = torch.cumsum(torch.randn(n + 1, dim, generator=gen) * scale, 0) + 0.4
        seqs.append(seq.tolist())
        ag.append(seq[:-1])
        ag_next.append(seq[1:])
        done.append(torch.arange(n) == n - 1)
        traj.append(torch.full((n,), i))
    td = TensorDict(
        {
            "achieved_goal": torch.cat(ag),
            ("next", "achieved_goal"): torch.cat(ag_next),
            ("next", "done"): torch.cat(done).unsqueeze(-1),
            ("collector", "traj_ids"): torch.cat(traj),
        },
        batch_size=[sum(lengths)],
    )
    return td, seqs


@pytest.mark.parametrize("height", [2, None])
def test_batched_energy_matches_the_reference(height):
    lengths = [5, 1, 8, 3]
    td, seqs = episodes(lengths, scale=0.03)
    out = EpisodeEnergyTransform(height_dim=height).inv(td)["episode_energy"]
    expected = torch.cat([torch.full((n,), reference_energy(s, height=height)) for n, s in zip(lengths, seqs)])
    torch.testing.assert_close(out, expected.float(), rtol=1e-5, atol=1e-7)
    assert out.max() > 0


def test_interleaved_envs_are_scored_per_episode():
    lengths = [4, 4, 4]
    td, seqs = episodes(lengths, scale=0.03)
    order = torch.arange(12).reshape(3, 4).T.reshape(-1)  # rows of the three episodes interleaved
    out = EpisodeEnergyTransform().inv(td[order].clone())["episode_energy"]
    expected = torch.tensor([reference_energy(s) for s in seqs]).repeat(4).float()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-7)


def test_each_step_gain_is_capped_and_a_still_object_scores_zero():
    seq = [[0.0, 0.0, 0.4]] * 3 + [[1.0, 0.0, 0.4]] * 3  # one violent jump, then still
    td = TensorDict(
        {
            "achieved_goal": torch.tensor(seq[:-1]),
            ("next", "achieved_goal"): torch.tensor(seq[1:]),
            ("next", "done"): (torch.arange(5) == 4).unsqueeze(-1),
        },
        [5],
    )
    assert torch.allclose(EpisodeEnergyTransform(clip_energy=0.5).inv(td)["episode_energy"], torch.tensor(0.5))
    td[("next", "achieved_goal")] = td["achieved_goal"].clone()
    assert EpisodeEnergyTransform().inv(td)["episode_energy"].abs().max() == 0


def test_lifting_counts_potential_energy():
    # lifted 10 cm slowly: potential g * 0.1 ~ 0.98 J, spread over 50 small steps (each under the cap)
    z = torch.linspace(0.4, 0.5, 51)
    seq = torch.stack([torch.zeros(51), torch.zeros(51), z], -1)
    td = TensorDict(
        {
            "achieved_goal": seq[:-1],
            ("next", "achieved_goal"): seq[1:],
            ("next", "done"): (torch.arange(50) == 49).unsqueeze(-1),
        },
        [50],
    )
    energy = EpisodeEnergyTransform().inv(td)["episode_energy"][0]
    assert math.isclose(float(energy), 9.81 * 0.1 + 0.5 * (0.1 / 50 / 0.04) ** 2, rel_tol=1e-4)


def test_energy_buffer_draws_only_episodes_that_moved_and_keeps_her_invariants():
    torch.manual_seed(0)
    T = 10
    moving = torch.cumsum(torch.full((T + 1, 3), 0.004), 0)
    still = torch.zeros(T + 1, 3)
    seqs = [still, moving, still, moving * 2]
    td = TensorDict(
        {
            "observation": torch.randn(4 * T, 5),
            "action": torch.randn(4 * T, 2),
            "achieved_goal": torch.cat([s[:-1] for s in seqs]),
            "desired_goal": torch.full((4 * T, 3), 9.0),
            ("next", "achieved_goal"): torch.cat([s[1:] for s in seqs]),
            ("next", "desired_goal"): torch.full((4 * T, 3), 9.0),
            ("next", "reward"): -torch.ones(4 * T, 1),
            ("next", "done"): (torch.arange(4 * T) % T == T - 1).unsqueeze(-1),
        },
        [4 * T],
    )
    # kinetic energy only: each moving episode gains it once, at its first step
    rb = make_her_replay_buffer(
        HERRelabelTransform(her_ratio=1.0),
        capacity=100,
        batch_size=2000,
        energy=EpisodeEnergyTransform(height_dim=None),
    )
    rb.extend(td)
    sample = rb.sample()
    episode = sample["her_episode"][:, 2]
    assert set(episode.unique().tolist()) == {1, 3}  # the still episodes are never drawn
    # moving*2 has 4x the kinetic energy of moving: drawn about 4x as often
    ratio = (episode == 3).sum() / (episode == 1).sum()
    assert 3.3 < float(ratio) < 4.8
    # relabelled goals still come from the same episode, at or after the step
    step = sample["her_episode"][:, 0]
    index = sample["index"]
    stored_next = rb.storage["next", "achieved_goal"]
    later = [
        (stored_next[i - s : i - s + T] == g).all(-1).nonzero().min() >= s
        for i, s, g in zip(index.tolist(), step.tolist(), sample["desired_goal"])
    ]
    assert all(later)


def test_energy_transform_inside_compose_with_nothing_to_write_passes_none():
    her = HERRelabelTransform()
    rb = make_her_replay_buffer(her, capacity=100, energy=EpisodeEnergyTransform())
    td, _ = episodes([4])
    td[("next", "done")] = torch.zeros(4, 1, dtype=torch.bool)  # an unfinished episode: held back
    td["desired_goal"] = td["achieved_goal"].clone()
    td[("next", "desired_goal")] = td["achieved_goal"].clone()
    td[("next", "reward")] = SparseGoalReward(0.05)(td["next", "achieved_goal"], td["desired_goal"]).unsqueeze(-1)
    assert rb.extend(td).numel() == 0 and len(rb) == 0 and her.pending.shape == (4,)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"clip_energy": 0}, "clip_energy"),
        ({"dt": -1.0}, "dt"),
        ({"height_dim": -1}, "height_dim"),
        ({"gravity": -9.8}, "gravity"),
        ({"mass": 0.0}, "mass"),
    ],
)
def test_bad_hyperparameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EpisodeEnergyTransform(**kwargs)


def test_bad_data_is_named():
    td, _ = episodes([3], dim=2)
    with pytest.raises(ValueError, match="height_dim=2"):
        EpisodeEnergyTransform().inv(td.clone())
    with pytest.raises(KeyError, match="achieved_goal"):
        EpisodeEnergyTransform(height_dim=None).inv(td.exclude("achieved_goal"))
    with pytest.raises(TypeError, match="EpisodeEnergyTransform"):
        make_her_replay_buffer(HERRelabelTransform(), capacity=10, energy=object())
    with pytest.raises(RuntimeError, match="replay-buffer transform"):
        EpisodeEnergyTransform()._call(td)


def test_repr_shows_parameters():
    text = repr(EpisodeEnergyTransform(clip_energy=0.25, height_dim=None))
    assert "clip_energy=0.25" in text and "height_dim=None" in text and "dt=0.04" in text


def test_batched_shapes_time_last():
    # a collector with two envs hands over [2, T] batches: each row of the batch is one env's episode
    td, seqs = episodes([6, 6], scale=0.03)
    shaped = td.reshape(2, 6).clone()
    out = EpisodeEnergyTransform().inv(shaped)["episode_energy"]
    assert out.shape == (2, 6)
    expected = torch.tensor([reference_energy(s) for s in seqs]).unsqueeze(-1).expand(2, 6).float()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-7)


def test_trajectory_ids_with_a_trailing_dim_are_read_as_the_her_transform_reads_them():
    td, seqs = episodes([4, 4], scale=0.03)
    order = torch.arange(8).reshape(2, 4).T.reshape(-1)
    mixed = td[order].clone()
    mixed[("collector", "traj_ids")] = mixed["collector", "traj_ids"].unsqueeze(-1).expand(-1, 2).clone()
    out = EpisodeEnergyTransform().inv(mixed)["episode_energy"]
    expected = torch.tensor([reference_energy(s) for s in seqs]).repeat(4).float()
    torch.testing.assert_close(out, expected, rtol=1e-5, atol=1e-7)
