import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.goals import SparseGoalReward


def _step(env, td, action):
    td = td.clone()
    td["action"] = torch.as_tensor(action, dtype=torch.float32).expand(env.action_spec.shape)
    return env.step(td)


@pytest.mark.parametrize("batch_size", [(), (4,), (2, 3)])
@pytest.mark.parametrize("goal_dim", [1, 2, 3])
def test_check_env_specs(batch_size, goal_dim):
    env = PointGoalEnv(goal_dim, batch_size=batch_size, seed=0)
    check_env_specs(env, seed=0)
    td = env.reset()
    assert td["observation"].shape == (*batch_size, 2 * goal_dim)
    assert td["achieved_goal"].shape == (*batch_size, goal_dim)
    assert td["desired_goal"].shape == (*batch_size, goal_dim)
    assert td["is_success"].shape == batch_size
    for key in ("observation", "achieved_goal", "desired_goal", "is_success"):
        assert td[key].dtype == torch.float32, key
    nxt = _step(env, td, 0.0)["next"]
    assert nxt["reward"].shape == (*batch_size, 1)
    for key in ("done", "terminated", "truncated"):
        assert nxt[key].shape == (*batch_size, 1) and nxt[key].dtype == torch.bool


def test_dynamics_clip_and_velocity():
    env = PointGoalEnv(2, max_step=0.1, start_low=0.95, start_high=0.95, goal_low=-1.0, goal_high=-1.0, seed=0)
    td = env.reset()
    torch.testing.assert_close(td["achieved_goal"], torch.tensor([0.95, 0.95]))
    torch.testing.assert_close(td["observation"][2:], torch.zeros(2))
    # Actions beyond [-1, 1] are clipped; the box clips the position.
    nxt = _step(env, td, [3.0, -0.5])["next"]
    torch.testing.assert_close(nxt["achieved_goal"], torch.tensor([1.0, 0.90]))
    torch.testing.assert_close(nxt["observation"][:2], nxt["achieved_goal"])
    torch.testing.assert_close(nxt["observation"][2:], torch.tensor([0.05, -0.05]))
    torch.testing.assert_close(nxt["desired_goal"], torch.tensor([-1.0, -1.0]))


def test_reward_and_success_match_sparse_goal_reward():
    env = PointGoalEnv(2, batch_size=(64,), threshold=0.2, max_step=0.5, seed=1)
    td = env.rollout(50)
    reward_fn = SparseGoalReward(0.2)
    nxt = td["next"]
    expected = reward_fn(nxt["achieved_goal"], nxt["desired_goal"]).unsqueeze(-1)
    torch.testing.assert_close(nxt["reward"], expected)
    torch.testing.assert_close(nxt["is_success"], reward_fn.success(nxt["achieved_goal"], nxt["desired_goal"]).float())
    # Both outcomes occur, so the check is not vacuous.
    assert (nxt["reward"] == 0).any() and (nxt["reward"] == -1).any()


def test_success_at_goal():
    env = PointGoalEnv(2, start_low=0.3, start_high=0.3, goal_low=0.33, goal_high=0.33, seed=0)
    td = env.reset()
    assert td["is_success"].item() == 1.0
    nxt = _step(env, td, [1.0, 1.0])["next"]  # moves to 0.35: still within 0.05 of 0.33
    assert nxt["reward"].item() == 0.0 and nxt["is_success"].item() == 1.0
    nxt = _step(env, nxt, [1.0, 1.0])["next"]  # 0.40: too far
    assert nxt["reward"].item() == -1.0 and nxt["is_success"].item() == 0.0


def test_truncation_at_episode_length():
    env = PointGoalEnv(2, batch_size=(3,), episode_length=7, seed=0)
    td = env.rollout(20, break_when_any_done=False)
    truncated = td["next", "truncated"].squeeze(-1)
    expected = torch.zeros(20, dtype=torch.bool)
    expected[[6, 13]] = True
    assert (truncated == expected).all()
    assert not td["next", "terminated"].any()
    assert (td["next", "done"] == td["next", "truncated"]).all()
    # rollout stops at the first truncation by default
    assert env.rollout(100).shape == (3, 7)


def test_partial_reset():
    env = PointGoalEnv(2, batch_size=(4,), episode_length=5, seed=0)
    td = env.reset()
    for _ in range(3):
        td = step_mdp(_step(env, td, [0.5, -0.5]))
    before = td.clone()
    mask = torch.tensor([True, False, True, False])
    td["_reset"] = mask.unsqueeze(-1)
    after = env.reset(td)
    for key in ("achieved_goal", "desired_goal", "observation"):
        torch.testing.assert_close(after[key][~mask], before[key][~mask])
        assert (after[key][mask] != before[key][mask]).any(-1).all(), key
    torch.testing.assert_close(after["observation"][mask, 2:], torch.zeros(2, 2))
    # The reset envs restart their episode; the others are two steps from truncation.
    td = _step(env, after, 0.0)
    assert not td["next", "truncated"].any()
    td = _step(env, step_mdp(td), 0.0)
    assert td["next", "truncated"].squeeze(-1).tolist() == [False, True, False, True]


