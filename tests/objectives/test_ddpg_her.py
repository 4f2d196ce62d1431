import copy
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.objectives import DDPGLoss, SoftUpdate

from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.objectives import HERDDPGLoss

OBS, GOAL, ACT = 4, 2, 2

# Most tests build a loss without a target updater on purpose.
pytestmark = pytest.mark.filterwarnings("ignore:No target network updater:UserWarning")


def _batch(n=6, *, reward=None, terminated=None, truncated=None):
    if reward is None:
        reward = -(torch.rand(n, 1) < 0.7).float()
    terminated = torch.zeros(n, 1, dtype=torch.bool) if terminated is None else terminated
    truncated = torch.zeros(n, 1, dtype=torch.bool) if truncated is None else truncated
    return TensorDict(
        {
            "observation": torch.randn(n, OBS),
            "desired_goal": torch.randn(n, GOAL),
            "achieved_goal": torch.randn(n, GOAL),
            "action": torch.rand(n, ACT) * 2 - 1,
            ("next", "observation"): torch.randn(n, OBS),
            ("next", "desired_goal"): torch.randn(n, GOAL),
            ("next", "reward"): reward,
            ("next", "terminated"): terminated,
            ("next", "truncated"): truncated,
            ("next", "done"): terminated | truncated,
        },
        batch_size=[n],
    )


def _nets(hidden=(8,), spread=30.0):
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=hidden)
    with torch.no_grad():
        # Spread Q over a wide range so that targets fall on both sides of the clip range.
        critic.module.mlp[-1].weight.mul_(spread)
    return actor, critic, normalizer


def _hand_losses(actor_net, critic_net, target_actor, target_critic, td, *, gamma, action_l2, clip, placement="target"):
    obs, goal, act = td["observation"], td["desired_goal"], td["action"]
    nobs, ngoal = td["next", "observation"], td["next", "desired_goal"]
    r = td["next", "reward"].squeeze(-1)
    not_term = (~td["next", "terminated"]).float().squeeze(-1)
    with torch.no_grad():
        q_next = target_critic(nobs, ngoal, target_actor(nobs, ngoal)).squeeze(-1)
        if clip and placement == "bootstrap":
            q_next = q_next.clamp(-1 / (1 - gamma), 0.0)
        y = r + gamma * not_term * q_next
        if clip and placement == "target":
            y = y.clamp(-1 / (1 - gamma), 0.0)
    q = critic_net(obs, goal, act).squeeze(-1)
    loss_value = ((q - y) ** 2).mean()
    pi = actor_net(obs, goal)
    loss_actor = -critic_net(obs, goal, pi).mean() + action_l2 * (pi**2).mean()
    return loss_actor, loss_value, y


def _loss(actor, critic, *, gamma=None, **kwargs) -> HERDDPGLoss:
    """A HERDDPGLoss with its discount set the TorchRL way (the value-estimator hook)."""
    loss = HERDDPGLoss(actor, critic, **kwargs)
    if gamma is not None:
        loss.make_value_estimator(gamma=gamma)
    return loss


@pytest.mark.parametrize("clip", [True, False])
@pytest.mark.parametrize("action_l2", [0.0, 1.0, 2.5])
def test_loss_matches_hand_computation(clip, action_l2):
    actor, critic, normalizer = _nets()
    normalizer.update(_batch(100))
    gamma = 0.9
    loss = _loss(actor, critic, gamma=gamma, action_l2=action_l2, clip_target=clip)
    td = _batch(
        8,
        terminated=torch.tensor([[0], [1], [0], [0], [1], [0], [0], [0]], dtype=torch.bool),
        truncated=torch.tensor([[0], [0], [1], [0], [0], [0], [1], [0]], dtype=torch.bool),
    )
    # targets = online nets at construction time
    target_actor, target_critic = copy.deepcopy(actor.module), copy.deepcopy(critic.module)
    exp_actor, exp_value, exp_y = _hand_losses(
        actor.module,
        critic.module,
        target_actor,
        target_critic,
        td,
        gamma=gamma,
        action_l2=action_l2,
        clip=clip,
    )
    out = loss(td)
    torch.testing.assert_close(out["target_value"], exp_y)
    torch.testing.assert_close(out["loss_value"], exp_value)
    torch.testing.assert_close(out["loss_actor"], exp_actor)
    if clip:
        # the batch really exercises both clip bounds
        assert (exp_y == 0).any() and (exp_y == -10.0).any()
        assert out["target_value"].min() >= -10.0 and out["target_value"].max() <= 0.0


