"""Tests of Hindsight Goal Generation: the achieved-goal pool, the matching and HGGGoalTransform."""

from __future__ import annotations

import io
import itertools

import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from torchrl_herdt.data.hgg_pool import AchievedGoalPool
from torchrl_herdt.goals import detour_distance
from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.transforms.hgg import HGGGoalTransform, hgg_matching_cost, min_cost_matching

GAMMA = 0.98


def zero_value(observation, goal):
    return torch.zeros(goal.shape[0])


def line(start, end, steps=4):
    """A straight trajectory of achieved goals ``[steps + 1, G]``."""
    w = torch.linspace(0, 1, steps + 1).unsqueeze(-1)
    return (1 - w) * torch.as_tensor(start) + w * torch.as_tensor(end)


def far_env(batch=8, seed=0, episode_length=50):
    # starts in the lower-left corner, goals in the upper-right one: ~2.5 apart
    return PointGoalEnv(
        batch_size=(batch,),
        episode_length=episode_length,
        start_low=-1.0,
        start_high=-0.8,
        goal_low=0.8,
        goal_high=1.0,
        seed=seed,
    )


def go_to_goal(td):
    direction = td["desired_goal"] - td["achieved_goal"]
    return td.set("action", direction / direction.norm(dim=-1, keepdim=True).clamp_min(1e-6))


# ----------------------------------------------------------------------------- pool
def test_pool_keeps_moved_trajectories_fifo_and_at_most_pool_size():
    pool = AchievedGoalPool(3, min_move=0.01)
    moved = torch.stack([line([0.0, 0.0], [float(k), 0.0]) for k in range(1, 6)])  # ends at x = 1..5
    still = line([0.0, 0.0], [0.005, 0.0])[None]  # moved 5 mm: stays out
    obs = torch.arange(6.0).unsqueeze(-1).expand(6, 4)
    assert pool.extend(torch.cat([moved[:2], still]), obs[:3]) == 2
    assert len(pool) == 2
    assert pool.achieved_goals[:, -1, 0].tolist() == [1.0, 2.0]
    assert pool.initial_observations[:, 0].tolist() == [0.0, 1.0]
    pool.extend(moved[2:], obs[3:])
    # a FIFO of 3 after 5 moved trajectories holds the last three, oldest first
    assert len(pool) == 3
    assert pool.achieved_goals[:, -1, 0].tolist() == [3.0, 4.0, 5.0]
    assert pool.initial_observations[:, 0].tolist() == [3.0, 4.0, 5.0]
    # more than a pool in one call: only the newest survive, still in order
    pool.extend(moved.flip(0), obs[:5])
    assert pool.achieved_goals[:, -1, 0].tolist() == [3.0, 2.0, 1.0]
    assert int(pool.inserted) == 10


def test_pool_rejects_other_lengths_and_round_trips_state_dict():
    pool = AchievedGoalPool(4)
    pool.extend(torch.stack([line([0.0, 0.0], [1.0, 1.0])] * 3), torch.randn(3, 4))
    with pytest.raises(ValueError, match="same length"):
        pool.extend(line([0.0, 0.0], [1.0, 1.0], steps=2)[None], torch.randn(1, 4))
    buffer = io.BytesIO()
    torch.save(pool.state_dict(), buffer)
    buffer.seek(0)
    fresh = AchievedGoalPool(4)
    fresh.load_state_dict(torch.load(buffer))
    assert len(fresh) == 3
    assert torch.equal(fresh.achieved_goals, pool.achieved_goals)
    assert torch.equal(fresh.initial_observations, pool.initial_observations)