def test_reward_uses_the_tensordict_goal():
    env = PointGoalEnv(2, start_low=0.0, start_high=0.0, seed=0)
    td = env.reset()
    td["desired_goal"] = torch.tensor([0.05, 0.0])  # e.g. rewritten by a curriculum
    nxt = _step(env, td, [1.0, 0.0])["next"]
    assert nxt["reward"].item() == 0.0 and nxt["is_success"].item() == 1.0
    torch.testing.assert_close(nxt["desired_goal"], torch.tensor([0.05, 0.0]))


def test_seeding_reproducible():
    def goals(env):
        return torch.stack([env.reset()["desired_goal"] for _ in range(3)])

    a = goals(PointGoalEnv(3, batch_size=(8,), seed=5))
    b = goals(PointGoalEnv(3, batch_size=(8,), seed=5))
    c = goals(PointGoalEnv(3, batch_size=(8,), seed=6))
    torch.testing.assert_close(a, b)
    assert not torch.equal(a, c)
    env = PointGoalEnv(3, batch_size=(8,), seed=6)
    env.set_seed(5)
    torch.testing.assert_close(goals(env), a)
    # Without a seed the env draws one from torch's global generator.
    torch.manual_seed(0)
    d = goals(PointGoalEnv(3, batch_size=(8,)))
    torch.manual_seed(0)
    torch.testing.assert_close(goals(PointGoalEnv(3, batch_size=(8,))), d)


def test_start_and_goal_regions():
    env = PointGoalEnv(
        2,
        batch_size=(2000,),
        start_low=(-1.0, -0.5),
        start_high=(-0.8, 0.5),
        goal_low=0.8,
        goal_high=1.0,
        seed=0,
    )
    td = env.reset()
    start, goal = td["achieved_goal"], td["desired_goal"]
    assert (start[:, 0] >= -1.0).all() and (start[:, 0] <= -0.8).all()
    assert (start[:, 1] >= -0.5).all() and (start[:, 1] <= 0.5).all()
    assert (goal >= 0.8).all() and (goal <= 1.0).all()
    # uniform draws fill the region
    assert start[:, 1].min() < -0.45 and start[:, 1].max() > 0.45
    assert goal.min() < 0.81 and goal.max() > 0.99
    assert (torch.linalg.vector_norm(goal - start, dim=-1) > 1.5).all()


def test_batched_matches_unbatched():
    batched = PointGoalEnv(2, batch_size=(5,), seed=0)
    single = PointGoalEnv(2, seed=0)
    td_b = batched.reset()
    td_s = single.reset()
    # Same state and actions give the same transition, env by env.
    actions = torch.rand(5, 2) * 2 - 1
    td_b["action"] = actions
    out_b = batched.step(td_b)["next"]
    for i in range(5):
        single._buffers["_position"] = td_b["achieved_goal"][i].clone()
        single._buffers["_goal"] = td_b["desired_goal"][i].clone()
        td_s = td_s.clone()
        td_s["desired_goal"] = td_b["desired_goal"][i]
        td_s["action"] = actions[i]
        out_s = single.step(td_s)["next"]
        for key in ("observation", "reward", "is_success"):
            torch.testing.assert_close(out_s[key], out_b[key][i])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"goal_dim": 0}, "goal_dim"),
        ({"goal_dim": 2.0}, "goal_dim"),
        ({"episode_length": 0}, "episode_length"),
        ({"max_step": 0.0}, "max_step"),
        ({"low": 1.0, "high": 1.0}, "low"),
        ({"threshold": -1.0}, "threshold"),
        ({"goal_low": (0.0, 0.0, 0.0)}, "goal_low"),
        ({"start_high": 2.0}, "start_high"),
        ({"goal_low": 0.5, "goal_high": 0.2}, "goal_low"),
        ({"start_low": float("nan")}, "start_low"),
    ],
)
def test_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PointGoalEnv(**kwargs)


def test_repr_and_buffers():
    env = PointGoalEnv(3, batch_size=(2,), episode_length=10, max_step=0.1, seed=0)
    text = repr(env)
    for part in (
        "PointGoalEnv(",
        "goal_dim=3",
        "episode_length=10",
        "max_step=0.1",
        "threshold=0.05",
        "batch_size=torch.Size([2])",
    ):
        assert part in text
    assert {"start_low", "start_high", "goal_low", "goal_high", "_position"} <= set(dict(env.named_buffers()))


def test_rollout_with_policy_module():
    env = PointGoalEnv(2, batch_size=(4,), seed=0)

    def to_goal(td: TensorDict) -> TensorDict:
        direction = td["desired_goal"] - td["achieved_goal"]
        return td.set("action", (direction / env.max_step).clamp(-1, 1))

    td = env.rollout(50, to_goal)
    # A greedy policy reaches every goal in the 2x2 box within 50 steps of 0.05*sqrt(2).
    assert (td["next", "is_success"][:, -1] == 1).all()