def test_bootstrap_clip_placement_clips_only_the_bootstrapped_value():
    torch.manual_seed(0)
    actor, critic, normalizer = _nets()
    normalizer.update(_batch(100))
    gamma = 0.9
    td = _batch(64, terminated=(torch.rand(64, 1) < 0.2))
    target_actor, target_critic = copy.deepcopy(actor.module), copy.deepcopy(critic.module)
    loss = _loss(actor, critic, gamma=gamma, clip_placement="bootstrap")
    _, exp_value, exp_y = _hand_losses(
        actor.module,
        critic.module,
        target_actor,
        target_critic,
        td,
        gamma=gamma,
        action_l2=1.0,
        clip=True,
        placement="bootstrap",
    )
    out = loss(td.clone())
    torch.testing.assert_close(out["target_value"], exp_y)
    torch.testing.assert_close(out["loss_value"], exp_value)
    # where Q' > 0 and r = -1 the placements differ: -1 here, clip(-1 + gamma Q') there
    at_target = _loss(actor, critic, gamma=gamma)(td.clone())["target_value"]
    assert not torch.equal(out["target_value"], at_target)
    assert "clip_placement='bootstrap'" in repr(loss)


def test_clip_and_l2_change_the_loss_exactly():
    actor, critic, normalizer = _nets()
    td = _batch(32)
    plain = DDPGLoss(actor, critic, delay_actor=True)
    plain.make_value_estimator(gamma=0.98)
    ours_noextras = HERDDPGLoss(actor, critic, action_l2=0.0, clip_target=False)
    out_plain, out_ours = plain(td.clone()), ours_noextras(td.clone())
    # without the extras we are exactly torchrl's DDPGLoss
    for key in ("loss_actor", "loss_value", "target_value", "pred_value"):
        torch.testing.assert_close(out_ours[key], out_plain[key])
    # the L2 term adds action_l2 * mean(pi^2)
    with torch.no_grad():
        pi = actor.module(td["observation"], td["desired_goal"])
    l2 = HERDDPGLoss(actor, critic, action_l2=1.0, clip_target=False)(td.clone())
    torch.testing.assert_close(l2["loss_actor"] - out_plain["loss_actor"], pi.pow(2).mean())
    torch.testing.assert_close(l2["action_penalty"], pi.pow(2).mean())
    # clipping replaces the target by clamp(target, -1/(1-gamma), 0)
    clipped = HERDDPGLoss(actor, critic, action_l2=0.0, clip_target=True)(td.clone())
    y = out_plain["target_value"].clamp(-50.0, 0.0)
    torch.testing.assert_close(clipped["target_value"], y)
    assert not torch.equal(y, out_plain["target_value"])
    torch.testing.assert_close(clipped["loss_value"], (out_plain["pred_value"] - y).pow(2).mean())


def test_defaults_and_tau_convention():
    actor, critic, _ = _nets()
    loss = HERDDPGLoss(actor, critic)
    assert loss.gamma == 0.98 and loss.action_l2 == 1.0 and loss.clip_target
    assert loss.delay_actor and loss.delay_value
    assert loss.target_clip_range == pytest.approx((-50.0, 0.0))
    assert loss.value_estimator.gamma.item() == pytest.approx(0.98)
    assert "gamma=0.98" in repr(loss)
    # SoftUpdate(tau=0.05) is polyak 0.95: target <- 0.95 target + 0.05 online
    updater = SoftUpdate(loss, tau=0.05)
    key = ("module", "mlp", "0", "weight")
    old_target = loss.target_value_network_params.get(key).clone()
    with torch.no_grad():
        loss.value_network_params.get(key).add_(1.0)
    online = loss.value_network_params.get(key).detach().clone()
    updater.step()
    torch.testing.assert_close(loss.target_value_network_params.get(key), 0.95 * old_target + 0.05 * online)


