"""The distance around the obstacle setting's box (HGG's authors' detour), against a scalar reference."""

from __future__ import annotations

import math

import pytest
import torch

from torchrl_herdt.goals import detour_distance

PATH = {"x": 1.45, "y_low": 0.6, "y_high": 0.9, "z": 0.425}  # the authors'
# a path whose ties are exact in binary floating point (the authors' constants are not)
DYADIC = {"x": 1.5, "y_low": 0.5, "y_high": 1.0, "z": 0.5}


def reference(a, b, *, x, y_low, y_high, z):
    """The definition, one pair at a time: each goal goes to its nearest point of the U path (a tie
    to the connecting leg first, then to the upper leg); the distance is the arc length between
    the two points plus each goal's distance to its point."""

    def project(p):
        px, py, _ = p
        along = min(px, x)  # nearest x on a y leg (they end at x)
        up = min(max(py, y_low), y_high)  # nearest y on the connecting leg
        legs = [  # (distance in the plane, arc coordinate from the corner (x, y_low), the point)
            (math.hypot(px - x, py - up), up - y_low, (x, up)),
            (math.hypot(px - along, py - y_high), (y_high - y_low) + (x - along), (along, y_high)),
            (math.hypot(px - along, py - y_low), along - x, (along, y_low)),
        ]
        _, arc, (qx, qy) = min(legs, key=lambda leg: leg[0])  # the first of equals: the tie order
        return arc, math.dist(p, (qx, qy, z))

    (arc_a, off_a), (arc_b, off_b) = project(a), project(b)
    return abs(arc_a - arc_b) + off_a + off_b


POINTS = {
    # on each leg of the path
    "lower leg": (1.2, 0.6, 0.425),
    "lower leg, far left": (0.7, 0.6, 0.425),
    "connecting leg": (1.45, 0.7, 0.425),
    "upper leg": (1.0, 0.9, 0.425),
    "corner low": (1.45, 0.6, 0.425),
    "corner high": (1.45, 0.9, 0.425),
    # beyond the legs' ends (right of x, below y_low, above y_high, diagonally out) and off the plane
    "right of the connecting leg": (1.6, 0.75, 0.425),
    "below the lower leg": (1.3, 0.5, 0.44),
    "above the upper leg": (1.0, 1.0, 0.41),
    "beyond the low corner": (1.55, 0.52, 0.425),
    "beyond the high corner": (1.52, 0.97, 0.5),
    "in the strip, lifted": (1.1, 0.7, 0.6),
    # both sides of the ties: connecting leg vs a y leg (x - x' against y' - y_low) ...
    "nearer the lower leg": (1.40, 0.640, 0.425),
    "nearer the connecting leg (low)": (1.42, 0.650, 0.425),
    "nearer the upper leg": (1.38, 0.860, 0.425),
    "nearer the connecting leg (high)": (1.425, 0.870, 0.425),
    # ... and lower vs upper leg (either side of the strip's middle)
    "just below the middle": (1.0, 0.7499, 0.425),
    "just above the middle": (1.0, 0.7501, 0.425),
}


def as_tensor(points):
    return torch.tensor(list(points), dtype=torch.float64)


def test_equals_the_scalar_reference_on_and_off_the_legs_and_beside_the_ties():
    points = list(POINTS.values())
    gen = torch.Generator().manual_seed(0)
    points += (
        (torch.rand(200, 3, generator=gen, dtype=torch.float64) * torch.tensor([0.9, 0.8, 0.2]))
        .add(torch.tensor([0.8, 0.35, 0.35]))
        .tolist()
    )  # around the path, its ends included
    goals = as_tensor(points)
    # every pair at once, broadcast
    distances = detour_distance(goals[:, None], goals[None])
    expected = torch.tensor([[reference(a, b, **PATH) for b in points] for a in points], dtype=torch.float64)
    torch.testing.assert_close(distances, expected, rtol=0, atol=1e-12)


