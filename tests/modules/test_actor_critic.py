import pytest
import torch
from tensordict import TensorDict
from torch import nn

from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.normalizer import GoalObservationNormalizer

OBS, GOAL, ACT = 6, 3, 4


def _td(*batch):
    return TensorDict(
        observation=torch.randn(*batch, OBS) * 3 + 2,
        desired_goal=torch.randn(*batch, GOAL) + 1,
        achieved_goal=torch.randn(*batch, GOAL) - 1,
        batch_size=list(batch),
    )


def test_default_architecture_and_keys():
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT)
    assert isinstance(normalizer, GoalObservationNormalizer)
    assert actor.in_keys == ["observation", "desired_goal"] and actor.out_keys == ["action"]
    assert critic.in_keys == ["observation", "desired_goal", "action"]
    assert critic.out_keys == ["state_action_value"]
    for net, out in ((actor.module, ACT), (critic.module, 1)):
        linears = [m for m in net.mlp if isinstance(m, nn.Linear)]
        assert [m.out_features for m in linears] == [256, 256, 256, out]
        assert sum(isinstance(m, nn.ReLU) for m in net.mlp) == 3
    assert actor.module.mlp[0].in_features == OBS + GOAL
    assert critic.module.mlp[0].in_features == OBS + GOAL + ACT


def test_shapes_bounds_and_batch_dims():
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(32, 32))
    td = _td(3, 5)
    normalizer.update(td)
    td = critic(actor(td))
    assert td["action"].shape == (3, 5, ACT)
    assert td["action"].abs().max() <= 1.0
    assert td["state_action_value"].shape == (3, 5, 1)


def test_normalisation_happens_inside_both_models():
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(16,))
    assert actor.module.normalizer is normalizer and critic.module.normalizer is normalizer
    normalizer.update(_td(200))
    td = _td(7)
    raw = td.clone()
    n_obs = ((td["observation"] - normalizer.observation.loc) / normalizer.observation.scale).clamp(-5, 5)
    n_goal = ((td["desired_goal"] - normalizer.goal.loc) / normalizer.goal.scale).clamp(-5, 5)
    expected_action = actor.module.mlp(torch.cat([n_obs, n_goal], -1)).tanh()
    td = actor(td)
    torch.testing.assert_close(td["action"], expected_action)
    expected_q = critic.module.mlp(torch.cat([n_obs, n_goal, td["action"]], -1))
    torch.testing.assert_close(critic(td)["state_action_value"], expected_q)
    # the inputs of the tensordict stay raw
    assert torch.equal(td["observation"], raw["observation"])
    assert torch.equal(td["desired_goal"], raw["desired_goal"])


def test_normalizer_in_both_state_dicts():
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(16,))
    normalizer.update(_td(50))
    for model in (actor, critic):
        sd = model.state_dict()
        assert torch.equal(sd["module.normalizer.goal.loc"], normalizer.goal.loc)
        assert sd["module.normalizer.observation.count"].item() == 50
    actor2, critic2, normalizer2 = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(16,))
    actor2.load_state_dict(actor.state_dict())
    critic2.load_state_dict(critic.state_dict())
    td = _td(4)
    torch.testing.assert_close(critic2(actor2(td.clone())), critic(actor(td.clone())))
    assert normalizer2.observation.count.item() == 50


def test_gradients_and_optimiser_never_touch_normaliser_stats():
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(16,))
    normalizer.update(_td(100))
    stats = {k: v.clone() for k, v in normalizer.state_dict().items()}
    param_ids = {id(p) for p in list(actor.parameters()) + list(critic.parameters())}
    assert not any(id(b) in param_ids for b in normalizer.buffers())
    opt = torch.optim.Adam(list(actor.parameters()) + list(critic.parameters()), lr=0.1)
    for _ in range(3):
        td = critic(actor(_td(32)))
        (td["state_action_value"].mean() + td["action"].pow(2).mean()).backward()
        opt.step()
        opt.zero_grad()
    for k, v in normalizer.state_dict().items():
        assert torch.equal(v, stats[k]), k
        assert v.grad is None and not v.requires_grad


def test_custom_keys_and_max_action():
    actor, critic, normalizer = make_ddpg_actor_critic(
        OBS,
        GOAL,
        ACT,
        hidden_sizes=(8,),
        max_action=2.0,
        goal_key=("next", "desired_goal"),
        achieved_goal_key=None,
        action_key="act",
        value_key="q",
    )
    assert normalizer.goal_keys == (("next", "desired_goal"),)
    td = TensorDict(
        {"observation": torch.randn(5, OBS), ("next", "desired_goal"): torch.randn(5, GOAL)},
        batch_size=[5],
    )
    normalizer.update(td)
    with torch.no_grad():
        actor.module.mlp[-1].bias.fill_(10.0)
    td = critic(actor(td))
    assert torch.allclose(td["act"], torch.full((5, ACT), 2.0), atol=1e-4)
    assert td["q"].shape == (5, 1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"observation_dim": 0}, "observation_dim"),
        ({"goal_dim": 2.5}, "goal_dim"),
        ({"action_dim": -1}, "action_dim"),
        ({"hidden_sizes": (32, 0)}, "hidden_sizes"),
        ({"max_action": 0.0}, "max_action"),
        ({"clip": 0.0}, "clip"),
    ],
)
def test_bad_arguments(kwargs, match):
    args = {"observation_dim": OBS, "goal_dim": GOAL, "action_dim": ACT} | kwargs
    with pytest.raises(ValueError, match=match):
        make_ddpg_actor_critic(args.pop("observation_dim"), args.pop("goal_dim"), args.pop("action_dim"), **args)