def test_target_nets_share_normaliser_statistics():
    actor, critic, normalizer = _nets()
    loss = _loss(actor, critic, gamma=0.9)
    updater = SoftUpdate(loss, tau=0.05)
    # statistics updated after the loss (and the updater) were built
    big = _batch(200)
    big["observation"] = big["observation"] * 5 + 3
    normalizer.update(big)
    for name in ("target_actor_network_params", "target_value_network_params"):
        params = getattr(loss, name)
        for sub in ("observation", "goal"):
            for buf in ("loc", "scale", "count"):
                value = params.get(("module", "normalizer", sub, buf))
                assert torch.equal(value, getattr(getattr(normalizer, sub), buf)), (name, sub, buf)
    updater.step()
    assert torch.equal(
        loss.target_actor_network_params.get(("module", "normalizer", "observation", "loc")),
        normalizer.observation.loc,
    )
    # the target value uses the current statistics: compare with frozen copies of the nets
    td = _batch(8)
    _, _, exp_y = _hand_losses(
        actor.module,
        critic.module,
        copy.deepcopy(actor.module),
        copy.deepcopy(critic.module),
        td,
        gamma=0.9,
        action_l2=1.0,
        clip=True,
    )
    torch.testing.assert_close(loss(td)["target_value"], exp_y)


def test_gradients_reach_the_right_nets_and_never_the_stats():
    actor, critic, normalizer = _nets()
    normalizer.update(_batch(50))
    stats = {k: v.clone() for k, v in normalizer.state_dict().items()}
    loss = HERDDPGLoss(actor, critic)
    out = loss(_batch(16))
    out["loss_actor"].backward()
    assert all(p.grad is not None for p in actor.parameters())
    assert all(p.grad is None for p in critic.parameters())
    actor.zero_grad()
    out["loss_value"].backward()
    assert all(p.grad is None or (p.grad == 0).all() for p in actor.parameters())
    assert all(p.grad is not None for p in critic.parameters())
    opt = torch.optim.Adam(loss.parameters(), lr=1e-2)
    opt.step()
    for k, v in normalizer.state_dict().items():
        assert torch.equal(v, stats[k]), k
    # no normaliser statistic is an optimisable parameter
    assert all(p.dtype == torch.float32 and p.dim() in (1, 2) for p in loss.parameters())
    assert len(list(loss.parameters())) == 8


def test_toy_goal_reaching_updates_reduce_critic_loss():
    # A point that moves by 0.1 * action towards a goal; reward 0 within 0.1, else -1.
    torch.manual_seed(0)
    n = 256
    pos = torch.rand(n, 2) * 2 - 1
    goal = torch.where(torch.rand(n, 1) < 0.3, pos + 0.05 * torch.randn(n, 2), torch.rand(n, 2) * 2 - 1)
    action = torch.rand(n, 2) * 2 - 1
    nxt = (pos + 0.1 * action).clamp(-1, 1)
    reward = -((nxt - goal).norm(dim=-1, keepdim=True) > 0.1).float()
    td = TensorDict(
        {
            "observation": torch.cat([pos, torch.zeros(n, 2)], -1),
            "desired_goal": goal,
            "achieved_goal": pos,
            "action": action,
            ("next", "observation"): torch.cat([nxt, action], -1),
            ("next", "desired_goal"): goal,
            ("next", "reward"): reward,
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
        },
        batch_size=[n],
    )
    actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(64, 64))
    normalizer.update(td)
    # A short horizon (gamma 0.5) lets the bootstrapped targets settle within 60 updates;
    # with gamma 0.98 the values keep drifting towards -1/(1-gamma) and so does the loss.
    loss = _loss(actor, critic, gamma=0.5)
    updater = SoftUpdate(loss, tau=0.05)
    opt_actor = torch.optim.Adam(loss.actor_network_params.values(True, True), lr=1e-3)
    opt_critic = torch.optim.Adam(loss.value_network_params.values(True, True), lr=1e-3)
    losses = []
    for _ in range(60):
        out = loss(td)
        opt_critic.zero_grad()
        opt_actor.zero_grad()
        # the actor loss reads the critic's weights: backward both before stepping
        (out["loss_value"] + out["loss_actor"]).backward()
        opt_critic.step()
        opt_actor.step()
        updater.step()
        losses.append(out["loss_value"].item())
    first, last = sum(losses[:5]) / 5, sum(losses[-5:]) / 5
    assert last < 0.3 * first, (first, last)


