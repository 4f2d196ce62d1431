import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_herdt.modules.exploration import HERExploration


class _ConstantActor(torch.nn.Module):
    def __init__(self, value):
        super().__init__()
        self.register_buffer("value", torch.as_tensor(value, dtype=torch.float32))

    def forward(self, observation):
        return self.value.expand(*observation.shape[:-1], self.value.shape[-1])


def _actor(value=(0.5, -0.5)):
    return TensorDictModule(_ConstantActor(value), in_keys=["observation"], out_keys=["action"])


def _td(*batch):
    return TensorDict(observation=torch.randn(*batch, 3), batch_size=list(batch))


@pytest.mark.parametrize("p", [0.0, 0.3, 1.0])
def test_random_fraction_matches_probability(p):
    # noise 0: an action equals the actor's exactly unless it was drawn uniformly
    policy = HERExploration(_actor(), random_action_prob=p, noise_std=0.0)
    n = 20000
    action = policy(_td(n))["action"]
    assert action.shape == (n, 2)
    random_rate = 1 - (action == torch.tensor([0.5, -0.5])).all(-1).float().mean().item()
    assert random_rate == pytest.approx(p, abs=0.015)
    assert action.abs().max() <= 1.0


def test_gaussian_noise_statistics():
    policy = HERExploration(_actor(), random_action_prob=0.0, noise_std=0.1)
    action = policy(_td(20000))["action"]
    noise = action - torch.tensor([0.5, -0.5])
    assert noise.mean(0).abs().max() < 0.005
    torch.testing.assert_close(noise.std(0), torch.full((2,), 0.1), rtol=0.03, atol=0)


def test_random_actions_are_uniform_and_clipped():
    policy = HERExploration(_actor((0.95, -0.95)), random_action_prob=1.0, noise_std=0.0)
    action = policy(_td(40000))["action"]
    assert action.mean(0).abs().max() < 0.02
    assert action.var(0).sub(1 / 3).abs().max() < 0.02  # Var U(-1, 1) = 1/3
    policy = HERExploration(_actor((0.95, -0.95)), random_action_prob=0.0, noise_std=1.0)
    action = policy(_td(10000))["action"]
    assert action.max() == 1.0 and action.min() == -1.0
    assert ((action[:, 0] == 1.0).float().mean().item()) == pytest.approx(0.48, abs=0.03)


def test_whole_action_vector_is_replaced_per_batch_element():
    policy = HERExploration(_actor((0.0, 0.0)), random_action_prob=0.5, noise_std=0.0)
    action = policy(_td(4, 1000))["action"]
    assert action.shape == (4, 1000, 2)
    zero = action == 0
    # either both dims are the actor's (noise 0) or both are random
    assert torch.equal(zero[..., 0], zero[..., 1])
    assert zero[..., 0].float().mean().item() == pytest.approx(0.5, abs=0.03)


def test_deterministic_mode_returns_actor_action():
    actor = _actor()
    policy = HERExploration(actor)
    td = _td(64)
    for mode in (ExplorationType.DETERMINISTIC, ExplorationType.MODE, ExplorationType.MEAN):
        with set_exploration_type(mode):
            out = policy(td.clone())["action"]
        assert torch.equal(out, actor(td.clone())["action"])
    with set_exploration_type(ExplorationType.RANDOM):
        assert not torch.equal(policy(td.clone())["action"], actor(td.clone())["action"])


def test_seeded_and_generator_reproducible():
    policy = HERExploration(_actor())
    torch.manual_seed(3)
    a = policy(_td(16))["action"]
    torch.manual_seed(3)
    b = policy(_td(16))["action"]
    assert torch.equal(a, b)
    g1 = torch.Generator().manual_seed(7)
    g2 = torch.Generator().manual_seed(7)
    td = _td(16)
    a = HERExploration(_actor(), generator=g1)(td.clone())["action"]
    b = HERExploration(_actor(), generator=g2)(td.clone())["action"]
    assert torch.equal(a, b)