def test_pool_filters_by_the_given_distance_and_euclidean_without_it():
    still_off_path = line([1.55, 0.75, 0.425], [1.55, 0.75, 0.425])  # never moves, 10 cm right of the detour
    still_on_path = line([1.2, 0.6, 0.425], [1.2, 0.6, 0.425])
    along = line([1.2, 0.6, 0.425], [1.25, 0.6, 0.425])  # 5 cm along the detour's lower leg
    nudged = line([1.3, 0.6, 0.425], [1.305, 0.6, 0.425])  # 5 mm
    trajectories = torch.stack([still_off_path, still_on_path, along, nudged])
    obs = torch.arange(4.0).unsqueeze(-1).expand(4, 2)
    euclidean = AchievedGoalPool(10)
    assert euclidean.extend(trajectories, obs) == 1
    assert euclidean.initial_observations[:, 0].tolist() == [2.0]
    # around the box: a goal off the path is twice its distance to it from itself, so the
    # resting object 10 cm off it passes the authors' 1 cm test too
    detour = AchievedGoalPool(10, distance=detour_distance)
    assert detour.extend(trajectories, obs) == 2
    assert detour.initial_observations[:, 0].tolist() == [0.0, 2.0]
    # any distance: 4 cm each way is 5.7 cm apart, 8 cm in L1
    diagonal = line([0.0, 0.0, 0.0], [0.04, 0.04, 0.0])[None]
    manhattan = AchievedGoalPool(10, min_move=0.06, distance=lambda a, b: (a - b).abs().sum(-1))
    assert manhattan.extend(diagonal, obs[:1]) == 1
    assert AchievedGoalPool(10, min_move=0.06).extend(diagonal, obs[:1]) == 0
    with pytest.raises(ValueError, match=r"one distance per trajectory, \[4\]"):
        AchievedGoalPool(10, distance=lambda a, b: (a - b).norm()).extend(trajectories, obs)
    with pytest.raises(TypeError, match="distance must be callable"):
        AchievedGoalPool(10, distance=0.01)


def test_pool_without_a_distance_keeps_todays_euclidean_filter():
    gen = torch.Generator().manual_seed(3)
    trajectories = torch.randn(64, 6, 3, generator=gen) * 0.01  # moves of about 1 cm: both sides of min_move
    obs = torch.randn(64, 5, generator=gen)
    pool = AchievedGoalPool(100)
    entered = pool.extend(trajectories, obs)
    moved = torch.linalg.vector_norm(trajectories[:, -1] - trajectories[:, 0], dim=-1) > 0.01
    assert 0 < entered == int(moved.sum()) < 64
    assert torch.equal(pool.achieved_goals, trajectories[moved])
    assert torch.equal(pool.initial_observations, obs[moved])
    # the distance is no state: a pool with one loads a pool without's state_dict, and back
    detour = AchievedGoalPool(100, distance=detour_distance)
    assert detour.state_dict().keys() == AchievedGoalPool(100).state_dict().keys()
    detour.load_state_dict(pool.state_dict())
    assert torch.equal(detour.achieved_goals, pool.achieved_goals)
    assert "distance=euclidean" in repr(pool) and "distance=detour_distance" in repr(detour)


# ----------------------------------------------------------------------------- matching
@pytest.mark.parametrize("p, n", [(5, 3), (3, 3), (2, 4)])
def test_matching_reaches_the_brute_force_optimum(p, n):
    gen = torch.Generator().manual_seed(p * 10 + n)
    for _ in range(20):
        cost = torch.rand(p, n, generator=gen, dtype=torch.float64)
        matched = min_cost_matching(cost)
        k = min(p, n)
        assert (matched >= 0).sum() == k
        used = matched[matched >= 0]
        assert used.unique().numel() == k  # one episode per trajectory
        total = cost[used, (matched >= 0).nonzero().squeeze(-1)].sum()
        # every injective assignment of k episodes to k distinct trajectories
        best = min(
            sum(cost[i, j].item() for i, j in zip(rows, cols))
            for cols in itertools.combinations(range(n), k)
            for rows in itertools.permutations(range(p), k)
        )
        assert total.item() == pytest.approx(best, abs=1e-12)


