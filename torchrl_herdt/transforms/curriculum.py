"""Curriculum goals from decision trees with critic feedback (HERDT, paper Sect. 3.2, Eq. 7)."""
from __future__ import annotations

import collections
import math
import warnings
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_herdt.goals import SparseGoalReward, goal_distance

__all__ = ["CurriculumGoalTransform"]

# Private key under which the curriculum goal travels past the base env during a step
# (see ``_inv_call``): the base env always sees its own goal, whatever it reads.
_STASH_KEY = "_curriculum_goal"


def _module_device(module) -> torch.device | None:
    for tensor in module.parameters():
        return tensor.device
    for tensor in module.buffers():
        return tensor.device
    return None


def _keys_of(td: TensorDictBase) -> set:
    return {unravel_key(k) for k in td.keys(include_nested=True, leaves_only=True)}


def _set_like(td: TensorDictBase, key: NestedKey, value: torch.Tensor) -> None:
    """Sets ``value`` at ``key`` in the shape and dtype of the entry there, float32 if none."""
    old = td.get(key, None)
    if old is None:
        td.set(key, value.to(torch.float32))
    else:
        td.set(key, value.reshape(old.shape).to(old.dtype))


class CurriculumGoalTransform(Transform):
    """Replaces the env's desired goal by a curriculum goal proposed by decision trees.

    The curriculum holds ``K`` *tracks* (one per tree of the :class:`TreePolicy`). Track ``k``
    goes from ``starts[k]`` to ``targets[k]`` through a current point ``p_k`` (a buffer, carried
    across episodes). Each reset takes the next track in round-robin order (episode ``i`` of
    the env, counted over all its batch entries, gets track ``i mod K``; envs that reset
    together get consecutive tracks in the order of their flattened batch index). For that
    track:

    - ``kappa = p + step * e_a`` with ``a = tree_k(grid(p))`` (the paper's Table 2 unit
      vector). With ``n_recursive = n > 1`` the tree is applied recursively,
      ``g_1 = p + step * e(tree(p))``, ``g_{i+1} = g_i + step * e(tree(g_i))`` and
      ``kappa = mean(g_1, ..., g_n)`` (intermediate goals are not clipped).
    - Feedback (paper Eq. 7): ``Q = critic(s0, actor(s0, kappa), kappa)`` on the reset
      observation ``s0``, ``Q' = clip(Q / q_scale, -1, 0)``, ``factor = |c - Q'|`` (``c=-1``
      gives ``1 + Q'`` in ``[0, 1]``: a confident critic moves the goal a full step, a
      pessimistic one keeps it near ``p``). With ``feedback=False`` the factor is 1.
    - ``nu = p + (kappa - p) * factor``, clipped to the box spanned by the track's start and
      target; ``p <- nu``.

    ``desired_goal`` is ``nu`` for the whole episode, the env's own goal is kept under
    ``env_goal_key``, and reward and success are recomputed against ``nu`` at every step with
    ``reward_fn``. Once ``p`` lies within ``threshold`` of its target the track is *done* and
    its episodes use the env's own desired goal (hand-over; reward is still recomputed by
    ``reward_fn``, against that goal).

    If the goal has more coordinates than the trees' grid (FetchPush/Slide: a 3-D goal and a
    2-D table-plane grid), the grid reads the first ``grid.dim`` coordinates, the trees move
    only those, and the remaining coordinates of ``p`` (hence of every curriculum goal) are
    the track's target's.

    In eval mode (``transform.eval()``) everything passes through unchanged: the env's own
    goal, reward and success; only ``env_goal_key`` (a copy of the env's goal) is added so the
    specs hold. **TorchRL puts every transform in eval mode when it is attached to a
    ``TransformedEnv`` or a ``Compose``: call ``env.train()`` (or ``transform.train()``) to
    hand out curriculum goals.** A one-time warning is issued if a reset happens in eval mode
    before the transform was ever switched to training mode.

    Placement: the transform reads the live ``actor``/``critic`` (held by reference, not as
    submodules: they are neither saved in its ``state_dict`` nor moved by ``.to``) and keeps
    one curriculum for all envs of a batch. Put it *outside* batched envs —
    ``TransformedEnv(ParallelEnv(n, make_env), CurriculumGoalTransform(...))`` or around a
    ``SerialEnv`` — in the process that trains the networks. Inside the workers of a
    ``ParallelEnv`` each worker would hold a stale copy of the networks and its own
    curriculum.

    State (buffers, in ``state_dict`` together with the trees): ``starts``, ``targets``,
    ``current`` (the points ``p``), ``track_done``, ``last_goal`` and ``last_q`` (the last goal
    handed out per track and its critic value, NaN before the first), ``track_episodes``
    (episodes per track) and ``episode_count``. Loading a state dict continues the curriculum
    exactly (same next track, same points).

    Args:
        tree_policy (TreePolicy): the trees, with ``act(position, track) -> (action,
            direction)`` and ``num_tracks``; its grid's dimension must not exceed the goal's.
        starts (torch.Tensor): track starts, float ``[K, D]`` in goal space (D = goal dim).
        targets (torch.Tensor): track targets, float ``[K, D]``.

    Keyword Args:
        actor (TensorDictModuleBase, optional): the current (deterministic) actor, reading the
            observation and goal keys and writing the action. Required when
            ``feedback=True``.
        critic (TensorDictModuleBase, optional): the current critic, reading observation, goal
            and action and writing ``value_key`` ``[*B, 1]``. Required when ``feedback=True``.
        step (float): curriculum step in goal-space units (metres for Fetch). Defaults to
            ``0.01`` (the authors'; ``0.015`` for FetchSlide).
        n_recursive (int): number of recursive tree goals averaged into ``kappa``. Defaults
            to ``1``.
        feedback (bool): scale the step by the critic's Q (Eq. 7). Defaults to ``True``.
        c (float): the constant of ``|c - Q'|``. Defaults to ``-1.0``.
        gamma (float): discount used for the default ``q_scale``. Defaults to ``0.98``.
        q_scale (float, optional): Q is divided by it before clipping to ``[-1, 0]``.
            Defaults to ``1 / (1 - gamma)``; ``1.0`` is Eq. 7 literally.
        handover (str): when a track is done: ``"cell"`` (``p`` within ``threshold`` of its
            target, or in the target's grid cell, where the tree's walk ends) or
            ``"distance"`` (only within ``threshold``, DESIGN 4.7 literally; with the authors'
            10 cm cells 35 of 50 FetchPush tracks then circle their targets forever,
            benchmarks/RESULTS.md). Defaults to ``"cell"``.
        anchor (str): where a track's goal is handed out: ``"track"`` (the point ``p`` itself,
            DESIGN 4.7) or ``"episode"`` (``p - start`` added to the episode's own achieved goal
            at reset, so the curriculum's progress starts from where this episode's object
            is; the feedback Q is evaluated at that goal). Defaults to ``"track"``.
        threshold (float): hand-over distance to the target, and the threshold of the default
            reward. Defaults to ``0.05``.
        reward_fn (callable, optional): ``reward_fn(achieved_goal, goal) -> reward [...]``; its
            ``.success(achieved_goal, goal)`` gives success when it has one (else
            ``distance <= threshold``). Defaults to ``SparseGoalReward(threshold)``.
        observation_key (NestedKey): defaults to ``"observation"``.
        achieved_goal_key (NestedKey): defaults to ``"achieved_goal"``.
        desired_goal_key (NestedKey): the goal key the policy and the critic read. Defaults to
            ``"desired_goal"``.
        env_goal_key (NestedKey): where the env's own goal is kept. Defaults to
            ``"env_desired_goal"``.
        reward_key (NestedKey): defaults to ``"reward"``.
        success_key (NestedKey, optional): success (float, ``1.0`` at the goal): recomputed
            against the curriculum goal when the env reports it, and added (computed from
            ``reward_fn``'s success against the episode's goal, the env's own in eval mode)
            when the env does not. ``None``: neither. Defaults to ``"is_success"``.
        value_key (NestedKey, optional): the critic's output. Defaults to the critic's only
            ``out_keys`` entry, else ``"state_action_value"``.
        track_key (NestedKey, optional): if given, the track of each env's episode is written
            there (int64 ``[*B]``, ``-1`` in eval mode). Defaults to ``None`` (not written).
        log_size (int): how many resets :meth:`pop_issued_goals` remembers. Defaults to
            ``100_000``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_herdt.envs.point import PointGoalEnv
        >>> from torchrl_herdt.modules.tree_policy import TreePolicy
        >>> from torchrl_herdt.trees.goal_grid import GoalGrid
        >>> from torchrl_herdt.trees.tree import DecisionTree
        >>> z = torch.zeros(2, 1, dtype=torch.long)  # two single-leaf trees: always +x
        >>> tree = DecisionTree(z, z, z, z - 1, z - 2, torch.zeros(2, 2, dtype=torch.long),
        ...                     torch.zeros(2, dtype=torch.long), input_dim=2)
        >>> trees = TreePolicy(tree, GoalGrid([-1.0, -1.0], 0.1))
        >>> t = CurriculumGoalTransform(
        ...     trees, starts=torch.zeros(2, 2), targets=torch.tensor([[0.5, 0.0], [0.0, 0.0]]),
        ...     feedback=False, step=0.1)  # feedback=True also takes actor=..., critic=...
        >>> env = TransformedEnv(PointGoalEnv(2, seed=0), t)
        >>> env = env.train()  # TorchRL attaches transforms in eval mode
        >>> env.reset()["desired_goal"]
        tensor([0.1000, 0.0000])
        >>> t.track_done.tolist()  # track 1 starts on its target
        [False, True]
    """

    def __init__(
        self,
        tree_policy: nn.Module,
        starts: torch.Tensor,
        targets: torch.Tensor,
        *,
        actor: Callable | None = None,
        critic: Callable | None = None,
        step: float = 0.01,
        n_recursive: int = 1,
        feedback: bool = True,
        c: float = -1.0,
        gamma: float = 0.98,
        q_scale: float | None = None,
        threshold: float = 0.05,
        handover: str = "cell",
        anchor: str = "track",
        reward_fn: Callable | None = None,
        observation_key: NestedKey = "observation",
        achieved_goal_key: NestedKey = "achieved_goal",
        desired_goal_key: NestedKey = "desired_goal",
        env_goal_key: NestedKey = "env_desired_goal",
        reward_key: NestedKey = "reward",
        success_key: NestedKey | None = "is_success",
        value_key: NestedKey | None = None,
        track_key: NestedKey | None = None,
        log_size: int = 100_000,
    ) -> None:
        observation_key = unravel_key(observation_key)
        achieved_goal_key = unravel_key(achieved_goal_key)
        desired_goal_key = unravel_key(desired_goal_key)
        env_goal_key = unravel_key(env_goal_key)
        reward_key = unravel_key(reward_key)
        success_key = unravel_key(success_key) if success_key is not None else None
        track_key = unravel_key(track_key) if track_key is not None else None
        out_keys = [desired_goal_key, env_goal_key, reward_key]
        if success_key is not None:
            out_keys.append(success_key)
        if track_key is not None:
            out_keys.append(track_key)
        super().__init__(
            in_keys=[observation_key, achieved_goal_key, desired_goal_key], out_keys=out_keys
        )
        if env_goal_key == desired_goal_key:
            raise ValueError(
                f"env_goal_key must differ from desired_goal_key, both are {desired_goal_key!r}."
            )

        # ---- hyperparameters
        step = float(step)
        if not (step > 0 and math.isfinite(step)):
            raise ValueError(f"step must be a positive finite number, got {step}.")
        if isinstance(n_recursive, bool) or int(n_recursive) != n_recursive or n_recursive < 1:
            raise ValueError(f"n_recursive must be an integer >= 1, got {n_recursive!r}.")
        gamma = float(gamma)
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {gamma}.")
        if q_scale is None:
            q_scale = 1.0 / (1.0 - gamma)
        q_scale = float(q_scale)
        if not (q_scale > 0 and math.isfinite(q_scale)):
            raise ValueError(f"q_scale must be a positive finite number, got {q_scale}.")
        threshold = float(threshold)
        if not threshold > 0:
            raise ValueError(f"threshold must be positive, got {threshold}.")
        if handover not in ("distance", "cell"):
            raise ValueError(f"handover must be 'distance' or 'cell', got {handover!r}.")
        self.handover = handover
        if anchor not in ("track", "episode"):
            raise ValueError(f"anchor must be 'track' or 'episode', got {anchor!r}.")
        self.anchor = anchor
        c = float(c)
        if not math.isfinite(c):
            raise ValueError(f"c must be finite, got {c}.")
        if int(log_size) < 1:
            raise ValueError(f"log_size must be >= 1, got {log_size}.")
        if reward_fn is None:
            reward_fn = SparseGoalReward(threshold)
        elif not callable(reward_fn):
            raise TypeError(f"reward_fn must be callable, got {type(reward_fn).__name__}.")
        self.step = step
        self.n_recursive = int(n_recursive)
        self.feedback = bool(feedback)
        self.c = c
        self.gamma = gamma
        self.q_scale = q_scale
        self.threshold = threshold
        self.reward_fn = reward_fn
        self.observation_key = observation_key
        self.achieved_goal_key = achieved_goal_key
        self.desired_goal_key = desired_goal_key
        self.env_goal_key = env_goal_key
        self.reward_key = reward_key
        self.success_key = success_key
        self.track_key = track_key

        # ---- tracks
        starts = torch.as_tensor(starts)
        targets = torch.as_tensor(targets)
        if starts.ndim != 2 or targets.shape != starts.shape:
            raise ValueError(
                "starts and targets must both have shape [K, D] (tracks x goal dim), got "
                f"{tuple(starts.shape)} and {tuple(targets.shape)}."
            )
        if starts.shape[0] < 1 or starts.shape[1] < 1:
            raise ValueError(f"starts must hold at least one track of dim >= 1, got {tuple(starts.shape)}.")
        if not starts.is_floating_point():
            starts = starts.float()
        targets = targets.to(starts.dtype)
        if not (torch.isfinite(starts).all() and torch.isfinite(targets).all()):
            raise ValueError("starts and targets must be finite.")
        num_tracks, goal_dim = starts.shape

        # ---- trees
        if not hasattr(tree_policy, "act") or not callable(tree_policy.act):
            raise TypeError(
                "tree_policy must have an act(position, track) -> (action, direction) method "
                f"(a TreePolicy), got {type(tree_policy).__name__}."
            )
        tree_tracks = int(getattr(tree_policy, "num_tracks", num_tracks))
        if tree_tracks not in (1, num_tracks):
            raise ValueError(
                f"the tree policy holds {tree_tracks} tracks but starts/targets define "
                f"{num_tracks}: they must match (or the tree policy must hold a single tree)."
            )
        self._shared_tree = tree_tracks == 1 and num_tracks > 1
        grid = getattr(tree_policy, "grid", None)
        grid_dim = int(grid.dim) if grid is not None and hasattr(grid, "dim") else goal_dim
        if grid_dim > goal_dim:
            raise ValueError(
                f"the tree policy's grid has {grid_dim} dims but the goals (starts/targets) have "
                f"{goal_dim}: the grid dimension must not exceed the goal dimension."
            )
        self.grid_dim = grid_dim
        if isinstance(tree_policy, nn.Module):
            self.tree_policy = tree_policy
        else:
            self.__dict__["tree_policy"] = tree_policy

        # ---- networks (held by reference: the recipe trains and saves them)
        self.set_networks(actor, critic, value_key=value_key)

        # ---- curriculum state
        current = starts.clone()
        current[:, grid_dim:] = targets[:, grid_dim:]
        self.register_buffer("starts", starts.clone())
        self.register_buffer("targets", targets.clone())
        self.register_buffer("current", current)
        self.register_buffer("track_done", self._reached(current, targets))
        self.register_buffer("last_goal", torch.full_like(starts, float("nan")))
        self.register_buffer("last_q", torch.full((num_tracks,), float("nan"), dtype=starts.dtype))
        self.register_buffer("track_episodes", torch.zeros(num_tracks, dtype=torch.long))
        self.register_buffer("episode_count", torch.zeros((), dtype=torch.long))
        self.__dict__["_issued"] = collections.deque(maxlen=int(log_size))
        self.__dict__["_ever_trained"] = False

    # ------------------------------------------------------------------ public helpers
    @property
    def num_tracks(self) -> int:
        """Number of curriculum tracks ``K``."""
        return self.starts.shape[0]

    @property
    def goal_dim(self) -> int:
        """Goal dimension ``D``."""
        return self.starts.shape[1]

    @property
    def actor(self):
        """The actor used for the feedback (not a submodule)."""
        return self.__dict__["_actor"]

    @property
    def critic(self):
        """The critic used for the feedback (not a submodule)."""
        return self.__dict__["_critic"]

    def set_networks(self, actor, critic, *, value_key: NestedKey | None = None) -> None:
        """Sets the actor and critic read by the feedback (e.g. after rebuilding them).

        Args:
            actor (TensorDictModuleBase or None): the deterministic actor.
            critic (TensorDictModuleBase or None): the critic.

        Keyword Args:
            value_key (NestedKey, optional): the critic's output key. Defaults to the critic's
                only ``out_keys`` entry, else ``"state_action_value"``.
        """
        if self.feedback and (actor is None or critic is None):
            raise ValueError(
                "feedback=True needs both an actor and a critic (got "
                f"actor={type(actor).__name__}, critic={type(critic).__name__}); pass them or "
                "set feedback=False."
            )
        for name, net in (("actor", actor), ("critic", critic)):
            if net is not None and not callable(net):
                raise TypeError(f"{name} must be a callable TensorDictModule, got {type(net).__name__}.")
        if value_key is None:
            out_keys = list(getattr(critic, "out_keys", []) or [])
            value_key = out_keys[0] if len(out_keys) == 1 else "state_action_value"
        # nn.Module.__setattr__ would register them as submodules; keep plain references.
        self.__dict__["_actor"] = actor
        self.__dict__["_critic"] = critic
        self.value_key = unravel_key(value_key)

    def pop_issued_goals(self) -> TensorDict:
        """Returns the goals handed out since the last call, and forgets them.

        Returns:
            a ``TensorDict`` of batch ``[N]`` (one row per episode, in reset order) with
            ``"episode"`` (global episode index, int64), ``"track"`` (int64), ``"goal"``
            (``[N, D]``, the desired goal of the episode), ``"q"`` (the critic's Q at kappa,
            NaN without feedback or on hand-over), ``"factor"`` (the step factor) and
            ``"handover"`` (bool: the track was done and the env's goal was used).
        """
        rows = list(self._issued)
        self._issued.clear()
        if not rows:
            dtype, device = self.starts.dtype, self.starts.device
            return TensorDict(
                episode=torch.zeros(0, dtype=torch.long, device=device),
                track=torch.zeros(0, dtype=torch.long, device=device),
                goal=torch.zeros(0, self.goal_dim, dtype=dtype, device=device),
                q=torch.zeros(0, dtype=dtype, device=device),
                factor=torch.zeros(0, dtype=dtype, device=device),
                handover=torch.zeros(0, dtype=torch.bool, device=device),
                batch_size=[0],
            )
        return torch.cat(rows, 0)

    def train(self, mode: bool = True):
        if mode:
            self.__dict__["_ever_trained"] = True
        return super().train(mode)

    # ------------------------------------------------------------------ curriculum core
    def _act(self, position: torch.Tensor, tracks: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            if self._shared_tree:
                _, direction = self.tree_policy.act(position)
            else:
                _, direction = self.tree_policy.act(position, tracks)
        if direction.shape != position.shape:
            raise ValueError(
                f"tree_policy.act returned a direction of shape {tuple(direction.shape)} for "
                f"positions of shape {tuple(position.shape)}."
            )
        return direction.to(position.dtype)

    def _reached(self, p: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
        """Whether each point has reached its track's target (the hand-over test)."""
        reached = goal_distance(p, targets) <= self.threshold
        if self.handover == "cell":
            # A tree's walk ends when the grid cell of its target is reached: inside that cell
            # its action carries no information, and with cells wider than the threshold
            # (the authors' 10 cm) p could circle the target without ever getting within it.
            grid, d = self.tree_policy.grid, self.grid_dim
            same_cell = (grid.to_cell(p[..., :d]) == grid.to_cell(targets[..., :d])).all(-1)
            reached = reached | same_cell
        return reached

    def _propose(self, p: torch.Tensor, tracks: torch.Tensor) -> torch.Tensor:
        """kappa: mean of the n recursive tree goals from p."""
        goal = p
        total = torch.zeros_like(p)
        for _ in range(self.n_recursive):  # n is a small hyperparameter, not a batch dim
            goal = goal + self.step * self._act(goal, tracks)
            total = total + goal
        return total / self.n_recursive

    def _critic_value(self, td_s0: TensorDictBase, kappa: torch.Tensor) -> torch.Tensor:
        """Q = critic(s0, actor(s0, kappa), kappa), shape [m]."""
        actor, critic = self.actor, self.critic
        td = td_s0.clone(False)
        td.set(self.desired_goal_key, kappa)
        device = _module_device(critic) if isinstance(critic, nn.Module) else None
        if device is not None and td.device != device:
            td = td.to(device)
        for name, net in (("actor", actor), ("critic", critic)):
            missing = [k for k in getattr(net, "in_keys", []) if unravel_key(k) not in _keys_of(td)]
            if missing:
                raise KeyError(
                    f"the {name} reads {missing}, missing from the env's reset output (keys: "
                    f"{sorted(map(str, _keys_of(td)))}): the networks do not fit the env."
                )
            with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
                out = net(td)
            if isinstance(out, TensorDictBase):
                td = out
        q = td.get(self.value_key, None)
        m = kappa.shape[0]
        if q is None:
            raise KeyError(f"the critic did not write {self.value_key!r} (value_key).")
        if q.shape not in (torch.Size([m, 1]), torch.Size([m])):
            raise ValueError(
                f"the critic's {self.value_key!r} has shape {tuple(q.shape)}, expected "
                f"[{m}, 1] (one Q per resetting env)."
            )
        q = q.reshape(m).to(device=kappa.device, dtype=kappa.dtype)
        if torch.isnan(q).any():
            raise ValueError(
                f"the critic returned NaN Q-values for curriculum goals {kappa[torch.isnan(q)].tolist()}."
            )
        return q

    def _advance(self, tracks: torch.Tensor, td_s0: TensorDictBase, env_goal: torch.Tensor):
        """Goals for distinct ``tracks`` (one reset each); updates the curriculum state."""
        m = tracks.shape[0]
        done = self.track_done[tracks]
        goals = env_goal.to(self.starts.dtype).clone()
        q_all = torch.full((m,), float("nan"), dtype=goals.dtype, device=goals.device)
        factor_all = torch.full_like(q_all, float("nan"))
        active = (~done).nonzero().squeeze(-1)
        if active.numel():
            tr = tracks[active]
            p = self.current[tr]
            kappa = self._propose(p, tr)
            if self.anchor == "episode":
                # the track's progress, applied from where this episode's achieved goal starts
                shift = td_s0[active].get(self.achieved_goal_key).to(p.dtype) - self.starts[tr]
            else:
                shift = torch.zeros_like(p)
            if self.feedback:
                q = self._critic_value(td_s0[active], kappa + shift)
                q_norm = (q / self.q_scale).clamp(-1.0, 0.0)
                factor = (self.c - q_norm).abs()
                q_all[active] = q
            else:
                factor = torch.ones(active.shape[0], dtype=p.dtype, device=p.device)
            nu = p + (kappa - p) * factor.unsqueeze(-1)
            low = torch.minimum(self.starts[tr], self.targets[tr])
            high = torch.maximum(self.starts[tr], self.targets[tr])
            nu = torch.maximum(torch.minimum(nu, high), low)
            self.current[tr] = nu
            self.track_done[tr] = self._reached(nu, self.targets[tr])
            goals[active] = nu + shift
            factor_all[active] = factor
        self.last_goal[tracks] = goals
        self.last_q[tracks] = q_all
        self.track_episodes[tracks] += 1
        return goals, q_all, factor_all, done

    # ------------------------------------------------------------------ env hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        env_goal = tensordict_reset.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's reset output has no {self.desired_goal_key!r} "
                f"(desired_goal_key); keys: {sorted(map(str, _keys_of(tensordict_reset)))}."
            )
        if env_goal.shape[-1] != self.goal_dim:
            raise ValueError(
                f"the env's {self.desired_goal_key!r} has {env_goal.shape[-1]} dims but the "
                f"curriculum goals (starts/targets) have {self.goal_dim}."
            )
        batch_shape = env_goal.shape[:-1]
        tensordict_reset.set(self.env_goal_key, env_goal.clone())
        if not self.training:
            if not self._ever_trained:
                self.__dict__["_ever_trained"] = True  # warn once
                warnings.warn(
                    "CurriculumGoalTransform is in eval mode and passes the env's goals through "
                    "(TorchRL puts transforms in eval mode when attaching them): call "
                    "env.train() to hand out curriculum goals.",
                    stacklevel=2,
                )
            if self.track_key is not None:
                tensordict_reset.set(
                    self.track_key, torch.full(batch_shape, -1, dtype=torch.long, device=env_goal.device)
                )
            self._add_missing_success(tensordict_reset, env_goal)
            return tensordict_reset

        for key in (self.achieved_goal_key,) + ((self.observation_key,) if self.feedback else ()):
            if tensordict_reset.get(key, None) is None:
                raise KeyError(
                    f"CurriculumGoalTransform: the env's reset output has no {key!r}; keys: "
                    f"{sorted(map(str, _keys_of(tensordict_reset)))}."
                )
        reset = tensordict.get(self._reset_key, None) if tensordict is not None else None
        if reset is None:
            mask = torch.ones(batch_shape, dtype=torch.bool, device=env_goal.device)
        else:
            mask = reset.reshape(*batch_shape, -1).any(-1)
        flat_idx = mask.reshape(-1).nonzero().squeeze(-1)
        n = flat_idx.numel()
        goals = env_goal.reshape(-1, self.goal_dim).clone()
        tracks_flat = torch.full((goals.shape[0],), -1, dtype=torch.long, device=goals.device)
        if n:
            dev = self.starts.device
            td_flat = tensordict_reset.reshape(-1)[flat_idx.to(tensordict_reset.device)]
            episodes = self.episode_count + torch.arange(n, device=dev)
            tracks = episodes % self.num_tracks
            idx = flat_idx.to(dev)
            # More resets than tracks at once: each round takes distinct tracks, so that a
            # track's second episode starts from the point its first one left.
            logs = []
            for lo in range(0, n, self.num_tracks):
                sl = slice(lo, lo + self.num_tracks)
                g, q, f, handover = self._advance(tracks[sl], td_flat[sl], env_goal.reshape(-1, self.goal_dim)[idx[sl]])
                goals[idx[sl]] = g.to(goals.dtype)
                logs.append((g, q, f, handover))
            tracks_flat[idx] = tracks
            self.episode_count += n
            self._issued.append(
                TensorDict(
                    episode=episodes.clone(),
                    track=tracks.clone(),
                    goal=torch.cat([x[0] for x in logs]),
                    q=torch.cat([x[1] for x in logs]),
                    factor=torch.cat([x[2] for x in logs]),
                    handover=torch.cat([x[3] for x in logs]),
                    batch_size=[n],
                )
            )
        goals = goals.reshape(env_goal.shape).to(env_goal.dtype)
        tensordict_reset.set(self.desired_goal_key, goals)
        if self.track_key is not None:
            tensordict_reset.set(self.track_key, tracks_flat.reshape(batch_shape))
        if self.success_key is not None:
            success = self._success(tensordict_reset.get(self.achieved_goal_key), goals)
            _set_like(tensordict_reset, self.success_key, success)
        return tensordict_reset

    @property
    def _reset_key(self) -> NestedKey:
        """The partial-reset mask the env uses (its parent's reset key; ``"_reset"`` unattached)."""
        parent = self.parent
        keys = getattr(parent, "reset_keys", None) if parent is not None else None
        return keys[0] if keys else "_reset"

    def _add_missing_success(self, td: TensorDictBase, goal: torch.Tensor) -> None:
        """Writes success against ``goal`` where the env reports none (the spec promises it)."""
        if self.success_key is None or td.get(self.success_key, None) is not None:
            return
        achieved = td.get(self.achieved_goal_key, None)
        if achieved is None:
            raise KeyError(
                f"CurriculumGoalTransform adds {self.success_key!r} (success_key), computed from "
                f"{self.achieved_goal_key!r}, which the env's output lacks; pass success_key=None."
            )
        td.set(self.success_key, self._success(achieved, goal).to(torch.float32))

    def _success(self, achieved: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        success_fn = getattr(self.reward_fn, "success", None)
        if success_fn is not None:
            return success_fn(achieved, goal)
        return goal_distance(achieved, goal) <= self.threshold

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase:
        # The base env steps with its own goal (an env keeping its goal in the tensordict
        # must not adopt the curriculum goal); the curriculum goal rides along privately.
        if self.training:
            env_goal = tensordict.get(self.env_goal_key, None)
            goal = tensordict.get(self.desired_goal_key, None)
            if env_goal is not None and goal is not None:
                tensordict.set(_STASH_KEY, goal)
                tensordict.set(self.desired_goal_key, env_goal)
        return tensordict

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        env_goal = next_tensordict.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's step output has no {self.desired_goal_key!r} "
                "(desired_goal_key)."
            )
        next_tensordict.set(self.env_goal_key, env_goal.clone())
        if self.track_key is not None:
            track = tensordict.get(self.track_key, None)
            if track is None or not self.training:
                track = torch.full(env_goal.shape[:-1], -1, dtype=torch.long, device=env_goal.device)
            next_tensordict.set(self.track_key, track.clone())
        if not self.training:
            self._add_missing_success(next_tensordict, env_goal)
            return next_tensordict
        goal = tensordict.get(_STASH_KEY, None)
        if goal is None:
            goal = tensordict.get(self.desired_goal_key, None)
        if goal is None:
            raise KeyError(
                f"CurriculumGoalTransform: the input of env.step has no {self.desired_goal_key!r}: "
                "the curriculum goal of the episode travels in it (step from the output of "
                "env.reset()/the previous step)."
            )
        goal = goal.to(env_goal.dtype).clone()
        next_tensordict.set(self.desired_goal_key, goal)
        achieved = next_tensordict.get(self.achieved_goal_key, None)
        if achieved is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's step output has no {self.achieved_goal_key!r} "
                "(achieved_goal_key)."
            )
        old_reward = next_tensordict.get(self.reward_key, None)
        if old_reward is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's step output has no {self.reward_key!r} (reward_key)."
            )
        reward, success = self._reward_and_success(achieved, goal, self.success_key is not None)
        next_tensordict.set(self.reward_key, reward.reshape(old_reward.shape).to(old_reward.dtype))
        if self.success_key is not None:
            _set_like(next_tensordict, self.success_key, success)
        return next_tensordict

    def _reward_and_success(self, achieved, goal, need_success: bool):
        if type(self.reward_fn) is SparseGoalReward:
            # one distance for both (the hot path of every step)
            success = self.reward_fn.success(achieved, goal)
            return success.to(achieved.dtype) - 1.0, success
        reward = self.reward_fn(achieved, goal)
        success = self._success(achieved, goal) if need_success else None
        return reward, success

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key in (self.observation_key, self.achieved_goal_key, self.desired_goal_key):
            if key not in observation_spec.keys(True, True):
                raise KeyError(
                    f"CurriculumGoalTransform needs {key!r} in the env's observation spec; it has "
                    f"{sorted(map(str, observation_spec.keys(True, True)))}."
                )
        goal_spec = observation_spec[self.desired_goal_key]
        for key in (self.achieved_goal_key, self.desired_goal_key):
            dim = observation_spec[key].shape[-1]
            if dim != self.goal_dim:
                raise ValueError(
                    f"the env's {key!r} has {dim} dims but the curriculum goals (starts/targets) "
                    f"have {self.goal_dim}."
                )
        if self.env_goal_key in observation_spec.keys(True, True):
            raise KeyError(
                f"env_goal_key {self.env_goal_key!r} is already an observation of the env; choose "
                "another env_goal_key."
            )
        observation_spec[self.env_goal_key] = goal_spec.clone()
        if self.success_key is not None and self.success_key not in observation_spec.keys(True, True):
            # the env reports no success: the transform adds it (float, 1.0 at the goal)
            observation_spec[self.success_key] = Unbounded(
                shape=observation_spec.shape, dtype=torch.float32, device=goal_spec.device
            )
        if self.track_key is not None:
            observation_spec[self.track_key] = Unbounded(
                shape=observation_spec.shape, dtype=torch.long, device=goal_spec.device
            )
        return observation_spec

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        if self.reward_key not in reward_spec.keys(True, True):
            raise KeyError(
                f"CurriculumGoalTransform recomputes {self.reward_key!r} (reward_key), which the env's "
                f"reward spec lacks; it has {sorted(map(str, reward_spec.keys(True, True)))}."
            )
        return reward_spec

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_tracks={self.num_tracks}, goal_dim={self.goal_dim}, "
            f"grid_dim={self.grid_dim}, step={self.step}, n_recursive={self.n_recursive}, "
            f"feedback={self.feedback}, c={self.c}, q_scale={self.q_scale:g}, "
            f"threshold={self.threshold}, handover={self.handover!r}, anchor={self.anchor!r}, reward_fn={self.reward_fn!r}, "
            f"desired_goal_key={self.desired_goal_key!r}, env_goal_key={self.env_goal_key!r}, "
            f"done_tracks={int(self.track_done.sum())}/{self.num_tracks})"
        )
