"""Tests of CurriculumGoalTransform (DESIGN 4.7, paper Sect. 3.2 / Eq. 7)."""

from __future__ import annotations

import io

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import Compose, ParallelEnv, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.tree import DecisionTree

EP_LEN = 4
STEP = 0.1


# ----------------------------------------------------------------------------- helpers
GRID_LOW = -1.05  # cells of 0.1 centred on multiples of 0.05: no boundary at the test goals
GRID_CELL = 0.1


def hand_tree(x_turn, input_dim: int = 2) -> DecisionTree:
    """A hand-made tree per track: ``if x_cell < cell(x_turn): +x else +y``."""
    thresholds = torch.floor((torch.as_tensor(x_turn, dtype=torch.float64) - GRID_LOW) / GRID_CELL).long()
    k = thresholds.shape[0]
    return DecisionTree(
        feature=torch.zeros(k, 1, dtype=torch.long),
        comparison=torch.zeros(k, 1, dtype=torch.long),
        threshold=thresholds.unsqueeze(-1),
        left=torch.full((k, 1), -1),
        right=torch.full((k, 1), -2),
        leaf_action=torch.tensor([[0, 2]] * k),
        num_nodes=torch.ones(k, dtype=torch.long),
        input_dim=input_dim,
    )


def hand_policy(x_turn, grid_dim: int = 2, grid: GoalGrid | None = None) -> TreePolicy:
    """The real TreePolicy around :func:`hand_tree` (grid cells of 0.1 from -1.05)."""
    grid = GoalGrid([GRID_LOW] * grid_dim, GRID_CELL) if grid is None else grid
    return TreePolicy(hand_tree(x_turn, grid.dim), grid)


