"""The curriculum's arithmetic and state: tracks walked by decision trees, scaled by critic feedback (paper Sect. 3.2, Eq. 7; DESIGN 4.7)."""

from __future__ import annotations

import math
from typing import Callable

import torch
from tensordict import TensorDict
from torch import nn

from torchrl_herdt.goals import goal_distance

__all__ = ["HANDOVER_RULES", "GOAL_ANCHORS", "TreeCurriculum"]

#: When a track is done: ``"cell"`` (its point is within the threshold of the target or in the
#: target's grid cell) or ``"distance"`` (only within the threshold).
HANDOVER_RULES = ("cell", "distance")
#: Where a track's goal is handed out: at the track's point or shifted to the episode's start.
GOAL_ANCHORS = ("track", "episode")


class TreeCurriculum(nn.Module):
    """``K`` curriculum tracks, each walked from its start to its target by a decision tree.

    Track ``k`` holds a current point ``p_k``. :meth:`advance` hands out one goal per track it is
    given and moves those tracks on:

    - ``kappa = p + step * e_a`` with ``a`` the tree's action at ``p`` (paper Table 2); with
      ``n_recursive = n > 1`` the tree is applied recursively, ``g_{i+1} = g_i + step * e(g_i)``,
      and ``kappa = mean(g_1, ..., g_n)``.
    - Feedback (Eq. 7): ``Q' = clip(Q(kappa) / q_scale, -1, 0)``, ``factor = |c - Q'|``;
      ``nu = p + (kappa - p) * factor`` clipped to the track's start-target box; ``p <- nu``.
      Without feedback the factor is 1.
    - A track whose point has reached its target (:attr:`HANDOVER_RULES`) is *done*: its
      episodes get the env's own goal.

    The trees are read through their ``TensorDictModule`` forward: the curriculum writes the
    positions (under the policy's ``in_keys[0]``), the tracks (under its ``track_key``, when it
    has one) and the tracks' targets (under its ``target_key``, else ``"target"``), and reads the direction the policy writes
    (``out_keys[1]``), so any module with that contract can walk the tracks (a goal-conditioned
    :class:`~torchrl_herdt.modules.TreePolicy` reads the targets under its ``target_key``). If the goal has
    more coordinates than the policy's grid (FetchPush: a 3-D goal, a 2-D table grid), the
    trees move the first ``grid_dim`` coordinates and the others stay at the target's.

    State (buffers): ``starts``, ``targets``, ``current``, ``track_done``, ``last_goal`` and
    ``last_q`` (the last goal handed out per track and its Q, NaN before the first),
    ``track_episodes`` and ``episode_count``; loading a state dict continues exactly.

    Args:
        tree_policy (TensorDictModuleBase): writes a direction ``[m, D]`` for positions; a
            :class:`~torchrl_herdt.modules.TreePolicy`. With several tracks it must read a
            track key (``track_key``) or hold a single tree shared by all tracks.
        starts (torch.Tensor): track starts, float ``[K, D]``.
        targets (torch.Tensor): track targets, float ``[K, D]``.

    Keyword Args:
        step (float): curriculum step in goal units. Defaults to ``0.01``.
        n_recursive (int): recursive tree goals averaged into ``kappa``. Defaults to ``1``.
        feedback (bool): scale the step by the critic's Q (Eq. 7). Defaults to ``True``.
        c (float): the constant of ``|c - Q'|``. Defaults to ``-1.0``.
        q_scale (float): Q is divided by it before clipping to ``[-1, 0]``. Defaults to ``50.0``
            (``1 / (1 - 0.98)``).
        threshold (float): hand-over distance. Defaults to ``0.05``.
        handover (str): one of :data:`HANDOVER_RULES`. Defaults to ``"cell"``.
        anchor (str): one of :data:`GOAL_ANCHORS`. Defaults to ``"track"``.

    Examples:
        >>> from torchrl_herdt.modules.tree_policy import TreePolicy
        >>> from torchrl_herdt.trees import DecisionTree, GoalGrid
        >>> z = torch.zeros(2, 1, dtype=torch.long)  # two single-leaf trees: always +x
        >>> tree = DecisionTree(z, z, z, z - 1, z - 2, torch.zeros(2, 2, dtype=torch.long),
        ...                     torch.zeros(2, dtype=torch.long), input_dim=2)
        >>> curriculum = TreeCurriculum(TreePolicy(tree, GoalGrid([-1.0, -1.0], 0.1)), torch.zeros(2, 2),
        ...                             torch.tensor([[0.5, 0.0], [0.0, 0.0]]), step=0.1, feedback=False)
        >>> issued = curriculum.assign(torch.zeros(2, 2))  # two episodes reset: tracks 0 and 1
        >>> issued["track"], issued["handover"]
        (tensor([0, 1]), tensor([False,  True]))
        >>> issued["goal"]  # track 1 starts on its target: the env's goal
        tensor([[0.1000, 0.0000],
                [0.0000, 0.0000]])
    """

    def __init__(
        self,
        tree_policy: nn.Module,
        starts: torch.Tensor,
        targets: torch.Tensor,
        *,
        step: float = 0.01,
        n_recursive: int = 1,
        feedback: bool = True,
        c: float = -1.0,
        q_scale: float = 50.0,
        threshold: float = 0.05,
        handover: str = "cell",
        anchor: str = "track",
    ) -> None:
        super().__init__()
        step, q_scale, threshold, c = float(step), float(q_scale), float(threshold), float(c)
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step must be a positive finite number, got {step}.")
        if isinstance(n_recursive, bool) or int(n_recursive) != n_recursive or n_recursive < 1:
            raise ValueError(f"n_recursive must be an integer >= 1, got {n_recursive!r}.")
        if not (q_scale > 0 and math.isfinite(q_scale)):
            raise ValueError(f"q_scale must be a positive finite number, got {q_scale}.")
        if not threshold > 0:
            raise ValueError(f"threshold must be positive, got {threshold}.")
        if not math.isfinite(c):
            raise ValueError(f"c must be finite, got {c}.")
        if handover not in HANDOVER_RULES:
            raise ValueError(f"handover must be one of {HANDOVER_RULES}, got {handover!r}.")
        if anchor not in GOAL_ANCHORS:
            raise ValueError(f"anchor must be one of {GOAL_ANCHORS}, got {anchor!r}.")
        self.step, self.n_recursive, self.feedback = step, int(n_recursive), bool(feedback)
        self.c, self.q_scale, self.threshold, self.handover, self.anchor = c, q_scale, threshold, handover, anchor

        starts, targets = torch.as_tensor(starts), torch.as_tensor(targets)
        if starts.ndim != 2 or targets.shape != starts.shape:
            raise ValueError(
                "starts and targets must both have shape [K, D] (tracks x goal dim), got "
                f"{tuple(starts.shape)} and {tuple(targets.shape)}."
            )
        if starts.shape[0] < 1 or starts.shape[1] < 1:
            raise ValueError(f"starts must hold at least one track of dim >= 1, got {tuple(starts.shape)}.")
        starts = starts if starts.is_floating_point() else starts.float()
        targets = targets.to(starts.dtype)
        if not (torch.isfinite(starts).all() and torch.isfinite(targets).all()):
            raise ValueError("starts and targets must be finite.")
        num_tracks, goal_dim = starts.shape
        self.grid_dim = self._check_tree_policy(tree_policy, num_tracks, goal_dim)
        self.tree_policy = tree_policy

        current = starts.clone()
        current[:, self.grid_dim :] = targets[:, self.grid_dim :]
        self.register_buffer("starts", starts.clone())
        self.register_buffer("targets", targets.clone())
        self.register_buffer("current", current)
        self.register_buffer("track_done", self.reached(current, targets))
        self.register_buffer("last_goal", torch.full_like(starts, float("nan")))
        self.register_buffer("last_q", torch.full((num_tracks,), float("nan"), dtype=starts.dtype))
        self.register_buffer("track_episodes", torch.zeros(num_tracks, dtype=torch.long))
        self.register_buffer("episode_count", torch.zeros((), dtype=torch.long))

    @staticmethod
    def _check_tree_policy(tree_policy, num_tracks: int, goal_dim: int) -> int:
        """The policy's grid dimension, after checking that it can walk these tracks."""
        for attr in ("in_keys", "out_keys"):
            if not getattr(tree_policy, attr, None):
                raise TypeError(
                    f"tree_policy must be a TensorDictModule with {attr} (a TreePolicy), got {type(tree_policy).__name__}."
                )
        if len(tree_policy.out_keys) < 2:
            raise ValueError(f"tree_policy must write (action, direction), its out_keys are {tree_policy.out_keys}.")
        tree_tracks = int(getattr(tree_policy, "num_tracks", num_tracks))
        if tree_tracks not in (1, num_tracks):
            raise ValueError(
                f"the tree policy holds {tree_tracks} tracks but starts/targets define "
                f"{num_tracks}: they must match (or the tree policy must hold a single tree)."
            )
        if tree_tracks > 1 and getattr(tree_policy, "track_key", None) is None:
            raise ValueError(
                f"the tree policy holds {tree_tracks} trees but reads no track key: build it with "
                "track_key=... (TreePolicy does so by default for several trees)."
            )
        grid = getattr(tree_policy, "grid", None)
        grid_dim = int(grid.dim) if grid is not None and hasattr(grid, "dim") else goal_dim
        if grid_dim > goal_dim:
            raise ValueError(
                f"the tree policy's grid has {grid_dim} dims but the goals (starts/targets) have "
                f"{goal_dim}: the grid dimension must not exceed the goal dimension."
            )
        return grid_dim

    @property
    def num_tracks(self) -> int:
        """Number of tracks ``K``."""
        return self.starts.shape[0]

    @property
    def goal_dim(self) -> int:
        """Goal dimension ``D``."""
        return self.starts.shape[1]

    # ------------------------------------------------------------------ arithmetic
    def direction(self, position: torch.Tensor, tracks: torch.Tensor) -> torch.Tensor:
        """The trees' unit step ``e_a`` at ``position`` ``[m, D]`` for ``tracks`` ``[m]``."""
        policy = self.tree_policy
        target_key = getattr(policy, "target_key", None) or "target"
        inputs = TensorDict(
            {policy.in_keys[0]: position, target_key: self.targets[tracks]}, batch_size=[position.shape[0]]
        )
        track_key = getattr(policy, "track_key", None)
        if track_key is not None:
            inputs.set(track_key, tracks)
        with torch.no_grad():
            direction = policy(inputs).get(policy.out_keys[1])
        if direction.shape != position.shape:
            raise ValueError(
                f"the tree policy wrote a direction of shape {tuple(direction.shape)} for "
                f"positions of shape {tuple(position.shape)}."
            )
        return direction.to(position.dtype)

    def reached(self, point: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        """Whether each point has reached its target (the hand-over test)."""
        reached = goal_distance(point, target) <= self.threshold
        if self.handover == "cell":
            # A tree's walk ends when the grid cell of its target is reached: inside that cell
            # its action carries no information, and with cells wider than the threshold
            # (the authors' 10 cm) p could circle the target without ever getting within it.
            grid, d = self.tree_policy.grid, self.grid_dim
            reached = reached | (grid.to_cell(point[..., :d]) == grid.to_cell(target[..., :d])).all(-1)
        return reached

    def propose(self, point: torch.Tensor, tracks: torch.Tensor) -> torch.Tensor:
        """``kappa``: the mean of the ``n_recursive`` recursive tree goals from ``point``."""
        goal, total = point, torch.zeros_like(point)
        for _ in range(self.n_recursive):  # n is a small hyperparameter, not a batch dim
            goal = goal + self.step * self.direction(goal, tracks)
            total = total + goal
        return total / self.n_recursive

    def advance(
        self,
        tracks: torch.Tensor,
        env_goal: torch.Tensor,
        *,
        achieved: torch.Tensor | None = None,
        value_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> TensorDict:
        """One episode for each of the distinct ``tracks`` ``[m]``: their goals, and the tracks moved on.

        Args:
            tracks (Tensor): long ``[m]``, distinct.
            env_goal (Tensor): ``[m, D]`` the env's own goals (what a done track hands out).

        Keyword Args:
            achieved (Tensor, optional): ``[m, D]`` the episodes' achieved goals at reset; needed
                with ``anchor="episode"``.
            value_fn (callable, optional): ``value_fn(rows, goals) -> Q [len(rows)]``, the
                critic's value of the goals for the episodes ``rows`` (indices into the ``m``);
                needed with ``feedback=True``.

        Returns:
            a ``TensorDict`` ``[m]`` with ``track``, ``goal`` ``[m, D]``, ``point`` ``[m, D]``
            (the track's point the goal was made from: the goal itself unless
            ``anchor="episode"`` moved it to the episode's start; the env's goal on hand-over),
            ``q`` (NaN without feedback or on hand-over), ``factor`` and ``handover`` (bool).
        """
        m = tracks.shape[0]
        done = self.track_done[tracks]
        goals = env_goal.to(self.starts.dtype).clone()
        q_all = torch.full((m,), float("nan"), dtype=goals.dtype, device=goals.device)
        factor_all = torch.full_like(q_all, float("nan"))
        points = goals.clone()
        active = (~done).nonzero().squeeze(-1)
        if active.numel():
            tr = tracks[active]
            p = self.current[tr]
            kappa = self.propose(p, tr)
            if self.anchor == "episode":
                if achieved is None:
                    raise ValueError("anchor='episode' needs the episodes' achieved goals (achieved=...).")
                # the track's progress, applied from where this episode's achieved goal starts
                shift = achieved[active].to(p.dtype) - self.starts[tr]
            else:
                shift = torch.zeros_like(p)
            if self.feedback:
                if value_fn is None:
                    raise ValueError("feedback=True needs the critic's value of the goals (value_fn=...).")
                q = value_fn(active, kappa + shift)
                factor = (self.c - (q / self.q_scale).clamp(-1.0, 0.0)).abs()
                q_all[active] = q
            else:
                factor = torch.ones(active.shape[0], dtype=p.dtype, device=p.device)
            nu = p + (kappa - p) * factor.unsqueeze(-1)
            low = torch.minimum(self.starts[tr], self.targets[tr])
            high = torch.maximum(self.starts[tr], self.targets[tr])
            nu = torch.maximum(torch.minimum(nu, high), low)
            self.current[tr] = nu
            self.track_done[tr] = self.reached(nu, self.targets[tr])
            goals[active] = nu + shift
            points[active] = nu
            factor_all[active] = factor
        self.last_goal[tracks] = goals
        self.last_q[tracks] = q_all
        self.track_episodes[tracks] += 1
        return TensorDict(
            track=tracks, goal=goals, point=points, q=q_all, factor=factor_all, handover=done, batch_size=[m]
        )

    def assign(
        self,
        env_goal: torch.Tensor,
        *,
        achieved: torch.Tensor | None = None,
        value_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> TensorDict:
        """Goals for ``n`` episodes starting now, in round-robin track order.

        Episode ``i`` of the curriculum (counted over all calls) takes track ``i mod K``; with
        more than ``K`` episodes at once the tracks advance in rounds of ``K``, so that a track's
        second episode starts from the point its first one left.

        Args:
            env_goal (Tensor): ``[n, D]`` the env's own goals.

        Keyword Args:
            achieved, value_fn: as in :meth:`advance`, with ``rows`` indexing the ``n`` episodes.

        Returns:
            :meth:`advance`'s ``TensorDict`` ``[n]`` plus ``episode`` (the global episode index).
        """
        n = env_goal.shape[0]
        episodes = self.episode_count + torch.arange(n, device=self.starts.device)
        tracks = episodes % self.num_tracks
        rounds = []
        for lo in range(0, n, self.num_tracks):  # one pass unless n > K
            rows = torch.arange(lo, min(lo + self.num_tracks, n), device=self.starts.device)
            rounds.append(
                self.advance(
                    tracks[rows],
                    env_goal[rows],
                    achieved=None if achieved is None else achieved[rows],
                    value_fn=None if value_fn is None else (lambda sub, goals, rows=rows: value_fn(rows[sub], goals)),
                )
            )
        self.episode_count += n
        issued = torch.cat(rounds, 0) if rounds else self.advance(tracks, env_goal)
        issued.set("episode", episodes)
        return issued

    def extra_repr(self) -> str:
        return (
            f"num_tracks={self.num_tracks}, goal_dim={self.goal_dim}, grid_dim={self.grid_dim}, step={self.step}, "
            f"n_recursive={self.n_recursive}, feedback={self.feedback}, c={self.c}, q_scale={self.q_scale:g}, "
            f"threshold={self.threshold}, handover={self.handover!r}, anchor={self.anchor!r}, "
            f"done_tracks={int(self.track_done.sum())}/{self.num_tracks}"
        )
