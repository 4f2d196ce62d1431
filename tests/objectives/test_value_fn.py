"""The Q-values TD3 and SAC train, read back for HERDT's curriculum, and the normaliser
statistics every copy of their networks reads."""

from __future__ import annotations

import copy

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic, make_q_heads, make_sac_actor
from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.objectives import HERSACLoss, HERTD3Loss, LossQValue
from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.tree import DecisionTree


def _build(kind, **kwargs):
    actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
    heads = make_q_heads(critic, 2)
    if kind == "sac":
        actor = make_sac_actor(normalizer, 2, hidden_sizes=(16,))
        loss = HERSACLoss(actor, heads, **kwargs)
    else:
        loss = HERTD3Loss(actor, heads, **kwargs)
    loss.make_value_estimator(gamma=0.98)
    return loss, actor, heads, normalizer


def _batch(n=32, scale=1.0):
    g = torch.Generator().manual_seed(n)
    r = lambda *s: torch.randn(*s, generator=g) * scale + (scale - 1.0)  # noqa: E731
    return TensorDict(
        {
            "observation": r(n, 4),
            "desired_goal": r(n, 2),
            "achieved_goal": r(n, 2),
            "action": torch.rand(n, 2, generator=g) * 2 - 1,
            ("next", "observation"): r(n, 4),
            ("next", "desired_goal"): r(n, 2),
            ("next", "achieved_goal"): r(n, 2),
            ("next", "reward"): -torch.ones(n, 1),
            ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        },
        batch_size=[n],
    )


def _heads_min(actor, heads, td):
    """min_k Q_k(s, pi(s)) evaluated with the plain modules (which read the live normaliser)."""
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        td = actor(td.select("observation", "desired_goal"))
        return torch.stack([h(td.copy())["state_action_value"] for h in heads]).amin(0).squeeze(-1)


def _optimiser_step(loss):
    opt = torch.optim.Adam([p for p in loss.parameters() if p.requires_grad], lr=1e-2)
    out = loss(_batch())
    (out["loss_actor"] + out["loss_qvalue"]).backward()
    opt.step()


def _curriculum(**networks):
    z = torch.zeros(1, 1, dtype=torch.long)  # one single-leaf tree: always +x
    tree = DecisionTree(
        z, z, z, z - 1, z - 2, torch.zeros(1, 2, dtype=torch.long), torch.zeros(1, dtype=torch.long), input_dim=2
    )
    return CurriculumGoalTransform(
        TreePolicy(tree, GoalGrid([-1.0, -1.0], 0.1)),
        starts=torch.zeros(1, 2),
        targets=torch.tensor([[0.9, 0.0]]),
        step=0.1,
        **networks,
    )


def _feedback_q(transform, seed=0):
    """The Q the transform's feedback reads at a reset of a point env seeded with ``seed``."""
    env = TransformedEnv(PointGoalEnv(2, seed=seed), transform)
    env.set_seed(seed)
    env.reset()
    return transform.last_q.clone()


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_lossqvalue_is_the_min_over_the_heads(kind):
    torch.manual_seed(0)
    loss, actor, heads, _ = _build(kind)
    td = _batch(8)
    # untrained, the loss's copies hold the heads' own weights
    torch.testing.assert_close(LossQValue(loss)(td), _heads_min(actor, heads, td))
    assert LossQValue(loss).state_dict() == {}  # the loss is saved by itself, not through the adapter


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_curriculum_feedback_reads_the_parameters_the_loss_trains(kind):
    torch.manual_seed(0)
    loss, actor, heads, _ = _build(kind)
    trained = _curriculum(value_fn=LossQValue(loss))
    # the module handed to the loss, which trains copies of it; a frozen actor, so that only
    # the critic could move its Q
    stale = _curriculum(actor=copy.deepcopy(actor), critic=heads[0])
    states = {id(t): copy.deepcopy(t.state_dict()) for t in (trained, stale)}
    before = {id(t): _feedback_q(t) for t in (trained, stale)}
    assert torch.isfinite(before[id(trained)]).all()
    _optimiser_step(loss)
    after = {}
    for t in (trained, stale):
        t.load_state_dict(states[id(t)])  # the same track point, the same reset: only the weights differ
        after[id(t)] = _feedback_q(t)
    assert not torch.equal(after[id(trained)], before[id(trained)])
    assert torch.equal(after[id(stale)], before[id(stale)])