def test_cost_matches_a_hand_computation():
    # one trajectory (0,0) -> (1,0) -> (2,0); V = -1, -5, -10; one episode
    achieved = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]])
    values = torch.tensor([[-1.0, -5.0, -10.0]])
    a0, g = torch.tensor([[0.0, 1.0]]), torch.tensor([[3.0, 0.0]])
    scale = 5.0 / 2.0 / (1 - GAMMA)  # L / max_dis / (1 - gamma) = 125
    cost, step = hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=scale)
    per_step = [3.0 + 1 / scale, 2.0 + 5 / scale, 1.0 + 10 / scale]  # 3.008, 2.04, 1.08
    assert step.item() == 2
    assert cost.item() == pytest.approx(min(per_step) + 3.0 * 1.0)
    # with a steeper V the earlier point wins
    cost, step = hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=0.1)
    assert step.item() == 0
    assert cost.item() == pytest.approx(3.0 + 1 / 0.1 + 3.0)


def test_plan_uses_clipped_value_and_matches_like_brute_force():
    t = HGGGoalTransform(2.0, value_fn=lambda obs, goal: -1000.0 * goal[:, 0], pool_size=5, noise=0.0, seed=0)
    torch.manual_seed(1)
    trajectories = torch.stack([line(torch.rand(2), torch.rand(2) + 1.0) for _ in range(5)])
    t.pool.extend(trajectories, torch.randn(5, 4))
    a0, g = torch.rand(3, 2), torch.rand(3, 2) + 1.0
    goals = t.plan(a0, g)
    values = (-1000.0 * trajectories[..., 0]).clamp(-1 / (1 - GAMMA), 0)
    cost, step = hgg_matching_cost(trajectories, values, a0, g, c=3.0, value_scale=t.value_scale)
    best = min(sum(cost[i, j].item() for j, i in enumerate(rows)) for rows in itertools.permutations(range(5), 3))
    traj = t.planned_trajectory
    assert sum(cost[traj[j], j].item() for j in range(3)) == pytest.approx(best)
    assert torch.equal(goals, trajectories[traj, step[traj, torch.arange(3)]])


def test_cost_measures_the_initial_term_by_the_given_distance_and_the_min_over_t_euclidean():
    # a trajectory along the detour's lower leg; the episode starts straight across the box, on
    # its upper leg: 0.3 apart through the box, 0.25 + 0.3 + 0.25 around its right end
    achieved = line([1.2, 0.6, 0.425], [1.3, 0.6, 0.425], steps=2)[None].double()
    values = torch.zeros(1, 3, dtype=torch.float64)
    a0 = torch.tensor([[1.2, 0.9, 0.425]], dtype=torch.float64)
    g = torch.tensor([[1.3, 0.9, 0.425]], dtype=torch.float64)  # 0.3 from the last step (0.6 around)
    cost, step = hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=1.0, distance=detour_distance)
    assert step.item() == 2
    assert cost.item() == pytest.approx(0.3 + 3.0 * 0.8)
    euclidean, euclidean_step = hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=1.0)
    assert euclidean.item() == pytest.approx(0.3 + 3.0 * 0.3) and torch.equal(step, euclidean_step)
    with pytest.raises(ValueError, match="must broadcast"):
        hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=1.0, distance=lambda a, b: (a - b).sum())


def test_cost_without_a_distance_is_todays_euclidean_cost():
    gen = torch.Generator().manual_seed(4)
    achieved, values = torch.rand(7, 5, 3, generator=gen), -torch.rand(7, 5, generator=gen) * 50
    a0, g = torch.rand(4, 3, generator=gen), torch.rand(4, 3, generator=gen)
    cost, step = hgg_matching_cost(achieved, values, a0, g, c=3.0, value_scale=2.5)
    mode = "donot_use_mm_for_euclid_dist"
    res = torch.cdist(achieved, g.expand(7, 4, 3), compute_mode=mode) - (values / 2.5).unsqueeze(-1)
    best, expected_step = res.min(dim=1)
    assert torch.equal(cost, best + 3.0 * torch.cdist(achieved[:, 0], a0, compute_mode=mode))
    assert torch.equal(step, expected_step)