def fixed_critic(q: float, obs_dim: int = 4, goal_dim: int = 2):
    """The real actor/critic with the critic's last layer set to output ``q``."""
    actor, critic, _ = make_ddpg_actor_critic(obs_dim, goal_dim, goal_dim, hidden_sizes=(8,))
    last = critic.module.mlp[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.fill_(q)
    return actor, critic


def make_point_env(batch_size=(), goal_dim=2, seed=0):
    return PointGoalEnv(goal_dim, episode_length=EP_LEN, batch_size=batch_size, seed=seed)


def make_point_env_2d():
    # Module level: ParallelEnv spawns workers that import this factory.
    return PointGoalEnv(2, episode_length=EP_LEN, seed=1)


STARTS = torch.tensor([[0.0, 0.0], [-0.5, 0.2]])
TARGETS = torch.tensor([[0.25, 0.3], [-0.5, 0.2]])  # track 1 starts on its target


def make_transform(q=0.0, *, starts=STARTS, targets=TARGETS, x_turn=(0.2, 0.0), **kwargs):
    kwargs.setdefault("step", STEP)
    if kwargs.get("feedback", True):
        actor, critic = fixed_critic(q, goal_dim=starts.shape[1], obs_dim=2 * starts.shape[1])
    else:
        actor = critic = None
    grid_dim = kwargs.pop("grid_dim", starts.shape[1])
    tree = hand_policy(x_turn, grid_dim=grid_dim)
    return CurriculumGoalTransform(tree, starts, targets, actor=actor, critic=critic, **kwargs)


def curriculum_env(transform, batch_size=(), goal_dim=2, seed=0):
    env = TransformedEnv(make_point_env(batch_size, goal_dim, seed), transform)
    return env.train()


# ----------------------------------------------------------------------------- TorchRL checklist
def test_check_env_specs_single():
    t = make_transform(track_key="track")
    env = curriculum_env(t)
    check_env_specs(env)
    assert "env_desired_goal" in env.observation_spec.keys()
    assert env.observation_spec["env_desired_goal"] == env.base_env.observation_spec["desired_goal"]


def test_check_env_specs_batched_round_robin():
    t = make_transform(track_key="track")
    env = curriculum_env(t, batch_size=(3,))
    check_env_specs(env)
    t.episode_count.zero_()
    td = env.rollout(3 * EP_LEN, break_when_any_done=False)
    # Envs that reset together get consecutive tracks; episode i -> track i mod K.
    starts = td["track"][:, ::EP_LEN]  # [3 envs, 3 episodes]
    assert starts.T.reshape(-1).tolist() == [i % 2 for i in range(9)]
    # The track stays fixed during an episode.
    assert (td["track"] == starts.repeat_interleave(EP_LEN, dim=1)).all()


def test_serial_env_outside():
    t = make_transform(track_key="track")
    env = TransformedEnv(SerialEnv(2, make_point_env_2d), t).train()
    check_env_specs(env)
    td = env.rollout(2 * EP_LEN, break_when_any_done=False)
    assert td.batch_size == (2, 2 * EP_LEN)
    _assert_reward_against_goal(td)


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_parallel_env_outside():
    t = make_transform(track_key="track")
    env = TransformedEnv(ParallelEnv(2, make_point_env_2d, mp_start_method="spawn"), t).train()
    try:
        check_env_specs(env)
        t.episode_count.zero_()
        t.current.copy_(t.starts)
        t.track_done.copy_(torch.tensor([False, True]))
        td = env.rollout(EP_LEN, break_when_any_done=False)
        # env 0 -> track 0 (+x step from the start), env 1 -> track 1 (done: env's own goal).
        torch.testing.assert_close(td["desired_goal"][0, 0], torch.tensor([STEP, 0.0]))
        torch.testing.assert_close(td["desired_goal"][1], td["env_desired_goal"][1])
        _assert_reward_against_goal(td)
    finally:
        env.close()


def test_inside_compose():
    t = make_transform()
    env = TransformedEnv(make_point_env((2,)), Compose(StepCounter(), t)).train()
    check_env_specs(env)
    td = env.rollout(EP_LEN)
    assert "step_count" in td.keys()
    assert not torch.equal(td["desired_goal"], td["env_desired_goal"])


def _assert_reward_against_goal(td):
    reward_fn = SparseGoalReward(0.05)
    nu = td["desired_goal"]
    torch.testing.assert_close(td["next", "desired_goal"], nu)
    ag = td["next", "achieved_goal"]
    torch.testing.assert_close(td["next", "reward"], reward_fn(ag, nu).unsqueeze(-1))
    torch.testing.assert_close(td["next", "is_success"], reward_fn.success(ag, nu).float())


def test_rollout_reward_and_success_recomputed():
    t = make_transform(q=0.0, starts=torch.tensor([[0.0, 0.0]] * 2), targets=torch.tensor([[0.3, 0.3]] * 2))
    # Env starts near the origin so the curriculum goal is reachable within an episode.
    base = PointGoalEnv(2, episode_length=EP_LEN, start_low=0.0, start_high=0.05, batch_size=(2,), seed=0)
    env = TransformedEnv(base, t).train()
    td = env.rollout(EP_LEN)
    # Fixed goal for the whole episode, equal to the curriculum goal p + step * (+x).
    assert (td["desired_goal"] == td["desired_goal"][:, :1]).all()
    # track 0 goes +x, track 1 (x_turn=0) +y
    torch.testing.assert_close(td["desired_goal"][:, 0], torch.tensor([[STEP, 0.0], [0.0, STEP]]))
    # The env's own goal is kept, and it is not the curriculum goal.
    assert (td["env_desired_goal"] != td["desired_goal"]).any()
    _assert_reward_against_goal(td)
    # Drive the point onto the curriculum goal: the reward becomes 0 and success 1.
    td0 = env.reset()
    nu = td0["desired_goal"]
    start = td0["achieved_goal"]
    action = ((nu - start) / env.base_env.max_step).clamp(-1, 1)
    for _ in range(EP_LEN - 1):
        td0["action"] = action
        td0 = env.step(td0)
        pos = td0["next", "achieved_goal"]
        action = ((nu - pos) / env.base_env.max_step).clamp(-1, 1)
        td0 = td0["next"]
    reached = (td0["achieved_goal"] - nu).norm(dim=-1) <= 0.05
    assert reached.any()
    assert (td0["is_success"] == reached.float()).all()


def test_custom_reward_fn_and_keys():
    # A dense reward without .success: success falls back to distance <= threshold.
    def dense(ag, g):
        return -(ag - g).norm(dim=-1)

    t = make_transform(reward_fn=dense, threshold=0.3, env_goal_key=("curriculum", "env_goal"))
    env = curriculum_env(t, batch_size=(2,))
    check_env_specs(env)
    td = env.rollout(EP_LEN)
    ag, nu = td["next", "achieved_goal"], td["desired_goal"]
    torch.testing.assert_close(td["next", "reward"], dense(ag, nu).unsqueeze(-1))
    torch.testing.assert_close(td["next", "is_success"], ((ag - nu).norm(dim=-1) <= 0.3).float())
    assert ("curriculum", "env_goal") in td.keys(True)


def test_env_keeps_its_own_goal_during_steps():
    # PointGoalEnv reads desired_goal from its input: the transform hands it its own goal back.
    t = make_transform()
    env = curriculum_env(t, batch_size=(2,))
    td = env.rollout(EP_LEN)
    assert (td["next", "env_desired_goal"] == td["env_desired_goal"][:, :1]).all()
    torch.testing.assert_close(env.base_env._goal, td["next", "env_desired_goal"][:, -1])


def test_collector():
    actor, critic = fixed_critic(0.0)
    t = CurriculumGoalTransform(hand_policy((0.2, 0.0)), STARTS, TARGETS, actor=actor, critic=critic, step=STEP)
    env = curriculum_env(t, batch_size=(2,))
    collector = Collector(
        env,
        actor,
        frames_per_batch=2 * 2 * EP_LEN,
        total_frames=2 * 2 * 2 * EP_LEN,
        auto_register_policy_transforms=False,
    )
    batches = [b.clone() for b in collector]
    collector.shutdown()
    issued = t.pop_issued_goals()
    assert len(batches) == 2
    for batch in batches:
        assert batch.batch_size == (2, 2 * EP_LEN)
        _assert_reward_against_goal(batch)
    # Each episode's goal in the batches is a goal the transform issued.
    data = torch.cat(batches, 1)
    first_goals = data["desired_goal"][:, ::EP_LEN].reshape(-1, 2)
    issued_set = {tuple(g) for g in issued["goal"].tolist()}
    assert all(tuple(g) in issued_set for g in first_goals.tolist())


# ----------------------------------------------------------------------------- curriculum arithmetic
@pytest.mark.parametrize("q", [0.0, -10.0, -25.0, -49.0, -80.0, 3.0])
def test_step_scaled_by_feedback(q):
    t = make_transform(q=q, gamma=0.98)
    env = curriculum_env(t)
    td = env.reset()  # episode 0 -> track 0, p = (0, 0), tree says +x
    factor = 1.0 + min(max(q / 50.0, -1.0), 0.0)
    expected = torch.tensor([STEP * factor, 0.0])
    torch.testing.assert_close(td["desired_goal"], expected)
    torch.testing.assert_close(t.current[0], expected)
    torch.testing.assert_close(t.last_q[0], torch.tensor(q))
    issued = t.pop_issued_goals()
    assert issued["track"].tolist() == [0]
    torch.testing.assert_close(issued["factor"], torch.tensor([factor]))


def test_eq7_literal_and_constant_c():
    # q_scale=1: Q' = clip(Q, -1, 0); c=-1 gives factor 1 + Q'.
    t = make_transform(q=-0.25, q_scale=1.0)
    torch.testing.assert_close(curriculum_env(t).reset()["desired_goal"], torch.tensor([0.075, 0.0]))
    t = make_transform(q=-3.0, q_scale=1.0)  # saturates: the goal stays at p
    torch.testing.assert_close(curriculum_env(t).reset()["desired_goal"], torch.tensor([0.0, 0.0]))
    t = make_transform(q=-0.25, q_scale=1.0, c=1.0)  # |1 - (-0.25)| = 1.25
    torch.testing.assert_close(curriculum_env(t).reset()["desired_goal"], torch.tensor([0.125, 0.0]))


def test_feedback_off_ignores_critic():
    t = make_transform(feedback=False)
    assert t.actor is None and t.critic is None
    env = curriculum_env(t)
    torch.testing.assert_close(env.reset()["desired_goal"], torch.tensor([STEP, 0.0]))
    issued = t.pop_issued_goals()
    assert torch.isnan(issued["q"]).all() and (issued["factor"] == 1).all()


def test_critic_sees_reset_observation_and_kappa():
    actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
    normalizer.update(
        TensorDict(
            observation=torch.randn(64, 4),
            desired_goal=torch.randn(64, 2),
            achieved_goal=torch.randn(64, 2),
            batch_size=[64],
        )
    )
    t = CurriculumGoalTransform(
        hand_policy((0.2, 0.0)), STARTS, TARGETS, actor=actor, critic=critic, step=STEP, q_scale=1e-3
    )
    env = curriculum_env(t)
    td = env.reset()
    kappa = torch.tensor([STEP, 0.0])
    ref = TensorDict(observation=td["observation"], desired_goal=kappa)
    with torch.no_grad():
        q = critic(actor(ref))["state_action_value"].squeeze(-1)
    torch.testing.assert_close(t.last_q[0], q)
    factor = 1 + (q / 1e-3).clamp(-1, 0)
    torch.testing.assert_close(td["desired_goal"], kappa * factor)


def test_curriculum_walk_clip_and_handover():
    # Track 0: (0,0) -> (0.25, 0.3); tree: +x until x >= 0.2, then +y.
    t = make_transform(q=0.0, targets=torch.tensor([[0.25, 0.3], [-0.5, 0.2]]))
    env = curriculum_env(t)
    goals, env_goals = [], []
    for _ in range(12):
        td = env.reset()
        goals.append(td["desired_goal"])
        env_goals.append(td["env_desired_goal"])
    track0 = torch.stack(goals[0::2])
    expected = torch.tensor([[0.1, 0.0], [0.2, 0.0], [0.2, 0.1], [0.2, 0.2], [0.2, 0.3]])
    torch.testing.assert_close(track0[:5], expected)  # 0.3 is the box edge in y (no overshoot)
    # y is clipped at the target's 0.3, x stays 0.2: 0.05 from the target -> done (eps = 0.05).
    assert t.track_done[0]
    torch.testing.assert_close(track0[5], env_goals[10])  # hand-over: the env's own goal
    # Track 1 starts on its target: all its episodes use the env's goal.
    for k in range(1, 12, 2):
        torch.testing.assert_close(goals[k], env_goals[k])
    issued = t.pop_issued_goals()
    assert issued["handover"].tolist() == [False, True] * 5 + [True, True]
    assert issued["episode"].tolist() == list(range(12))
    assert t.track_episodes.tolist() == [6, 6]


@pytest.mark.parametrize("handover, episodes", [("cell", 5), ("distance", 6)])
def test_handover_rule(handover, episodes):
    # Walk (0.1, 0), (0.2, 0), (0.2, 0.1), (0.2, 0.2), (0.2, 0.3), (0.2, 0.34 clipped) towards
    # (0.24, 0.34). The fifth point lies in the target's 0.1 m grid cell but 0.057 from it:
    # the cell rule hands over there, the distance rule one step later.
    t = make_transform(q=0.0, targets=torch.tensor([[0.24, 0.34], [-0.5, 0.2]]), handover=handover)
    env = curriculum_env(t)
    own_episodes = 0
    while not t.track_done[0]:
        env.reset()  # track 0
        env.reset()  # track 1 (starts on its target)
        own_episodes += 1
        assert own_episodes <= 6
    assert own_episodes == episodes
    in_cell = (t.tree_policy.grid.to_cell(t.current[0]) == t.tree_policy.grid.to_cell(t.targets[0])).all()
    assert bool(in_cell)


def test_handover_rule_is_validated():
    with pytest.raises(ValueError, match="handover"):
        make_transform(handover="nearby")


def test_box_clip():
    # Tree keeps pushing +x past the target x: the goal is clipped to the start-target box.
    t = make_transform(q=0.0, starts=torch.tensor([[0.0, 0.0]]), targets=torch.tensor([[0.15, -0.5]]), x_turn=(10.0,))
    env = curriculum_env(t)
    g = [env.reset()["desired_goal"] for _ in range(3)]
    torch.testing.assert_close(torch.stack(g), torch.tensor([[0.1, 0.0], [0.15, 0.0], [0.15, 0.0]]))


def test_recursive_goals_mean():
    # n=3 from p=(0.1, 0): g1=(0.2,0); tree turns at 0.2: g2=(0.2,0.1), g3=(0.2,0.2).
    t = make_transform(
        q=0.0, n_recursive=3, starts=torch.tensor([[0.1, 0.0]]), targets=torch.tensor([[0.5, 0.5]]), x_turn=(0.2,)
    )
    env = curriculum_env(t)
    torch.testing.assert_close(env.reset()["desired_goal"], torch.tensor([0.2, 0.1]))
    # With feedback the mean is scaled as a whole: factor 0.5 halves the move from p.
    t = make_transform(
        q=-25.0, n_recursive=3, starts=torch.tensor([[0.1, 0.0]]), targets=torch.tensor([[0.5, 0.5]]), x_turn=(0.2,)
    )
    torch.testing.assert_close(curriculum_env(t).reset()["desired_goal"], torch.tensor([0.15, 0.05]))


def test_goal_with_more_dims_than_grid():
    # 3-D goals, 2-D grid (FetchPush-like): z comes from the track's target.
    starts = torch.tensor([[0.0, 0.0, 0.1], [0.1, 0.1, 0.2]])
    targets = torch.tensor([[0.5, 0.5, 0.42], [0.6, 0.6, 0.42]])
    t = make_transform(q=0.0, starts=starts, targets=targets, x_turn=(1.0, 1.0), grid_dim=2)
    env = curriculum_env(t, batch_size=(2,), goal_dim=3)
    check_env_specs(env)
    t.episode_count.zero_()
    t.current.copy_(t.starts)
    t.current[:, 2] = t.targets[:, 2]
    td = env.reset()
    torch.testing.assert_close(td["desired_goal"], torch.tensor([[0.1, 0.0, 0.42], [0.2, 0.1, 0.42]]))


def test_fetch_push_3d_goal_2d_grid():
    pytest.importorskip("gymnasium_robotics")
    from torchrl_herdt.envs.fetch import FETCH_TASKS, make_fetch_env

    info = FETCH_TASKS["FetchPush"]
    env = make_fetch_env("FetchPush", seed=0)
    td0 = env.reset()
    start, target = td0["achieved_goal"], td0["desired_goal"]
    tree = hand_policy((10.0, 10.0), grid=GoalGrid.authors_preset(info.grid_dims))  # always +x
    actor, critic, _ = make_ddpg_actor_critic(td0["observation"].shape[-1], 3, 4, hidden_sizes=(8,))
    with torch.no_grad():
        critic.module.mlp[-1].weight.zero_()
        critic.module.mlp[-1].bias.fill_(0.0)
    starts = torch.stack([start, start])
    targets = torch.stack([target, target + torch.tensor([0.1, 0.0, 0.0])])
    t = CurriculumGoalTransform(
        tree, starts, targets, actor=actor, critic=critic, step=info.curriculum_step, threshold=info.threshold
    )
    env = env.append_transform(t)  # a TransformedEnv around the Fetch env
    env.train()
    check_env_specs(env)
    t.episode_count.zero_()
    t.current.copy_(t.starts)
    t.current[:, 2] = t.targets[:, 2]
    td = env.rollout(3)
    nu = td["desired_goal"][0]
    # +x by one step (clipped to the start-target box), y kept, z from the target.
    x = torch.minimum(start[0] + info.curriculum_step, torch.maximum(start[0], target[0]))
    torch.testing.assert_close(nu, torch.stack([x, start[1], target[2]]))
    _assert_reward_against_goal(td)
    # The simulator keeps its own goal for the episode.
    assert (td["next", "env_desired_goal"] == td["env_desired_goal"][:1]).all()
    assert not torch.equal(td["env_desired_goal"][0], nu)


def test_one_shared_tree_for_all_tracks():
    policy = TreePolicy(hand_tree([0.2]), GoalGrid([GRID_LOW] * 2, GRID_CELL))
    t = CurriculumGoalTransform(policy, STARTS, torch.tensor([[0.5, 0.5], [0.5, 0.5]]), step=STEP, feedback=False)
    env = curriculum_env(t, batch_size=(2,))
    torch.testing.assert_close(env.reset()["desired_goal"], torch.tensor([[0.1, 0.0], [-0.4, 0.2]]))


def test_more_resets_than_tracks_chain_within_one_reset():
    # 4 envs, 2 tracks: the second episode of each track starts where its first ended.
    starts = torch.zeros(2, 2)
    targets = torch.tensor([[0.9, 0.0], [0.9, 0.0]])
    t = make_transform(q=0.0, starts=starts, targets=targets, x_turn=(1.0, 1.0), track_key="track")
    env = curriculum_env(t, batch_size=(4,))
    td = env.reset()
    assert td["track"].tolist() == [0, 1, 0, 1]
    torch.testing.assert_close(td["desired_goal"][:, 0], torch.tensor([0.1, 0.1, 0.2, 0.2]))


def test_partial_reset_assigns_next_track_only_to_resetting_envs():
    t = make_transform(
        q=0.0,
        track_key="track",
        targets=torch.tensor([[0.9, 0.9], [0.9, 0.9]]),
        starts=torch.zeros(2, 2),
        x_turn=(1.0, 1.0),
    )
    env = curriculum_env(t, batch_size=(3,))
    td = env.reset()  # tracks 0, 1, 0
    before = td["desired_goal"].clone()
    td["_reset"] = torch.tensor([[False], [True], [False]])
    td = env.reset(td)
    assert td["track"].tolist() == [0, 1, 0]  # episode 3 -> track 1
    torch.testing.assert_close(td["desired_goal"][[0, 2]], before[[0, 2]])
    torch.testing.assert_close(td["desired_goal"][1], torch.tensor([0.2, 0.0]))
    assert int(t.episode_count) == 4


def test_issued_goals_log():
    t = make_transform()
    env = curriculum_env(t, batch_size=(2,))
    env.reset()
    env.reset()
    log = t.pop_issued_goals()
    assert log.batch_size == (4,)
    assert log["track"].tolist() == [0, 1, 0, 1]
    torch.testing.assert_close(log["goal"][-2:], t.last_goal)
    assert t.pop_issued_goals().batch_size == (0,)


# ----------------------------------------------------------------------------- frozen, resume
def test_frozen_passes_through():
    t = make_transform(track_key="track", frozen=True)
    env = TransformedEnv(make_point_env((2,)), t)
    td = env.rollout(EP_LEN)
    ref = make_point_env((2,)).reset()  # same seed: the env's own first goals
    torch.testing.assert_close(td["desired_goal"], td["env_desired_goal"])
    torch.testing.assert_close(td["desired_goal"][:, 0], ref["desired_goal"])
    assert (td["track"] == -1).all()
    assert int(t.episode_count) == 0 and torch.isnan(t.last_goal).all()
    # Env reward is untouched (the env's own goal and reward).
    env_reward = SparseGoalReward(0.05)(td["next", "achieved_goal"], td["env_desired_goal"])
    torch.testing.assert_close(td["next", "reward"], env_reward.unsqueeze(-1))
    # unfrozen it hands out curriculum goals, frozen again it passes through; train / eval
    # (which TorchRL sets when it attaches a transform) change nothing
    env.eval()
    td = t.unfreeze() and env.reset()
    assert not torch.equal(td["desired_goal"], td["env_desired_goal"]) and int(t.episode_count) == 2
    env.train()
    td = t.freeze() and env.reset()
    torch.testing.assert_close(td["desired_goal"], td["env_desired_goal"])
    assert int(t.episode_count) == 2 and "frozen=True" in repr(t)


def test_old_checkpoints_load_into_the_curriculum_module():
    t = make_transform()
    env = curriculum_env(t)
    env.reset()
    flat = {k.replace("curriculum.", "", 1): v for k, v in t.state_dict().items()}  # the old layout
    fresh = make_transform()
    fresh.load_state_dict(flat)
    assert int(fresh.episode_count) == 1 and torch.equal(fresh.current, t.current)


def test_state_dict_round_trip_continues_curriculum():
    def run(transform, n, seed):
        env = curriculum_env(transform, batch_size=(3,), seed=seed)
        return torch.stack([env.reset()["desired_goal"] for _ in range(n)])

    targets = torch.tensor([[0.25, 0.3], [0.3, 0.6]])
    starts = torch.tensor([[0.0, 0.0], [-0.2, 0.2]])
    t1 = make_transform(q=-10.0, starts=starts, targets=targets, x_turn=(0.2, 0.1))
    run(t1, 3, seed=0)
    buf = io.BytesIO()
    torch.save(t1.state_dict(), buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    t2 = make_transform(q=-10.0, starts=torch.zeros(2, 2), targets=torch.ones(2, 2), x_turn=(0.2, 0.1))
    t2.load_state_dict(state)
    assert int(t2.episode_count) == 9
    torch.testing.assert_close(t2.current, t1.current)
    a = run(t1, 4, seed=5)
    b = run(t2, 4, seed=5)
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(t1.current, t2.current)
    assert (t1.track_done == t2.track_done).all()


def test_repr_shows_parameters():
    r = repr(make_transform(step=0.015, n_recursive=2))
    for part in ("num_tracks=2", "step=0.015", "n_recursive=2", "q_scale=50", "feedback=True"):
        assert part in r


# ----------------------------------------------------------------------------- bad inputs
@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(step=0.0), "step"),
        (dict(step=-0.1), "step"),
        (dict(n_recursive=0), "n_recursive"),
        (dict(n_recursive=1.5), "n_recursive"),
        (dict(q_scale=0.0), "q_scale"),
        (dict(q_scale=-1.0), "q_scale"),
        (dict(gamma=1.0), "gamma"),
        (dict(threshold=0.0), "threshold"),
        (dict(env_goal_key="desired_goal"), "env_goal_key"),
    ],
)
def test_bad_hyperparameters(kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_transform(**kwargs)


def test_bad_tracks_and_trees():
    actor, critic = fixed_critic(0.0)
    with pytest.raises(ValueError, match=r"\[K, D\]"):
        CurriculumGoalTransform(
            hand_policy((0.2, 0.0)), torch.zeros(2, 2), torch.zeros(2, 3), actor=actor, critic=critic
        )
    with pytest.raises(ValueError, match="3 tracks"):
        CurriculumGoalTransform(
            hand_policy((0.2, 0.0, 0.1)), torch.zeros(2, 2), torch.zeros(2, 2), actor=actor, critic=critic
        )
    with pytest.raises(ValueError, match="grid"):
        CurriculumGoalTransform(
            hand_policy((0.2, 0.0), grid_dim=3), torch.zeros(2, 2), torch.zeros(2, 2), actor=actor, critic=critic
        )
    with pytest.raises(TypeError, match="TensorDictModule"):
        CurriculumGoalTransform(nn.Linear(2, 2), torch.zeros(2, 2), torch.zeros(2, 2), actor=actor, critic=critic)
    with pytest.raises(ValueError, match="actor and a critic"):
        CurriculumGoalTransform(hand_policy((0.2, 0.0)), STARTS, TARGETS, actor=actor, critic=None)


def test_env_that_does_not_fit():
    # Goal dimension mismatch: 3-D env, 2-D tracks.
    env = TransformedEnv(make_point_env(goal_dim=3), make_transform()).train()
    with pytest.raises(ValueError, match="3 dims"):
        env.reset()
    with pytest.raises(ValueError, match="3 dims"):
        env.observation_spec
    # Missing goal key.
    env = TransformedEnv(make_point_env(), make_transform(desired_goal_key="goal")).train()
    with pytest.raises(KeyError, match="goal"):
        env.observation_spec
    with pytest.raises(KeyError, match="goal"):
        env.reset()
    # Critic/actor reading a key the env lacks (dimension fits, key does not).
    actor, critic, _ = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,), observation_key="obs")
    t = CurriculumGoalTransform(hand_policy((0.2, 0.0)), STARTS, TARGETS, actor=actor, critic=critic)
    with pytest.raises(KeyError, match="obs"):
        curriculum_env(t).reset()