def test_make_value_estimator_gamma_updates_clip_range():
    actor, critic, _ = _nets()
    loss = HERDDPGLoss(actor, critic)
    loss.make_value_estimator(gamma=0.5)
    assert loss.target_clip_range == pytest.approx((-2.0, 0.0))
    assert loss.value_estimator.gamma.item() == pytest.approx(0.5)
    one = _loss(actor, critic, gamma=1.0)
    assert one.target_clip_range == (-math.inf, 0.0)
    custom = HERDDPGLoss(actor, critic, target_clip_range=(-3.0, 1.0))
    assert custom(_batch(64))["target_value"].min() >= -3.0


def test_nan_q_fails_early():
    actor, critic, _ = _nets()
    with torch.no_grad():
        critic.module.mlp[-1].bias.fill_(float("nan"))
    loss = HERDDPGLoss(actor, critic)
    with pytest.raises(ValueError, match="non-finite"):
        loss(_batch(4))
    HERDDPGLoss(actor, critic, check_finite=False)(_batch(4))  # opt-out


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"gamma": 0.98}, TypeError, "make_value_estimator"),
        ({"action_l2": -0.1}, ValueError, "action_l2"),
        ({"action_l2": float("nan")}, ValueError, "action_l2"),
        ({"max_action": 0}, ValueError, "max_action"),
        ({"loss_function": "huber"}, ValueError, "loss_function"),
        ({"target_clip_range": (0.0, -1.0)}, ValueError, "target_clip_range"),
        ({"reduction": "max"}, ValueError, "reduction"),
        ({"clip_placement": "reward"}, ValueError, "clip_placement"),
    ],
)
def test_bad_arguments(kwargs, exc, match):
    actor, critic, _ = _nets()
    with pytest.raises(exc, match=match):
        HERDDPGLoss(actor, critic, **kwargs)


@pytest.mark.parametrize("gamma, exc", [(0.0, ValueError), (1.5, ValueError), ("0.9", TypeError)])
def test_bad_gamma_through_the_value_estimator_hook(gamma, exc):
    actor, critic, _ = _nets()
    with pytest.raises(exc, match="gamma"):
        HERDDPGLoss(actor, critic).make_value_estimator(gamma=gamma)


class _Event:
    """Stands in for an accelerator event: ``passed`` says whether the GPU got there."""

    def __init__(self) -> None:
        self.passed = False

    def query(self) -> bool:
        return self.passed

    def synchronize(self) -> None:
        self.passed = True


def test_accelerator_finite_checks_raise_once_their_event_has_passed():
    # on an accelerator the check's flag travels to host memory behind an event; a NaN is
    # reported by the first forward after that event has passed, never silently dropped
    actor, critic, _ = _nets()
    loss = HERDDPGLoss(actor, critic)
    event = _Event()
    loss._queue_finite_check(torch.tensor(False), event, "critic target")
    loss(_batch(4))  # the event has not passed: the update goes on, the check stays queued
    event.passed = True
    with pytest.raises(ValueError, match="non-finite .* critic target, found a few updates ago"):
        loss(_batch(4))
    loss(_batch(4))  # reported once

    good, late = _Event(), _Event()
    loss._queue_finite_check(torch.tensor(True), good, "critic target")
    loss._queue_finite_check(torch.tensor(False), late, "critic prediction")
    good.passed = True
    loss(_batch(4))  # the passed check was finite, the NaN one is still in flight
    with pytest.raises(ValueError, match="critic prediction"):
        loss.raise_if_nonfinite()  # waits for it
    loss.raise_if_nonfinite()  # nothing left