def test_per_dim_bounds_keys_and_repr():
    policy = HERExploration(
        _actor((0.0, 0.0)), random_action_prob=1.0, low=torch.tensor([0.0, -2.0]), high=torch.tensor([1.0, -1.0])
    )
    action = policy(_td(5000))["action"]
    assert action[:, 0].min() >= 0 and action[:, 0].max() <= 1
    assert action[:, 1].min() >= -2 and action[:, 1].max() <= -1
    assert policy.in_keys == ["observation"] and policy.out_keys == ["action"]
    assert "random_action_prob=1" in repr(policy)


def test_bad_inputs():
    with pytest.raises(ValueError, match="random_action_prob"):
        HERExploration(_actor(), random_action_prob=1.5)
    with pytest.raises(ValueError, match="noise_std"):
        HERExploration(_actor(), noise_std=-0.1)
    with pytest.raises(TypeError, match="noise_std"):
        HERExploration(_actor(), noise_std="big")
    with pytest.raises(ValueError, match="low"):
        HERExploration(_actor(), low=1.0, high=1.0)
    with pytest.raises(KeyError, match="act"):
        HERExploration(_actor(), action_key="act")


def test_works_as_collector_policy():
    pytest.importorskip("gymnasium")
    from torchrl.collectors import Collector
    from torchrl.envs import GymEnv

    env = GymEnv("Pendulum-v1")
    actor = TensorDictModule(
        torch.nn.Sequential(torch.nn.Linear(3, 1), torch.nn.Tanh()),
        in_keys=["observation"],
        out_keys=["action"],
    )
    policy = HERExploration(actor, low=-1.0, high=1.0)
    collector = Collector(env, policy, frames_per_batch=20, total_frames=20, auto_register_policy_transforms=False)
    for batch in collector:
        assert batch["action"].shape == (20, 1)
        assert batch["action"].abs().max() <= 1.0
        # the collector explores (RANDOM by default): actions differ from the actor's
        greedy = actor(batch.select("observation").clone())["action"]
        assert not torch.allclose(batch["action"], greedy)
    collector.shutdown()


def _reference_explore(policy, action):
    # HER's exploration as first written: the three draws, then the arithmetic out of place
    low, high = policy.low, policy.high
    noisy = torch.maximum(torch.minimum(action + policy.noise_std * torch.randn(action.shape), high), low)
    uniform = low + (high - low) * torch.rand(action.shape)
    take_random = torch.rand(action.shape[:-1]) < policy.random_action_prob
    return torch.where(take_random.unsqueeze(-1), uniform, noisy)


@pytest.mark.parametrize("batch", [(), (1,), (16,), (3, 5)])
def test_explore_keeps_the_random_stream_and_values(batch):
    # a run's random stream and its actions stay bit-identical whatever the arithmetic's form
    policy = HERExploration(_actor(), low=torch.tensor([-1.0, -0.2]), high=torch.tensor([0.5, 1.0]), noise_std=0.6)
    action = torch.randn(*batch, 2) * 2
    torch.manual_seed(11)
    got, after = policy.explore(action), torch.rand(3)
    torch.manual_seed(11)
    want, want_after = _reference_explore(policy, action), torch.rand(3)
    assert torch.equal(got, want) and torch.equal(after, want_after)


def test_exploration_around_the_package_actor_takes_its_actions():
    # the DDPG actor (a TensorOutputModule) and any other actor module give the same actions
    from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic

    actor, _, _ = make_ddpg_actor_critic(5, 2, 3, hidden_sizes=(8,))
    td = TensorDict(observation=torch.randn(4, 5), desired_goal=torch.randn(4, 2), batch_size=[4])
    policy = HERExploration(actor)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        assert torch.equal(policy(td.clone())["action"], actor(td.clone())["action"])
    torch.manual_seed(5)
    explored = policy(td.clone())["action"]
    torch.manual_seed(5)
    assert torch.equal(explored, policy.explore(actor(td.clone())["action"]))