def test_plan_matches_the_trajectory_whose_start_is_nearest_around_the_box():
    # the episode starts on the detour's lower leg; trajectory 0 starts straight across the box
    # (0.3 away, 0.8 around it), trajectory 1 further along the lower leg (0.4 either way); both
    # pass 0.15 from the goal, so the initial-state term decides
    a0, g = torch.tensor([[1.2, 0.6, 0.425]]), torch.tensor([[1.0, 0.75, 0.425]])
    pool = torch.stack([line([1.2, 0.9, 0.425], [1.0, 0.9, 0.425]), line([0.8, 0.6, 0.425], [1.0, 0.6, 0.425])])
    planned = {}
    for name, distance in (("euclidean", None), ("detour", detour_distance)):
        t = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=2, noise=0.0, seed=0, distance=distance)
        assert t.pool.extend(pool, torch.zeros(2, 4)) == 2
        planned[name] = (t.plan(a0, g), t.planned_trajectory.tolist())
    assert planned["euclidean"][1] == [0] and planned["detour"][1] == [1]
    assert torch.equal(planned["detour"][0], torch.tensor([[1.0, 0.6, 0.425]]))


def test_the_distance_reaches_the_pool_shows_in_the_repr_and_stays_out_of_the_state_dict():
    t = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=5, noise=0.0, seed=0, distance=detour_distance)
    plain = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=5, noise=0.0, seed=0)
    assert t.distance is t.pool.distance is detour_distance
    assert plain.distance is None and plain.pool.distance is None
    assert "distance=detour_distance, max_dis" in repr(t) and "distance=euclidean, max_dis" in repr(plain)
    # a pool of the caller's keeps its own distance, and the repr says so
    mixed = HGGGoalTransform(2.0, pool=AchievedGoalPool(5), distance=detour_distance)
    assert mixed.pool.distance is None and "pool_distance=euclidean" in repr(mixed)
    # checkpoints: the same keys, a state of one continues in the other
    t.pool.extend(torch.stack([line([1.2, 0.6, 0.425], [1.3, 0.6, 0.425])] * 2), torch.zeros(2, 4))
    a0, g = torch.tensor([[1.2, 0.6, 0.425]]), torch.tensor([[1.3, 0.9, 0.425]])
    t.plan(a0, g)
    assert t.state_dict().keys() == plain.state_dict().keys()
    plain.load_state_dict(t.state_dict())
    assert torch.equal(plain.planned_goals, t.planned_goals)

    class ModuleDistance(torch.nn.Module):
        def forward(self, a, b):
            return detour_distance(a, b)

    held = HGGGoalTransform(2.0, distance=ModuleDistance())  # held by reference, not as a submodule
    assert held.state_dict().keys() == plain.state_dict().keys()
    assert not any(isinstance(m, ModuleDistance) for m in held.modules())
    with pytest.raises(TypeError, match="distance must be callable"):
        HGGGoalTransform(2.0, distance="detour")


# ----------------------------------------------------------------------------- plan
def test_planned_goals_move_towards_the_desired_goals_as_the_critic_reaches_further():
    env = far_env(batch=16)
    # straight runs from the start corner towards the goals: the achieved region grows along them
    rollout = TransformedEnv(env, HGGGoalTransform(3.0, frozen=True)).rollout(50, go_to_goal)
    reset = far_env(batch=8, seed=1).reset()
    a0, g = reset["achieved_goal"], reset["desired_goal"]

    def plan_with_reach(reach):
        # V = 0 for goals within `reach` of the trajectory's start, falling to -1/(1-gamma)
        # over 0.1 beyond it: a critic that grows more confident as it learns
        def value_fn(observation, goal):
            gap = (goal - observation[:, :2]).norm(dim=-1) - reach
            return -(gap / 0.1).clamp(0, 1) / (1 - GAMMA)

        # the value term weighs at most max_dis / L: with the authors' L = 5 that is 0.6 here,
        # less than the 2.4 a full run gains in distance, so V could never hold a goal back
        t = HGGGoalTransform(3.0, value_fn=value_fn, pool_size=100, noise=0.0, seed=0, lipschitz=0.5)
        t.add_episodes(rollout)
        return t.plan(a0, g)

    to_desired, from_start = [], []
    for reach in (0.2, 0.8, 1.6):
        goals = plan_with_reach(reach)
        to_desired.append((goals - g).norm(dim=-1).mean().item())
        from_start.append((goals - a0).norm(dim=-1).mean().item())
    assert to_desired[0] > to_desired[1] > to_desired[2]
    assert from_start[0] < from_start[1] < from_start[2]
    assert from_start[0] < 0.5  # an unsure critic keeps the goals near the achieved region


