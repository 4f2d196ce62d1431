import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential

from torchrl_herdt.modules.tree_policy import TreePolicy
from torchrl_herdt.trees.goal_grid import GoalGrid
from torchrl_herdt.trees.tree import DecisionTree


def _tree(num_tracks=1, dim=2):
    # if x < 9: +x else +y  (track k: threshold 9 + k)
    k = num_tracks
    return DecisionTree(
        torch.zeros(k, 1, dtype=torch.long),
        torch.zeros(k, 1, dtype=torch.long),
        (9 + torch.arange(k))[:, None],
        torch.full((k, 1), -1),
        torch.full((k, 1), -2),
        torch.tensor([[0, 2]]).expand(k, 2),
        torch.ones(k, dtype=torch.long),
        input_dim=dim,
    )


def test_act_batched_and_3d_goal_on_2d_grid():
    policy = TreePolicy(_tree(), GoalGrid.authors_preset(2))
    pos = torch.tensor([[[0.75, 1.0, 0.42], [0.95, 1.0, 0.42]]]).expand(3, 2, 3)
    action, direction = policy.act(pos)
    assert action.shape == (3, 2) and action[0].tolist() == [0, 2]
    assert direction.shape == (3, 2, 3) and direction.dtype == pos.dtype
    assert direction[0].tolist() == [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    with pytest.raises(ValueError, match="achieved_goal"):
        policy.act(torch.zeros(2, 1))


def test_tracks_and_keys():
    policy = TreePolicy(_tree(3), GoalGrid.authors_preset(2), track_key="track", out_keys=("a", "d"))
    assert policy.num_tracks == 3 and policy.in_keys == ["achieved_goal", "track"]
    td = TensorDict({"achieved_goal": torch.full((3, 2), 1.0), "track": torch.arange(3)[:, None]}, [3])
    policy(td)
    # cell x = 10: track 0 (x<9) no, track 1 (x<10) no, track 2 (x<11) yes
    assert td["a"].tolist() == [2, 2, 0]
    with pytest.raises(KeyError, match="track"):
        policy(TensorDict({"achieved_goal": torch.zeros(3, 2)}, [3]))
    with pytest.raises(ValueError, match="grid"):
        TreePolicy(_tree(1, dim=3), GoalGrid.authors_preset(2))


def _point_env(**kw):
    from torchrl_herdt.envs.point import PointGoalEnv

    return PointGoalEnv(2, seed=0, **kw)


def _actor(policy):
    # Move along the tree's direction: the tree policy's unit displacement becomes the action.
    copy = TensorDictModule(lambda d: d.clone(), in_keys=["tree_direction"], out_keys=["action"])
    return TensorDictSequential(policy, copy)


def test_rollout_in_torchrl_env():
    grid = GoalGrid([-1.0, -1.0], 0.1)  # 20 cells over [-1, 1]
    env = _point_env(batch_size=(4,))
    policy = TreePolicy(_tree(), grid)
    rollout = env.rollout(10, _actor(policy))
    assert rollout.batch_size == (4, 10)
    expected, _ = policy.act(rollout["achieved_goal"])
    assert torch.equal(rollout["tree_action"], expected)
    assert (rollout["tree_direction"].abs().sum(-1) == 1).all()


def test_inside_collector_with_weight_sync():
    from torchrl.collectors import Collector

    grid = GoalGrid([-1.0, -1.0], 0.1)
    policy = TreePolicy(_tree(), grid)
    # The tree policy is stateless: no InitTracker or primer for the collector to add.
    collector = Collector(
        _point_env, _actor(policy), frames_per_batch=20, total_frames=40, auto_register_policy_transforms=False
    )
    batches = list(collector)
    assert len(batches) == 2 and batches[0].numel() == 20
    got, _ = policy.act(batches[0]["achieved_goal"])
    assert torch.equal(batches[0]["tree_action"], got)
    collector.update_policy_weights_()
    collector.shutdown()