@pytest.mark.slow
def test_loss_compiles_as_one_graph_and_still_reports_nan():
    # fullgraph=True fails on any graph break (the finite check's host read was one); the
    # aot_eager backend traces forward and backward as inductor would, without its C++ build
    actor, critic, _ = _nets()
    eager, compiled = HERDDPGLoss(actor, critic), HERDDPGLoss(copy.deepcopy(actor), copy.deepcopy(critic))
    compiled.load_state_dict(eager.state_dict())
    forward = torch.compile(compiled, fullgraph=True, backend="aot_eager")
    batch = _batch(16)
    want, got = eager(batch.clone()), forward(batch.clone())
    for key in ("loss_actor", "loss_value", "target_value", "action_penalty"):
        torch.testing.assert_close(got[key], want[key])
    (got["loss_actor"] + got["loss_value"]).backward()
    compiled.raise_if_nonfinite()  # all finite: nothing to report

    with torch.no_grad():
        compiled.value_network_params["module", "mlp", "2", "bias"].fill_(float("nan"))
    forward(batch.clone())  # compiled code cannot raise mid-graph: the flag is recorded
    with pytest.raises(ValueError, match="critic prediction .* found by a compiled update"):
        compiled.raise_if_nonfinite()
    compiled.raise_if_nonfinite()  # reported once


def test_missing_key_fails():
    actor, critic, _ = _nets()
    loss = HERDDPGLoss(actor, critic)
    with pytest.raises(KeyError):
        loss(_batch(4).exclude(("next", "reward")))


def test_foreach_soft_update_matches_torchrl_soft_update():
    from torchrl_herdt.objectives import ForeachSoftUpdate

    actor, critic, normalizer = _nets()
    ours, ref = HERDDPGLoss(actor, critic), HERDDPGLoss(actor, critic)
    fast, stock = ForeachSoftUpdate(ours, tau=0.05), SoftUpdate(ref, tau=0.05)
    with torch.no_grad():  # move the online nets away from the targets
        for p in actor.parameters():
            p.add_(torch.randn_like(p))
        for p in critic.parameters():
            p.mul_(1.5)
    for _ in range(3):
        fast.step()
        stock.step()
    for name in ("target_actor_network_params", "target_value_network_params"):
        a, b = getattr(ours, name), getattr(ref, name)
        for key, value in a.items(True, True):
            torch.testing.assert_close(value, b.get(key))
    # buffers stay shared, not averaged
    assert torch.equal(
        ours.target_value_network_params.get(("module", "normalizer", "goal", "scale")),
        normalizer.goal.scale,
    )
    with pytest.raises(ValueError):
        ForeachSoftUpdate(ours, tau=0.05, eps=0.95)


def test_buffers_stay_tied_after_casting_the_loss():
    actor, critic, _ = _nets()
    loss = HERDDPGLoss(actor, critic).double()
    key = ("module", "normalizer", "observation", "loc")
    online = loss.actor_network_params.get(key)
    assert online.dtype == torch.float64
    for name in ("target_actor_network_params", "target_value_network_params"):
        assert getattr(loss, name).get(key).data_ptr() == online.data_ptr()
    assert loss.value_network_params.get(key).data_ptr() == online.data_ptr()
    out = loss(_batch(4).apply(lambda x: x.double() if x.is_floating_point() else x))
    assert out["loss_value"].dtype == torch.float64


