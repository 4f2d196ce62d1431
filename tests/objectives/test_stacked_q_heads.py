"""TD3's and SAC's Q heads computed as batched matrix products give TorchRL's vmapped values and
gradients; a critic the stacked call cannot stand for keeps TorchRL's call."""

from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.objectives import SACLoss, TD3Loss

from torchrl_herdt.modules.actor_critic import (
    GoalConditionedCriticNet,
    make_ddpg_actor_critic,
    make_q_heads,
    make_sac_actor,
)
from torchrl_herdt.modules.normalizer import GoalObservationNormalizer, RunningNormalizer
from torchrl_herdt.objectives import HERSACLoss, HERTD3Loss

OBS, GOAL, ACT = 5, 3, 2


def _batch(n=48, seed=0):
    g = torch.Generator().manual_seed(seed)
    r = lambda *s: torch.randn(*s, generator=g) * 2 + 1  # noqa: E731
    return TensorDict(
        {
            "observation": r(n, OBS),
            "desired_goal": r(n, GOAL),
            "achieved_goal": r(n, GOAL),
            "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            ("next", "observation"): r(n, OBS),
            ("next", "desired_goal"): r(n, GOAL),
            ("next", "reward"): -torch.ones(n, 1),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        batch_size=[n],
    )


def _loss(kind, critic_cls=None, goal_normalizer_cls=None):
    torch.manual_seed(0)
    actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(16, 16))
    if critic_cls is not None:
        critic.module.__class__ = critic_cls
    if goal_normalizer_cls is not None:
        normalizer.goal.__class__ = goal_normalizer_cls
    normalizer.update(_batch(200, seed=1))  # statistics away from (0, 1), so the normaliser matters
    heads = make_q_heads(critic, 2)
    if kind == "sac":
        loss = HERSACLoss(make_sac_actor(normalizer, ACT, hidden_sizes=(16, 16)), heads)
    else:
        loss = HERTD3Loss(actor, heads)
    loss.make_value_estimator(gamma=0.98)
    return loss


def _with_torchrls_vmap(loss):
    """A copy of ``loss`` whose Q heads run through TorchRL's own vmapped calls."""
    reference = copy.deepcopy(loss)
    (SACLoss if isinstance(loss, SACLoss) else TD3Loss)._make_vmap(reference)
    return reference


def _losses_and_grads(loss, td):
    torch.manual_seed(1)  # TD3's target noise and SAC's sampled actions: the same draws
    out = loss(td.clone())
    total = sum(v for k, v in out.items() if k.startswith("loss_"))
    params = [p for p in loss.parameters() if p.requires_grad]
    grads = torch.autograd.grad(total, params, allow_unused=True)
    return {k: v.detach() for k, v in out.items() if k.startswith("loss_")}, grads


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_losses_and_gradients_match_torchrls_vmapped_heads(kind):
    loss = _loss(kind)
    reference = _with_torchrls_vmap(loss)
    td = _batch()
    got, got_grads = _losses_and_grads(loss, td)
    want, want_grads = _losses_and_grads(reference, td)
    assert got.keys() == want.keys()
    for key in want:
        torch.testing.assert_close(got[key], want[key], rtol=1e-5, atol=1e-6)
    assert len(got_grads) == len(want_grads)
    for a, b in zip(got_grads, want_grads):
        assert (a is None) == (b is None)
        if a is not None:
            torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_the_q_heads_run_without_parameter_swaps(kind, monkeypatch):
    loss = _loss(kind)
    td = _batch()
    loss(td.clone())  # caches
    swaps = []
    original = TensorDictBase.to_module

    def counting(self, module, *args, **kwargs):
        swaps.append(type(getattr(module, "module", module)).__name__)
        return original(self, module, *args, **kwargs)

    monkeypatch.setattr(TensorDictBase, "to_module", counting)
    loss(td.clone())
    # the actor is still swapped by TorchRL's loss methods; the critic never
    assert swaps and "GoalConditionedCriticNet" not in swaps, swaps