def test_ties_go_to_the_connecting_leg_then_to_the_upper_leg():
    corner = torch.tensor([1.5, 0.5, 0.5], dtype=torch.float64)  # the DYADIC path's (x, y_low): arc 0

    def from_corner(x, y):
        goal = torch.tensor([x, y, 0.5], dtype=torch.float64)
        got = detour_distance(corner, goal, **DYADIC).item()
        assert got == reference(corner.tolist(), goal.tolist(), **DYADIC)
        return got

    # 1/8 from both the connecting and the upper leg: the connecting leg (arc 3/8, 1/8 off)
    assert from_corner(1.375, 0.875) == 0.5
    # either side: nearer the upper leg (arc 1/2 + 1/4, 1/8 off), nearer the connecting leg (3/8, 1/16 off)
    assert from_corner(1.25, 0.875) == 0.875
    assert from_corner(1.4375, 0.875) == 0.4375
    # the strip's middle, as near both y legs: the upper leg (arc 1/2 + 1, 1/4 off), not the lower (1 + 1/4)
    assert from_corner(0.5, 0.75) == 1.75
    assert from_corner(0.5, 0.75 - 1 / 32) == 1.0 + 0.21875
    assert from_corner(0.5, 0.75 + 1 / 32) == 1.5 + 0.21875


def test_is_symmetric_never_below_euclidean_and_euclidean_only_along_one_leg():
    gen = torch.Generator().manual_seed(1)
    a = torch.rand(500, 3, generator=gen, dtype=torch.float64) + torch.tensor([0.7, 0.2, 0.0])
    b = torch.rand(500, 3, generator=gen, dtype=torch.float64) + torch.tensor([0.7, 0.2, 0.0])
    assert torch.equal(detour_distance(a, b), detour_distance(b, a))
    euclidean = torch.linalg.vector_norm(a - b, dim=-1)
    assert (detour_distance(a, b) >= euclidean - 1e-12).all()
    # two goals on the same leg of the path: the way round is the straight line
    t = torch.rand(2, 50, generator=gen, dtype=torch.float64)
    legs = {
        "lower": torch.stack([1.45 - t, torch.full_like(t, 0.6), torch.full_like(t, 0.425)], -1),
        "connecting": torch.stack([torch.full_like(t, 1.45), 0.6 + 0.3 * t, torch.full_like(t, 0.425)], -1),
        "upper": torch.stack([1.45 - t, torch.full_like(t, 0.9), torch.full_like(t, 0.425)], -1),
    }
    for name, (p, q) in legs.items():
        torch.testing.assert_close(
            detour_distance(p, q), torch.linalg.vector_norm(p - q, dim=-1), rtol=0, atol=1e-12, msg=name
        )
    # across the box, from the lower leg to the upper: round its right end, x - x' there and back
    p, q = legs["lower"][0], legs["upper"][1]
    torch.testing.assert_close(detour_distance(p, q), (p[:, 0] - 1.45).abs() + 0.3 + (q[:, 0] - 1.45).abs())
    assert (detour_distance(p, q) > torch.linalg.vector_norm(p - q, dim=-1)).all()
    # not a metric: a goal off the path is twice its distance to the path from itself
    off = torch.tensor([[1.2, 0.62, 0.425], [1.5, 0.75, 0.425], [1.0, 0.6, 0.445]], dtype=torch.float64)
    torch.testing.assert_close(detour_distance(off, off), torch.tensor([0.04, 0.1, 0.04], dtype=torch.float64))
    assert torch.equal(detour_distance(legs["lower"][0], legs["lower"][0]), torch.zeros(50, dtype=torch.float64))


def test_broadcasts_keeps_the_dtype_and_refuses_other_goal_sizes():
    gen = torch.Generator().manual_seed(2)
    pool, episodes = torch.rand(6, 3, generator=gen) + 0.6, torch.rand(4, 3, generator=gen) + 0.6
    pairs = detour_distance(pool[:, None], episodes[None])
    assert pairs.shape == (6, 4) and pairs.dtype == torch.float32
    one_by_one = torch.stack([torch.stack([detour_distance(p, e) for e in episodes]) for p in pool])
    assert torch.equal(pairs, one_by_one)
    assert detour_distance(torch.zeros(2, 5, 3), torch.zeros(3)).shape == (2, 5)
    with pytest.raises(ValueError, match=r"goal_b must be \[\.\.\., 3\] goals"):
        detour_distance(torch.zeros(3), torch.zeros(2))
    with pytest.raises(ValueError, match="y_low must be below y_high"):
        detour_distance(torch.zeros(3), torch.zeros(3), y_low=0.9, y_high=0.6)


def test_float32_goals_agree_with_float64_away_from_the_ties():
    # the envs' goals are float32: the same distances to float32's precision
    goals = torch.tensor(list(POINTS.values()))
    expected = [[reference(a, b, **PATH) for b in POINTS.values()] for a in POINTS.values()]
    torch.testing.assert_close(
        detour_distance(goals[:, None], goals[None]), torch.tensor(expected, dtype=torch.float32), rtol=0, atol=1e-6
    )
