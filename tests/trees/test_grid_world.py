import pytest
import torch

from torchrl_herdt.trees.grid_world import GridWorld, grid_reward, grid_world_step
from torchrl_herdt.trees.goal_grid import GoalGrid


def test_table2_action_order_2d_and_3d():
    pos = torch.tensor([[5, 5, 5]]).expand(6, 3)
    nxt, _, _ = grid_world_step(pos, torch.arange(6), torch.zeros(6, 3, dtype=torch.long))
    assert nxt.tolist() == [[6, 5, 5], [4, 5, 5], [5, 6, 5], [5, 4, 5], [5, 5, 6], [5, 5, 4]]
    nxt2, _, _ = grid_world_step(
        torch.tensor([[5, 5]]).expand(4, 2), torch.arange(4), torch.zeros(4, 2, dtype=torch.long)
    )
    assert nxt2.tolist() == [[6, 5], [4, 5], [5, 6], [5, 4]]


def test_border_clipping():
    pos = torch.tensor([[0, 0], [19, 19], [0, 19]])
    nxt, _, _ = grid_world_step(pos, torch.tensor([1, 0, 3]), torch.full((3, 2), 10))
    assert nxt.tolist() == [[0, 0], [19, 19], [0, 18]]
    nxt3, _, _ = grid_world_step(
        torch.tensor([[3, 3, 19]]), torch.tensor([4]), torch.zeros(1, 3, dtype=torch.long), cells=20
    )
    assert nxt3.tolist() == [[3, 3, 19]]


def test_rewards_eq5_and_negative_distance():
    r, reached = grid_reward(torch.tensor([[3, 4], [1, 1]]), torch.tensor([[0, 0], [1, 1]]), reward="inverse_distance")
    assert torch.allclose(r, torch.tensor([-1 / 50, 1.0])) and reached.tolist() == [False, True]
    r, _ = grid_reward(torch.tensor([[3, 4], [1, 1]]), torch.tensor([[0, 0], [1, 1]]))  # the default
    assert torch.allclose(r, torch.tensor([-5.0, 1.0]))
    with pytest.raises(ValueError, match="reward"):
        grid_reward(torch.zeros(1, 2), torch.zeros(1, 2), reward="sparse")


@pytest.mark.parametrize("dim,limit", [(2, 100), (3, 50)])
def test_episode_end_on_target_and_limit(dim, limit):
    starts = torch.full((2, dim), 5)
    targets = starts.clone()
    targets[0, 0] = 6  # one step away along +x
    targets[1, 0] = 15
    world = GridWorld(starts, targets, auto_reset=True)
    assert world.episode_length == limit
    out = world.step(torch.tensor([0, 1]))
    assert out["terminated"].tolist() == [True, False] and out["reward"][0] == 1.0
    assert out["position"][0].tolist() == starts[0].tolist()  # auto-reset
    for _ in range(limit - 1):
        out = world.step(torch.tensor([1, 1]))
    assert out["truncated"][1] and out["done"][1] and not out["terminated"][1]
    assert out["position"][1].tolist() == starts[1].tolist()


def test_from_positions_and_errors():
    grid = GoalGrid.authors_preset(2)
    world = GridWorld.from_positions(torch.tensor([[0.81, 1.0]]), torch.tensor([[0.91, 1.6]]), grid)
    assert world.starts.tolist() == [[9, 10]] and world.targets.tolist() == [[10, 16]]
    with pytest.raises(ValueError, match="targets"):
        GridWorld(torch.zeros(2, 2, dtype=torch.long), torch.zeros(3, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="starts"):
        GridWorld(torch.full((1, 2), 25), torch.zeros(1, 2, dtype=torch.long))
    with pytest.raises(ValueError, match="action"):
        grid_world_step(
            torch.zeros(2, 2, dtype=torch.long), torch.zeros(3, dtype=torch.long), torch.zeros(2, 2, dtype=torch.long)
        )


def test_library_and_recipe_defaults_agree():
    from recipes.config import HERDTConfig
    from torchrl_herdt.trees.grid_world import DEFAULT_GRID_REWARD
    from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
    from torchrl_herdt.trees import EvolutionConfig
    import inspect

    assert EvolutionConfig().reward == DEFAULT_GRID_REWARD == HERDTConfig().grid_reward
    handover = inspect.signature(CurriculumGoalTransform).parameters["handover"].default
    assert handover == HERDTConfig().handover == "cell"