def test_wrong_input_width_fails():
    actor, _, _ = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(8,))
    td = TensorDict(observation=torch.randn(2, OBS + 1), desired_goal=torch.randn(2, GOAL), batch_size=[2])
    with pytest.raises(RuntimeError):
        actor(td)


def test_tensor_output_module_matches_tensordict_module():
    from tensordict.nn import TensorDictModule

    from torchrl_herdt.modules.actor_critic import TensorOutputModule

    net = nn.Linear(3, 2)
    ours = TensorOutputModule(net, in_keys=["x"], out_keys=[("nested", "y")])
    ref = TensorDictModule(net, in_keys=["x"], out_keys=[("nested", "y")])
    td = TensorDict(x=torch.randn(4, 3), batch_size=[4])
    a, b = ours(td.clone()), ref(td.clone())
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    torch.testing.assert_close(a["nested", "y"], b["nested", "y"])
    # out-of-place use still goes through TensorDictModule's own path
    out = ours(td.clone(), tensordict_out=TensorDict(batch_size=[4]))
    assert set(out.keys(True, True)) == {("nested", "y")}


def _two_outputs(kind):
    class Net(nn.Module):
        def forward(self, x, g):
            a, b = x.sum(-1, keepdim=True), (x[..., :2] * g).exp()
            return {"tuple": (a, b), "dict": {"a": a, ("n", "b"): b}, "tensordict": TensorDict(a=a, n=TensorDict(b=b))}[
                kind
            ]

    return Net()


@pytest.mark.parametrize("kind", ["tuple", "dict", "tensordict"])
def test_tensor_output_module_calls_match_tensordict_module(kind):
    # the direct call on the entries gives what TensorDictModule gives, for each kind of output,
    # for keyword inputs, with a missing input and under skip_existing
    from tensordict.nn import TensorDictModule, set_skip_existing

    from torchrl_herdt.modules.actor_critic import TensorOutputModule

    keys = {"in_keys": ["x", ("goal", "g")], "out_keys": ["a", ("n", "b")]}
    ours, ref = TensorOutputModule(_two_outputs(kind), **keys), TensorDictModule(_two_outputs(kind), **keys)
    td = TensorDict(x=torch.randn(4, 3), goal=TensorDict(g=torch.randn(4, 2), batch_size=[4]), batch_size=[4])
    a, b = ours(td.clone()), ref(td.clone())
    assert set(a.keys(True, True)) == set(b.keys(True, True)) == {"x", ("goal", "g"), "a", ("n", "b")}
    for key in ("a", ("n", "b")):
        assert torch.equal(a[key], b[key])
    by_keyword = {"x": td["x"], "goal_g": td["goal", "g"]}
    assert all(map(torch.equal, ours(**by_keyword), ref(**by_keyword)))
    with pytest.raises(KeyError):
        ours(td.exclude("x"))
    with pytest.raises(KeyError):
        ref(td.exclude("x"))
    done = td.clone().set("a", torch.zeros(4, 1)).set(("n", "b"), torch.zeros(4, 2))
    with set_skip_existing(True):
        assert torch.equal(ours(done.clone())["a"], ref(done.clone())["a"]) and not ours(done)["a"].any()


def test_tensor_output_module_runs_hooks_and_selected_out_keys():
    from torchrl_herdt.modules.actor_critic import TensorOutputModule

    module = TensorOutputModule(_two_outputs("tuple"), in_keys=["x", "g"], out_keys=["a", "b"])
    td = TensorDict(x=torch.randn(4, 3), g=torch.randn(4, 2), batch_size=[4])
    seen = []
    handle = module.register_forward_hook(lambda m, args, out: seen.append(sorted(out.keys())))
    module(td.clone())
    handle.remove()
    assert seen == [["a", "b", "g", "x"]]
    module.select_out_keys("b")
    assert set(module(td.clone()).keys()) == {"x", "g", "b"}


def test_xavier_init_gives_xavier_weights_and_zero_biases():
    torch.manual_seed(0)
    actor, critic, _ = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(64, 64), init="xavier")
    layers = [m for net in (actor, critic) for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert len(layers) == 6
    for layer in layers:
        fan_out, fan_in = layer.weight.shape
        bound = (6.0 / (fan_in + fan_out)) ** 0.5
        assert layer.weight.abs().max() <= bound and layer.weight.abs().max() > 0.9 * bound
        assert torch.count_nonzero(layer.bias) == 0
    # PyTorch's default keeps non-zero biases
    default, _, _ = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(64, 64))
    assert any(torch.count_nonzero(m.bias) for m in default.modules() if isinstance(m, torch.nn.Linear))
    with pytest.raises(ValueError, match="init"):
        make_ddpg_actor_critic(OBS, GOAL, ACT, init="orthogonal")


def test_tensor_output_module_call_costs_little_beyond_its_network():
    # not a timing test: the direct call makes 171 function calls for a one-env DDPG actor, its
    # network alone 139 and TensorDictModule's path 288 (tensordict 0.14.3)
    from tensordict.nn import TensorDictModule

    from tests.call_count import function_calls

    actor, _, _ = make_ddpg_actor_critic(OBS, GOAL, ACT)
    reference = TensorDictModule(actor.module, in_keys=actor.in_keys, out_keys=actor.out_keys)
    td = TensorDict(observation=torch.randn(1, OBS), desired_goal=torch.randn(1, GOAL), batch_size=[1])

    def network():
        td.set("action", actor.module(td.get("observation"), td.get("desired_goal")))

    with torch.no_grad():
        calls = {}
        for name, call in (("network", network), ("ours", lambda: actor(td)), ("reference", lambda: reference(td))):
            call()  # first-call caches
            calls[name] = function_calls(call)
    assert calls["ours"] - calls["network"] <= 0.5 * (calls["reference"] - calls["network"]), calls