def test_pool_padding_and_fallback_to_the_env_goals():
    traj = line([0.0, 0.0], [1.0, 0.0])[None]
    a0, g = torch.zeros(3, 2), torch.tensor([[1.0, 0.0], [1.0, 0.1], [1.0, -0.1]])
    padded = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=10, noise=0.0, seed=0)
    unpadded = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=10, noise=0.0, seed=0, pad_pool=False)
    # an empty pool: every episode keeps its env goal (noise 0 here; the next test: with noise)
    assert torch.equal(padded.plan(a0, g), g)
    assert padded.planned_trajectory.tolist() == [-1, -1, -1]
    for t in (padded, unpadded):
        t.pool.extend(traj, torch.zeros(1, 4))
    # the authors' padding: the one trajectory serves all three episodes
    assert torch.equal(padded.plan(a0, g), torch.tensor([[1.0, 0.0]] * 3))
    # no padding: one episode gets it, the others their env goals
    goals = unpadded.plan(a0, g)
    matched = unpadded.planned_trajectory >= 0
    assert matched.sum() == 1
    assert torch.equal(goals[~matched], g[~matched])


def test_noise_is_on_the_first_coordinates_with_the_threshold_std():
    n = 400  # a pool of n: the padded trajectory serves every episode
    t = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=n, threshold=0.05, seed=0)
    t.pool.extend(line([0.0, 0.0, 0.0], [1.0, 0.0, 0.0])[None], torch.zeros(1, 4))
    goals = t.plan(torch.zeros(n, 3), torch.tensor([1.0, 0.0, 0.0]).expand(n, 3))
    offsets = goals - torch.tensor([1.0, 0.0, 0.0])
    assert torch.all(offsets[:, 2] == 0)
    assert offsets[:, :2].std(0).tolist() == pytest.approx([0.05, 0.05], rel=0.15)
    # an empty pool stands for the desired goals themselves, sampled with the same noise
    # (the authors' first cycle): the env's goals plus noise on the table plane only
    empty = HGGGoalTransform(2.0, value_fn=zero_value, pool_size=n, threshold=0.05, seed=0)
    desired = torch.rand(n, 3)
    offsets = empty.plan(torch.zeros(n, 3), desired) - desired
    assert empty.planned_trajectory.eq(-1).all() and torch.all(offsets[:, 2] == 0)
    assert offsets[:, :2].std(0).tolist() == pytest.approx([0.05, 0.05], rel=0.15)


# ----------------------------------------------------------------------------- env transform
def planned_env(**kwargs):
    t = HGGGoalTransform(3.0, value_fn=zero_value, pool_size=50, seed=0, **kwargs)
    env = TransformedEnv(far_env(batch=4, episode_length=10), t)
    t.add_episodes(env.rollout(10, go_to_goal))
    return env, t