def test_value_fn_excludes_actor_and_critic():
    actor, critic, _ = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
    with pytest.raises(ValueError, match="either value_fn or actor"):
        _curriculum(actor=actor, critic=critic, value_fn=lambda td: td["observation"][..., 0])
    with pytest.raises(ValueError, match="or a value_fn"):
        _curriculum()


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_normalizer_update_reaches_the_loss_copies(kind):
    torch.manual_seed(0)
    loss, actor, heads, normalizer = _build(kind)
    td = _batch(8)
    q_before = LossQValue(loss)(td)
    normalizer.update(_batch(256, scale=3.0))
    q_after = LossQValue(loss)(td)
    assert not torch.allclose(q_before, q_after)
    # the loss's heads read exactly the statistics the live networks read
    torch.testing.assert_close(q_after, _heads_min(actor, heads, td))
    # and so do the target copies: one target per online buffer, the same storage
    live = normalizer.observation.loc
    targets = loss.target_qvalue_network_params.get(("module", "normalizer", "observation", "loc"))
    assert targets.data_ptr() == live.data_ptr() and torch.equal(targets[1], live)


def test_td3_target_reads_the_updated_statistics():
    torch.manual_seed(0)
    loss, actor, heads, normalizer = _build("td3", policy_noise=0.0)
    normalizer.update(_batch(256, scale=3.0))
    td = _batch(8)
    next_td = td["next"].select("observation", "desired_goal")
    expected = _heads_min(actor, heads, next_td)  # untrained: the targets hold the online weights
    torch.testing.assert_close(loss(td.clone())["next_state_value"], expected)


@pytest.mark.parametrize("kind", ["td3", "sac"])
def test_ties_survive_load_state_dict(kind):
    torch.manual_seed(0)
    loss, actor, heads, normalizer = _build(kind)
    normalizer.update(_batch(64, scale=2.0))
    saved = copy.deepcopy(loss.state_dict())
    normalizer.update(_batch(64, scale=5.0))
    loss.load_state_dict(saved)  # restores the statistics (through the actor's entries)
    key = next(k for k in saved if k.startswith("actor_network_params.") and k.endswith("normalizer.observation.loc"))
    torch.testing.assert_close(normalizer.observation.loc, saved[key])
    normalizer.update(_batch(64, scale=4.0))
    td = _batch(8)
    torch.testing.assert_close(LossQValue(loss)(td), _heads_min(actor, heads, td))


def test_td3_action_penalty_and_clipped_target():
    torch.manual_seed(0)
    loss, *_ = _build("td3", action_l2=0.0)
    penalised, *_ = _build("td3", action_l2=1.0)
    penalised.load_state_dict(loss.state_dict())
    td = _batch(16)
    plain_out, pen_out = loss(td.clone()), penalised(td.clone())
    torch.testing.assert_close(pen_out["loss_actor"], plain_out["loss_actor"] + pen_out["action_penalty"])
    low, high = loss.target_clip_range
    assert (low, high) == (pytest.approx(-50.0), 0.0)
    assert (plain_out["target_value"] <= high).all() and (plain_out["target_value"] >= low).all()


def test_nonfinite_loss_is_reported():
    loss, *_ = _build("td3")
    td = _batch(8)
    td["next", "reward"][0] = float("nan")
    loss(td)
    with pytest.raises(ValueError, match="non-finite"):
        loss.raise_if_nonfinite()
    loss.raise_if_nonfinite()  # read once