# ---------------------------------------------------------------------- the bound networks
def _train(loss, batches, *, swapping: bool = False, executor=None):
    """Updates (both losses, Adam on both nets, a soft update every other one) through the
    bound networks, through DDPGLoss's swapping forward (``params.to_module`` per call), or,
    given an ``executor``, through ``compute_gradients`` with the actor's branch in its thread."""
    from torchrl_herdt.objectives import ForeachSoftUpdate

    updater = ForeachSoftUpdate(loss, tau=0.05)
    opts = [
        torch.optim.Adam(loss.actor_network_params.parameters(), lr=1e-2),
        torch.optim.Adam(loss.value_network_params.parameters(), lr=1e-2),
    ]
    outs = []
    for i, td in enumerate(batches):
        for opt in opts:
            opt.zero_grad(set_to_none=True)
        if executor is not None:
            out = loss.compute_gradients(td, executor=executor)
        else:
            out = DDPGLoss.forward(loss, td) if swapping else loss(td)
            (out["loss_actor"] + out["loss_value"]).backward()
        for opt in opts:
            opt.step()
        if i % 2:
            updater.step()
        outs.append((out.detach(), td["td_error"]))
    return outs


def _tensors(loss):
    return [
        t.detach()
        for name in (
            "actor_network_params",
            "value_network_params",
            "target_actor_network_params",
            "target_value_network_params",
        )
        for t in getattr(loss, name).values(True, True)
    ]


@pytest.mark.parametrize("placement", ["target", "bootstrap"])
def test_bound_networks_train_bit_for_bit_as_torchrl_swapping_path(placement):
    # the loss evaluates copies of its networks that hold its parameters, instead of swapping
    # them in per call: the same tensors, the same ops, so every loss, every td_error and every
    # trained parameter must be the very same bits as through DDPGLoss's own forward
    torch.manual_seed(0)
    batches = [_batch(32, terminated=torch.rand(32, 1) < 0.2, truncated=torch.rand(32, 1) < 0.2) for _ in range(6)]
    results = []
    for swapping in (False, True):
        torch.manual_seed(1)
        actor, critic, normalizer = _nets()
        normalizer.update(_batch(100))
        loss = _loss(actor, critic, gamma=0.9, clip_placement=placement)
        assert loss._bound_networks() is not None
        results.append((_train(loss, [td.clone() for td in batches], swapping=swapping), _tensors(loss)))
    (bound_outs, bound_params), (swap_outs, swap_params) = results
    for (a, ea), (b, eb) in zip(bound_outs, swap_outs):
        assert sorted(a.keys()) == sorted(b.keys())
        for key in a.keys():
            assert torch.equal(a[key], b[key]), key
        assert torch.equal(ea, eb)
    assert all(torch.equal(a, b) for a, b in zip(bound_params, swap_params))


def test_bound_networks_follow_casts_loads_and_copies():
    actor, critic, normalizer = _nets()
    normalizer.update(_batch(100))
    loss = _loss(actor, critic, gamma=0.9)
    td = _batch(8)

    def assert_same_as_swapping(loss, td):
        want = DDPGLoss.forward(loss, td.clone())
        got = loss(td.clone())
        for key in ("loss_actor", "loss_value", "target_value", "td_error"):
            assert torch.equal(got[key], want[key]), key

    # a state dict loaded with assign=True replaces the parameter tensors
    other = _loss(*_nets()[:2], gamma=0.9)
    loss.load_state_dict(other.state_dict(), assign=True)
    assert_same_as_swapping(loss, td)
    assert torch.equal(loss(td.clone())["loss_value"], other(td.clone())["loss_value"])
    # a deep copy trains its own parameters, not the original's
    twin = copy.deepcopy(loss)
    with torch.no_grad():
        for p in twin.value_network_params.values(True, True):
            p.mul_(2.0)
    assert_same_as_swapping(twin, td)
    assert not torch.equal(twin(td.clone())["loss_value"], loss(td.clone())["loss_value"])
    assert_same_as_swapping(loss, td)
    # a cast loss computes in the new dtype with the cast tensors
    loss = loss.double()
    td64 = td.apply(lambda x: x.double() if x.is_floating_point() else x)
    assert loss(td64.clone())["loss_value"].dtype == torch.float64
    assert_same_as_swapping(loss, td64)