class _ConstCritic(nn.Module):
    def __init__(self, value, shape):
        super().__init__()
        self.value, self.shape = value, shape

    def forward(self, observation, goal, action):
        return torch.full((observation.shape[0], *self.shape), self.value)


@pytest.mark.parametrize("value, shape, match", [(float("nan"), (1,), "NaN"), (0.0, (2,), "shape")])
def test_bad_critic_output(value, shape, match):
    actor, _ = fixed_critic(0.0)
    critic = TensorDictModule(
        _ConstCritic(value, shape), ["observation", "desired_goal", "action"], ["state_action_value"]
    )
    t = CurriculumGoalTransform(hand_policy((0.2, 0.0)), STARTS, TARGETS, actor=actor, critic=critic)
    with pytest.raises(ValueError, match=match):
        curriculum_env(t).reset()


def test_episode_anchor_applies_track_progress_from_the_episode_start():
    t = make_transform(q=-25.0, anchor="episode")  # factor |-1 - (-0.5)| = 0.5
    env = curriculum_env(t)
    for _ in range(6):
        td = env.reset()
        issued = t.pop_issued_goals()
        track = int(issued["track"][-1])
        if bool(t.track_done[track]) and not torch.isfinite(t.last_q[track]):
            continue  # hand-over: the env's own goal
        progress = t.current[track] - t.starts[track]
        torch.testing.assert_close(td["desired_goal"], td["achieved_goal"] + progress)
        # the log keeps the track's own point beside the goal it was moved to
        torch.testing.assert_close(issued["point"][-1], t.current[track])
        torch.testing.assert_close(issued["goal"][-1], td["desired_goal"].reshape(-1))
    track_anchor = make_transform(q=-25.0)
    env = curriculum_env(track_anchor)
    td = env.reset()
    torch.testing.assert_close(td["desired_goal"], track_anchor.current[0])
    issued = track_anchor.pop_issued_goals()
    torch.testing.assert_close(issued["point"], issued["goal"])
    with pytest.raises(ValueError, match="anchor"):
        make_transform(anchor="object")


