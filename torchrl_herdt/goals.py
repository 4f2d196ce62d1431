"""Sparse goal reward and success (paper Eq. 1), vectorised over any batch shape."""

from __future__ import annotations

import torch

__all__ = ["goal_distance", "episode_progress", "MOVED_DISTANCE", "SparseGoalReward"]


def goal_distance(achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
    """Euclidean distance between achieved and desired goals along the last dimension.

    Args:
        achieved_goal (torch.Tensor): goals of shape ``[..., goal_dim]``.
        desired_goal (torch.Tensor): goals broadcastable to ``achieved_goal``.

    Returns:
        a tensor of shape ``[...]``.

    Examples:
        >>> goal_distance(torch.zeros(4, 3), torch.ones(4, 3)).shape
        torch.Size([4])
    """
    if achieved_goal.shape[-1:] != desired_goal.shape[-1:]:
        raise ValueError(
            f"achieved_goal and desired_goal must share their last (goal) dimension, got "
            f"{tuple(achieved_goal.shape)} and {tuple(desired_goal.shape)}."
        )
    difference = achieved_goal - desired_goal
    if not (difference.is_floating_point() or difference.is_complex()):  # integer goals (grid cells)
        difference = difference.to(torch.float32)
    return torch.linalg.vector_norm(difference, dim=-1)


#: An episode "moved the object" when its achieved goal ended this far from where it started
#: (metres; the recipe's ``moved_5cm`` and ``recipes/analyse_replay.py``).
MOVED_DISTANCE = 0.05


def episode_progress(
    start_goal: torch.Tensor, end_goal: torch.Tensor, desired_goal: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """How far each episode moved its achieved goal, and how much of that went towards its goal.

    The leading indicators of a manipulation run that has not succeeded yet: HER can only
    relabel goals the object reached, so episodes must first move it (``moved``), then
    move it the right way (``towards``: the displacement projected on the line from where
    it started to the desired goal; positive towards it).

    Args:
        start_goal (torch.Tensor): achieved goal at each episode's first step, ``[..., goal_dim]``.
        end_goal (torch.Tensor): achieved goal after its last step, same shape.
        desired_goal (torch.Tensor): the goal the episode pursued, same shape.

    Returns:
        ``(moved, towards)``, two tensors of shape ``[...]`` in the goals' units.

    Examples:
        >>> start = torch.zeros(2, 3)
        >>> end = torch.tensor([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0]])
        >>> moved, towards = episode_progress(start, end, torch.tensor([[1.0, 0.0, 0.0]]).expand(2, 3))
        >>> moved, towards
        (tensor([0.1000, 0.2000]), tensor([0.1000, 0.0000]))
    """
    displacement = end_goal - start_goal
    to_goal = desired_goal - start_goal
    direction = to_goal / torch.linalg.vector_norm(to_goal, dim=-1, keepdim=True).clamp_min(1e-6)
    return torch.linalg.vector_norm(displacement, dim=-1), (displacement * direction).sum(-1)


class SparseGoalReward:
    """The sparse goal reward ``-(||ag - g|| > eps)`` and its success indicator.

    Same semantics as gymnasium-robotics ``compute_reward`` for the Fetch tasks: the reward
    is 0 where the achieved goal lies within ``threshold`` of the desired goal and -1
    elsewhere.

    Args:
        threshold (float, optional): the success distance ``eps``. Defaults to ``0.05``.

    Examples:
        >>> reward = SparseGoalReward(threshold=0.05)
        >>> ag = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
        >>> reward(ag, torch.zeros(2, 3))
        tensor([ 0., -1.])
        >>> reward.success(ag, torch.zeros(2, 3))
        tensor([ True, False])
    """

    def __init__(self, threshold: float = 0.05) -> None:
        threshold = float(threshold)
        if not threshold > 0:
            raise ValueError(f"threshold must be positive, got {threshold}.")
        self.threshold = threshold

    def success(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """Boolean success ``||ag - g|| <= threshold`` of shape ``[...]``."""
        return goal_distance(achieved_goal, desired_goal) <= self.threshold

    def __call__(self, achieved_goal: torch.Tensor, desired_goal: torch.Tensor) -> torch.Tensor:
        """Reward of shape ``[...]`` in the dtype of ``achieved_goal`` (float32 for ints)."""
        dtype = achieved_goal.dtype if achieved_goal.is_floating_point() else torch.float32
        return self.success(achieved_goal, desired_goal).to(dtype) - 1.0

    def __repr__(self) -> str:
        return f"{type(self).__name__}(threshold={self.threshold})"