def test_networks_that_are_not_plain_modules_take_the_swapping_path():
    from tensordict.nn import TensorDictSequential

    actor, critic, normalizer = _nets()
    normalizer.update(_batch(100))
    wrapped = TensorDictSequential(critic)  # not a one-output TensorDictModule
    loss = _loss(actor, wrapped, gamma=0.9)
    assert loss._bound_networks() is None
    plain = _loss(*(copy.deepcopy(m) for m in (actor, critic)), gamma=0.9)
    td = _batch(8)
    torch.testing.assert_close(loss(td.clone())["loss_value"], plain(td.clone())["loss_value"])


def test_bound_networks_follow_the_networks_train_and_eval_modes():
    actor, critic, normalizer = _nets()
    normalizer.update(_batch(100))
    critic.module.mlp.insert(1, torch.nn.Dropout(0.5))  # a layer whose output depends on the mode
    loss = _loss(actor, critic, gamma=0.9)
    td = _batch(16)
    critic.eval()  # after the loss was built: its copies must follow
    want = DDPGLoss.forward(loss, td.clone())
    got = loss(td.clone())
    for key in ("loss_actor", "loss_value", "target_value"):
        assert torch.equal(got[key], want[key]), key
    critic.train()
    assert not torch.equal(loss(td.clone())["loss_value"], loss(td.clone())["loss_value"])  # dropout again


def test_compute_gradients_in_two_threads_trains_bit_for_bit_as_forward_and_backward():
    # the actor's branch in the executor's thread, the critic's in the caller's: every loss,
    # td_error and trained parameter the same bits as forward() and one backward of the sum
    from concurrent.futures import ThreadPoolExecutor

    torch.manual_seed(0)
    batches = [_batch(64, terminated=torch.rand(64, 1) < 0.2, truncated=torch.rand(64, 1) < 0.2) for _ in range(8)]
    results = []
    with ThreadPoolExecutor(max_workers=1) as executor:
        for threaded in (False, True):
            torch.manual_seed(1)
            actor, critic, normalizer = _nets(hidden=(32, 32))
            normalizer.update(_batch(100))
            loss = _loss(actor, critic, gamma=0.9)
            outs = _train(loss, [td.clone() for td in batches], executor=executor if threaded else None)
            results.append((outs, _tensors(loss)))
    (plain_outs, plain_params), (threaded_outs, threaded_params) = results
    for (a, ea), (b, eb) in zip(plain_outs, threaded_outs):
        assert list(a.keys()) == list(b.keys())
        for key in a.keys():
            assert torch.equal(a[key], b[key]), key
        assert torch.equal(ea, eb)
    assert all(torch.equal(a, b) for a, b in zip(plain_params, threaded_params))


def test_compute_gradients_raises_the_critic_branch_error_after_the_actor_branch_ends():
    # a NaN critic raises from the caller's branch; the actor's branch, already submitted, has
    # finished writing its gradients when the error reaches the caller
    from concurrent.futures import ThreadPoolExecutor

    actor, critic, _ = _nets()
    with torch.no_grad():
        critic.module.mlp[-1].bias.fill_(float("nan"))
    loss = HERDDPGLoss(actor, critic)
    with ThreadPoolExecutor(max_workers=1) as executor:
        with pytest.raises(ValueError, match="non-finite"):
            loss.compute_gradients(_batch(4), executor=executor)
        # read before the executor's shutdown could wait for a branch still running
        actor_grads = [p.grad for p in loss.actor_network_params.values(True, True) if p.requires_grad]
    assert all(g is not None for g in actor_grads)


def test_compute_gradients_without_executor_is_forward_and_backward():
    torch.manual_seed(0)
    td = _batch(16)
    grads = []
    for use_method in (False, True):
        torch.manual_seed(1)
        actor, critic, normalizer = _nets()
        loss = HERDDPGLoss(actor, critic)
        if use_method:
            out = loss.compute_gradients(td.clone())
        else:
            out = loss(td.clone())
            (out["loss_actor"] + out["loss_value"]).backward()
        grads.append([p.grad for p in loss.parameters() if p.grad is not None])
    assert len(grads[0]) == len(grads[1]) > 0
    assert all(torch.equal(a, b) for a, b in zip(*grads))