class ShiftedCritic(GoalConditionedCriticNet):
    """A user's critic that changes ``forward`` only: the stacked call must not stand for it."""

    def forward(self, observation, goal, action):
        return super().forward(observation, goal, action) + 1.0


def test_a_critic_that_changes_forward_keeps_torchrls_call():
    loss = _loss("td3", critic_cls=ShiftedCritic)
    td = _batch()
    got, _ = _losses_and_grads(loss, td)
    want, _ = _losses_and_grads(_with_torchrls_vmap(loss), td)
    torch.testing.assert_close(got["loss_qvalue"], want["loss_qvalue"])
    # and its shift is in the values the loss reads
    shifted = _losses_and_grads(_loss("td3"), td)[0]["loss_actor"]
    assert not torch.allclose(got["loss_actor"], shifted)


class ShiftedNormalizer(RunningNormalizer):
    """A user's normaliser with its own ``forward``: a critic holding it keeps TorchRL's call."""

    def forward(self, x):
        return super().forward(x) + 0.5


def test_a_critic_with_its_own_normaliser_keeps_torchrls_call():
    loss = _loss("td3")
    td = _batch()
    baseline = _losses_and_grads(loss, td)[0]["loss_qvalue"]
    shifted = _loss("td3", goal_normalizer_cls=ShiftedNormalizer)
    got, _ = _losses_and_grads(shifted, td)
    want, _ = _losses_and_grads(_with_torchrls_vmap(shifted), td)
    torch.testing.assert_close(got["loss_qvalue"], want["loss_qvalue"])
    assert not torch.allclose(got["loss_qvalue"], baseline)


def test_a_hooked_critic_runs_its_hook():
    loss = _loss("td3")
    calls = []
    loss(_batch())
    # a hook added once the loss is built runs on the loss's next calls of its Q heads
    loss.qvalue_network.module.mlp.register_forward_hook(lambda *args: calls.append(1))
    loss(_batch())
    assert calls


def test_forward_stacked_is_forward_per_head():
    normalizer = GoalObservationNormalizer(OBS, GOAL)
    normalizer.update(_batch(200, seed=2))
    heads = [GoalConditionedCriticNet(normalizer, ACT, hidden_sizes=(16, 16)) for _ in range(3)]
    params = torch.stack([TensorDict.from_module(h) for h in heads])
    g = torch.Generator().manual_seed(3)
    obs, goal, act = (torch.randn(4, 7, d, generator=g) * 3 for d in (OBS, GOAL, ACT))
    want = torch.stack([h(obs, goal, act) for h in heads])
    shared = heads[0].forward_stacked(params, obs, goal, act, per_head_inputs=False)
    per_head = heads[0].forward_stacked(
        params, *(x.expand(3, *x.shape) for x in (obs, goal, act)), per_head_inputs=True
    )
    assert shared.shape == per_head.shape == (3, 4, 7, 1)
    torch.testing.assert_close(shared, want)
    torch.testing.assert_close(per_head, want)


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_the_critics_learn_the_squared_td_error_as_ddpgs_does(kind):
    # TorchRL's TD3Loss and SACLoss default to smooth_l1; the HER losses train the critics on
    # the squared error, as HERDDPGLoss does, unless told otherwise
    def q_loss(loss_function=None):
        loss = _loss(kind)
        if loss_function is not None:
            loss.loss_function = loss_function
        torch.manual_seed(1)  # the same target noise / sampled actions
        td = _batch()
        return loss.loss_function, loss(td)["loss_qvalue"], td["td_error"]

    default, value, td_error = q_loss()
    assert default == "l2"
    assert torch.equal(value, q_loss("l2")[1])
    assert td_error.max() > 1.0  # errors where the squared error and Huber's part ways
    assert value > q_loss("smooth_l1")[1]
