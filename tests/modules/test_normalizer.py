import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_herdt.modules.normalizer import GoalObservationNormalizer, RunningNormalizer


def _numpy_stats(x: np.ndarray, eps: float):
    mean = x.mean(0)
    std = np.sqrt(np.maximum(x.var(0), eps**2))
    return mean, std


def test_statistics_match_numpy_over_many_uneven_batches():
    rng = np.random.default_rng(0)
    norm = RunningNormalizer(3, eps=1e-2)
    chunks = [rng.normal(loc=[1.0, -2.0, 0.0], scale=[0.5, 3.0, 1e-4], size=(n, 3)) for n in (1, 7, 250, 3, 64)]
    for c in chunks:
        norm.update(torch.as_tensor(c, dtype=torch.float32))
    data = np.concatenate(chunks).astype(np.float32).astype(np.float64)
    mean, std = _numpy_stats(data, 1e-2)
    assert int(norm.count) == len(data)
    np.testing.assert_allclose(norm.loc.numpy(), mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(norm.scale.numpy(), std, rtol=1e-5)
    # third dim has tiny variance: the eps floor applies
    assert norm.scale[2].item() == pytest.approx(1e-2)
    x = torch.as_tensor(rng.normal(size=(5, 3)), dtype=torch.float32)
    expected = np.clip((x.numpy() - mean) / std, -5, 5)
    np.testing.assert_allclose(norm(x).numpy(), expected, rtol=1e-4, atol=1e-4)


def test_any_batch_shape_and_multidim_feature():
    norm = RunningNormalizer((2, 3))
    x = torch.randn(4, 5, 2, 3) * 3 + 1
    norm.update(x)
    flat = x.reshape(-1, 2, 3).double()
    torch.testing.assert_close(norm.running_mean, flat.mean(0))
    torch.testing.assert_close(norm.variance, flat.var(0, unbiased=False))
    assert norm(x).shape == x.shape


def test_clip_at_five_and_identity_before_update():
    norm = RunningNormalizer(2)
    x = torch.tensor([[0.3, -0.7]])
    torch.testing.assert_close(norm(x), x)
    norm.update(torch.randn(1000, 2))
    out = norm(torch.tensor([[1e4, -1e4], [0.0, 0.0]]))
    assert out[0].tolist() == [5.0, -5.0]
    assert out[1].abs().max() < 1.0
    clip2 = RunningNormalizer(1, clip=2.0)
    clip2.update(torch.randn(100, 1))
    assert clip2(torch.full((1, 1), 1e4)).item() == 2.0


def test_empty_batch_is_a_noop_and_reset():
    norm = RunningNormalizer(2)
    norm.update(torch.randn(10, 2))
    before = {k: v.clone() for k, v in norm.state_dict().items()}
    norm.update(torch.empty(0, 2))
    for k, v in norm.state_dict().items():
        assert torch.equal(v, before[k]), k
    norm.reset_statistics()
    assert norm.count.item() == 0 and torch.equal(norm.scale, torch.ones(2))


def test_stats_are_buffers_not_parameters_and_state_dict_round_trip():
    norm = RunningNormalizer(3)
    assert list(norm.parameters()) == []
    names = {n for n, _ in norm.named_buffers()}
    assert {"count", "running_mean", "running_m2", "loc", "scale"} <= names
    norm.update(torch.randn(50, 3) + 2)
    other = RunningNormalizer(3)
    other.load_state_dict(norm.state_dict())
    x = torch.randn(4, 3)
    torch.testing.assert_close(other(x), norm(x))
    assert "count=50" in repr(norm)


def test_gradients_flow_to_input_but_never_change_stats():
    norm = RunningNormalizer(2)
    norm.update(torch.randn(100, 2))
    before = {k: v.clone() for k, v in norm.state_dict().items()}
    x = torch.randn(8, 2, requires_grad=True)
    norm(x).sum().backward()
    assert x.grad is not None
    torch.testing.assert_close(x.grad, (1 / norm.scale).expand(8, 2))
    for k, v in norm.state_dict().items():
        assert torch.equal(v, before[k]) and not v.requires_grad, k


def test_bad_inputs():
    with pytest.raises(ValueError, match="shape"):
        RunningNormalizer(0)
    with pytest.raises(ValueError, match="eps"):
        RunningNormalizer(2, eps=0.0)
    with pytest.raises(ValueError, match="clip"):
        RunningNormalizer(2, clip=-1.0)
    norm = RunningNormalizer(3)
    with pytest.raises(ValueError, match=r"\(3,\)"):
        norm.update(torch.randn(4, 2))
    with pytest.raises(ValueError, match="non-finite"):
        norm.update(torch.tensor([[0.0, float("nan"), 1.0]]))
    with pytest.raises(TypeError):
        norm.update(np.zeros((2, 3)))
    assert norm.count.item() == 0


def _batch(n=16, obs=5, goal=3):
    return TensorDict(
        observation=torch.randn(n, obs) * 2 + 1,
        desired_goal=torch.randn(n, goal) + 3,
        achieved_goal=torch.randn(n, goal) - 3,
        batch_size=[n],
    )


def test_goal_observation_normalizer_uses_desired_and_achieved_goals():
    norm = GoalObservationNormalizer(5, 3)
    td = _batch().reshape(4, 4)  # any batch shape
    norm.update(td)
    goals = torch.cat([td["desired_goal"].reshape(-1, 3), td["achieved_goal"].reshape(-1, 3)])
    torch.testing.assert_close(norm.goal.loc, goals.mean(0))
    torch.testing.assert_close(norm.observation.loc, td["observation"].reshape(-1, 5).mean(0))
    assert int(norm.goal.count) == 32 and int(norm.observation.count) == 16
    obs, goal = norm(td["observation"], td["desired_goal"])
    torch.testing.assert_close(obs, norm.observation(td["observation"]))
    assert goal.shape == (4, 4, 3)


def test_goal_observation_normalizer_custom_keys_and_errors():
    norm = GoalObservationNormalizer(5, 3, goal_keys="desired_goal")
    td = _batch()
    norm.update(td)
    torch.testing.assert_close(norm.goal.loc, td["desired_goal"].mean(0))
    nested = GoalObservationNormalizer(5, 3, goal_keys=[("next", "achieved_goal")])
    td["next"] = TensorDict(achieved_goal=torch.ones(16, 3), batch_size=[16])
    nested.update(td)
    torch.testing.assert_close(nested.goal.loc, torch.ones(3))
    with pytest.raises(KeyError, match="achieved_goal"):
        GoalObservationNormalizer(5, 3).update(td.exclude("achieved_goal"))
    with pytest.raises(ValueError, match="desired_goal"):
        GoalObservationNormalizer(5, 2).update(td)
    with pytest.raises(ValueError, match="observation"):
        GoalObservationNormalizer(4, 3).update(td)
    with pytest.raises(ValueError, match="goal_dim"):
        GoalObservationNormalizer(4, 0)


def test_device_follows_to():
    norm = GoalObservationNormalizer(2, 2).to(torch.float64)
    # statistics stay float64; loc/scale follow the module dtype
    assert norm.observation.loc.dtype == torch.float64
    norm.update_tensors(torch.randn(10, 2, dtype=torch.float64), torch.randn(10, 2))
    assert norm.observation.count.item() == 10
    if torch.cuda.is_available():
        norm = norm.to("cuda")
        norm.update_tensors(torch.randn(10, 2, device="cuda"), torch.randn(10, 2, device="cuda"))
        assert norm.goal.loc.device.type == "cuda"


def test_the_clipped_share_counts_the_rows_the_clip_flattens():
    # an object that sat at its start through the warm-up (the scale at its floor, 1 cm) and is
    # then pushed: with clip 5 every push beyond 5 cm reads the same, and the share says so
    norm = GoalObservationNormalizer(2, 1, clip=5.0)
    norm.update_tensors(torch.zeros(100, 2), torch.zeros(100, 1))
    pushed = torch.tensor([[0.0, 0.0], [0.03, 0.0], [0.06, 0.0], [0.0, -0.2]])
    goal = torch.zeros(4, 1)
    assert norm.observation.beyond_clip(pushed).tolist() == [
        [False, False],
        [False, False],
        [True, False],
        [False, True],
    ]
    assert norm.clipped_share(pushed, goal) == 0.5
    # a goal beyond the clip counts too; a wider clip sees every push
    assert norm.clipped_share(torch.zeros(4, 2), torch.tensor([[0.0], [0.0], [0.0], [1.0]])) == 0.25
    wide = GoalObservationNormalizer(2, 1, clip=100.0)
    wide.update_tensors(torch.zeros(100, 2), torch.zeros(100, 1))
    assert wide.clipped_share(pushed, goal) == 0.0
    assert norm.clipped_share(torch.zeros(0, 2), torch.zeros(0, 1)) == 0.0
