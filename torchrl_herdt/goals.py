"""Goal distances, and the sparse goal reward and success (paper Eq. 1), vectorised over any batch shape."""

from __future__ import annotations

import torch

__all__ = ["goal_distance", "detour_distance", "episode_progress", "MOVED_DISTANCE", "SparseGoalReward"]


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


def detour_distance(
    goal_a: torch.Tensor,
    goal_b: torch.Tensor,
    *,
    x: float = 1.45,
    y_low: float = 0.6,
    y_high: float = 0.9,
    z: float = 0.425,
) -> torch.Tensor:
    """How far apart two goals are along a U-shaped detour path, plus how far each is off it.

    The path lies in the plane ``z``: a lower leg along ``y = y_low`` from ``x = -inf`` to
    ``x``, a connecting leg along ``x`` from ``y_low`` to ``y_high``, and an upper leg back
    along ``y = y_high``. Each goal is projected onto its nearest point of the path (a goal
    as near the connecting leg as a ``y`` leg goes to the connecting leg; one as near both
    ``y`` legs, to the upper one); the distance is the difference of the two projections'
    arc lengths along the path plus each goal's Euclidean distance to its projection.
    Measured from the corner ``(x, y_low)``, the arc coordinate is ``x' - x`` (negative) on
    the lower leg, ``y' - y_low`` on the connecting leg and ``(y_high - y_low) + (x - x')`` on
    the upper leg.

    It is not a metric: a goal off the path is twice its distance to the path away from
    itself. It is never less than the Euclidean distance, and equals it for two goals on the
    same leg of the path.

    Args:
        goal_a (torch.Tensor): goals ``[..., 3]``.
        goal_b (torch.Tensor): goals ``[..., 3]``, broadcastable with ``goal_a``.

    Keyword Args:
        x (float, optional): the connecting leg's ``x``, where the ``y`` legs end. Defaults to
            ``1.45`` (the authors').
        y_low (float, optional): the lower leg's ``y``. Defaults to ``0.6`` (the authors').
        y_high (float, optional): the upper leg's ``y``, above ``y_low``. Defaults to ``0.9``
            (the authors').
        z (float, optional): the height of the path. Defaults to ``0.425`` (the authors').

    Returns:
        the distances, of the broadcast batch shape ``[...]``.

    Examples:
        >>> import torch
        >>> start = torch.tensor([1.2, 0.6, 0.425])  # on the lower leg
        >>> goal = torch.tensor([1.2, 0.9, 0.425])  # straight across, on the upper leg
        >>> detour_distance(start, goal)  # 0.25 to the right, 0.3 up, 0.25 back
        tensor(0.8000)
        >>> torch.linalg.vector_norm(goal - start)
        tensor(0.3000)
        >>> pool, episodes = torch.rand(5, 3), torch.rand(4, 3)
        >>> detour_distance(pool[:, None], episodes[None]).shape  # every pair
        torch.Size([5, 4])
    """
    # Why: in the obstacle setting HGG matches pool trajectories to episodes by how far their
    # starts are apart (the c-term), takes max_dis over the resets and keeps the trajectories
    # that moved more than 1 cm, and the authors measure all three around the box rather than
    # through it: the path is their HGG code's detour past the box's right end. The min over a
    # trajectory's goals stays Euclidean.
    x, y_low, y_high, z = float(x), float(y_low), float(y_high), float(z)
    if not y_low < y_high:
        raise ValueError(f"y_low must be below y_high, got y_low={y_low} and y_high={y_high}.")
    for name, goal in (("goal_a", goal_a), ("goal_b", goal_b)):
        if goal.shape[-1:] != (3,):
            raise ValueError(f"{name} must be [..., 3] goals (x, y, z), got shape {tuple(goal.shape)}.")
    arc_a, off_a = _along_and_off(goal_a, x, y_low, y_high, z)
    arc_b, off_b = _along_and_off(goal_b, x, y_low, y_high, z)
    return (arc_a - arc_b).abs() + (off_a + off_b)  # bracketed: exactly symmetric


def _along_and_off(goal: torch.Tensor, x: float, y_low: float, y_high: float, z: float):
    """Each goal's arc coordinate on the path and its distance to its projection, ``[...]`` each."""
    if not goal.is_floating_point():
        goal = goal.to(torch.get_default_dtype())
    # the nearest point of the half-strip x' <= x, y_low <= y' <= y_high, then of its border
    cx = goal[..., 0].clamp(max=x)
    cy = goal[..., 1].clamp(y_low, y_high)
    to_x_leg = x - cx
    to_y_leg = torch.minimum(cy - y_low, y_high - cy)
    on_y_leg = to_y_leg < to_x_leg  # strictly: a tie goes to the connecting leg
    upper = cy >= (y_low + y_high) / 2  # the middle goes to the upper leg
    leg_y = torch.where(upper, torch.full_like(cy, y_high), torch.full_like(cy, y_low))
    px = torch.where(on_y_leg, cx, torch.full_like(cx, x))
    py = torch.where(on_y_leg, leg_y, cy)
    along_y_leg = torch.where(upper, (y_high - y_low) + to_x_leg, -to_x_leg)
    arc = torch.where(on_y_leg, along_y_leg, cy - y_low)
    off = torch.stack([goal[..., 0] - px, goal[..., 1] - py, goal[..., 2] - z], dim=-1)
    return arc, torch.linalg.vector_norm(off, dim=-1)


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