@pytest.mark.parametrize("batch_size", [(), (3,)])
def test_env_without_success_gets_it_from_the_reward_function(batch_size):
    from torchrl.envs import ExcludeTransform

    def without_success(transform):
        return TransformedEnv(make_point_env(batch_size), Compose(ExcludeTransform("is_success"), transform))

    assert "is_success" not in without_success(StepCounter()).observation_spec.keys()
    env = without_success(make_transform()).train()
    check_env_specs(env)  # the key the transform writes is in its spec
    td = env.rollout(2 * EP_LEN, break_when_any_done=False)
    _assert_reward_against_goal(td)  # success against the curriculum goal
    assert td["next", "is_success"].dtype == torch.float32 and td["is_success"].shape == td["done"].shape[:-1]
    # frozen: against the env's own goal
    env.transform[-1].freeze()
    check_env_specs(env)
    td = env.rollout(EP_LEN)
    own = SparseGoalReward(0.05).success(td["next", "achieved_goal"], td["env_desired_goal"]).float()
    torch.testing.assert_close(td["next", "is_success"], own)
    # success_key=None: nothing added, nothing recomputed
    plain = without_success(make_transform(success_key=None)).train()
    check_env_specs(plain)
    assert "is_success" not in plain.rollout(EP_LEN).keys(True)