def test_resets_hand_out_the_plan_in_order_and_rewards_follow_it():
    env, t = planned_env()
    check_env_specs(env)
    reset = env.reset()
    goals = t.plan(torch.rand(6, 2) - 1.0, torch.rand(6, 2))
    first = env.reset()
    assert torch.equal(first["desired_goal"], goals[:4])
    assert not torch.equal(first["env_desired_goal"], first["desired_goal"])
    # a partial reset takes the next goal; then the plan is spent and the env's goals return
    td = first.clone().set("_reset", torch.tensor([[False], [True], [True], [False]]))
    partial = env.reset(td)
    assert torch.equal(partial["desired_goal"][1:3], goals[4:6])
    assert t.remaining == 0
    after = env.reset()
    assert torch.equal(after["desired_goal"], after["env_desired_goal"])
    assert int(t.unplanned_episodes) >= 4
    # steps: reward and success against the handed-out goal, not the env's
    goals = t.plan(reset["achieved_goal"], reset["desired_goal"])
    td = env.reset()
    assert torch.equal(td["desired_goal"], goals)
    # the goal travels in the tensordict: the goal the policy sees is the one rewarded
    td["desired_goal"] = td["achieved_goal"].clone()
    out = env.step(td.set("action", torch.zeros(4, 2)))
    assert torch.equal(out["next", "reward"], torch.zeros(4, 1))
    assert torch.equal(out["next", "is_success"], torch.ones(4))
    assert not torch.equal(out["next", "env_desired_goal"], out["next", "desired_goal"])


def test_plan_at_reset_matches_the_resetting_episodes_themselves():
    env, t = planned_env(plan_at_reset=True)
    plans = int(t.plans)
    td = env.reset()
    assert int(t.plans) == plans + 1 and t.remaining == 0
    assert (t.planned_trajectory >= 0).all()
    assert torch.equal(td["desired_goal"], t.planned_goals)


def test_frozen_hands_out_the_env_goals_and_keeps_the_plan():
    env, t = planned_env()
    t.plan(torch.rand(4, 2) - 1.0, torch.rand(4, 2))
    t.freeze()
    td = env.reset()
    assert torch.equal(td["desired_goal"], td["env_desired_goal"])
    out = env.rollout(3, go_to_goal, auto_reset=False, tensordict=td)
    assert torch.equal(out["next", "desired_goal"], out["next", "env_desired_goal"])
    assert t.remaining == 4  # nothing consumed while frozen
    t.unfreeze()
    assert torch.equal(env.reset()["desired_goal"], t.planned_goals)


def test_state_dict_round_trip_gives_the_same_plan_and_hand_out():
    env, t = planned_env()
    a0, g = torch.rand(5, 2) - 1.0, torch.rand(5, 2)
    t.plan(a0, g)
    env.reset()  # hands out 4 of 5
    buffer = io.BytesIO()
    torch.save(t.state_dict(), buffer)
    buffer.seek(0)
    fresh = HGGGoalTransform(3.0, value_fn=zero_value, pool_size=50, seed=123)
    fresh.load_state_dict(torch.load(buffer))
    assert torch.equal(fresh.pool.achieved_goals, t.pool.achieved_goals)
    assert fresh.remaining == t.remaining == 1
    assert torch.equal(fresh.planned_goals, t.planned_goals)
    # the next plan (noise included) is the same
    assert torch.equal(fresh.plan(a0, g), t.plan(a0, g))
    assert "pool=4/50" in repr(fresh) and "c=3.0" in repr(fresh)


def test_seek_hands_the_plan_out_again_from_where_it_is_told():
    # a collector's reset at the end of its batch takes goals whose episodes are never played
    env, t = planned_env()
    goals = t.plan(torch.rand(8, 2) - 1.0, torch.rand(8, 2))
    env.reset()
    env.reset()
    assert t.remaining == 0
    t.seek(4)
    assert t.remaining == 4
    assert torch.equal(env.reset()["desired_goal"], goals[4:])
    t.seek(0)
    assert torch.equal(env.reset()["desired_goal"], goals[:4])
    for bad in (-1, 9, 2.0, True):
        with pytest.raises(ValueError, match="index must be an int in"):
            t.seek(bad)
