"""Curriculum goals from decision trees with critic feedback (HERDT, paper Sect. 3.2, Eq. 7)."""

from __future__ import annotations

import collections
from typing import Callable

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.data import Composite, Unbounded

from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.modules.tree_curriculum import TreeCurriculum
from torchrl_herdt.transforms._critic_feedback import check_feedback_networks, default_value_key, goal_values
from torchrl_herdt.transforms._goal_override import GoalOverrideTransform, keys_of, set_like

__all__ = ["CurriculumGoalTransform"]

# Private key under which the curriculum goal travels past the base env during a step
# (see ``_inv_call``): the base env always sees its own goal, whatever it reads.
_STASH_KEY = "_curriculum_goal"


def _from_curriculum(name: str) -> property:
    return property(lambda self: getattr(self.curriculum, name), doc=f"The curriculum's ``{name}``.")


class CurriculumGoalTransform(GoalOverrideTransform):
    """Replaces the env's desired goal by a curriculum goal proposed by decision trees.

    A thin env adapter around a :class:`~torchrl_herdt.modules.TreeCurriculum` (``.curriculum``,
    where the tracks, their arithmetic and their state live; the docs there give Eq. 7): at
    every reset each resetting env takes the next track in round-robin order (episode ``i`` of
    the env, counted over all its batch entries, gets track ``i mod K``; envs that reset
    together get consecutive tracks in the order of their flattened batch index), the critic
    values the proposed goal on the reset observation ``s0`` (``Q = critic(s0, actor(s0,
    kappa), kappa)``), and the track's new point becomes the episode's goal.

    ``desired_goal`` is that goal for the whole episode, the env's own goal is kept under
    ``env_goal_key``, and reward and success are recomputed against it at every step with
    ``reward_fn``. A track that has reached its target is *done*: its episodes use the env's
    own desired goal (hand-over; reward is still recomputed by ``reward_fn``).

    **Frozen** (:meth:`freeze`, or ``frozen=True``), everything passes through unchanged: the
    env's own goal, reward and success; only ``env_goal_key`` (a copy of the env's goal) is
    added so the specs hold, and the curriculum does not move. :meth:`unfreeze` resumes it.
    The switch is independent of ``nn.Module`` train/eval (which TorchRL sets when it attaches
    a transform): a recipe freezes the curriculum during its random-action warm-up.

    Placement: the transform reads the live ``actor``/``critic`` (held by reference, not as
    submodules: they are neither saved in its ``state_dict`` nor moved by ``.to``) and keeps
    one curriculum for all envs of a batch. Put it *outside* batched envs —
    ``TransformedEnv(ParallelEnv(n, make_env), CurriculumGoalTransform(...))`` or around a
    ``SerialEnv`` — in the process that trains the networks. Inside the workers of a
    ``ParallelEnv`` each worker would hold a stale copy of the networks and its own
    curriculum.

    State: the curriculum's buffers and the trees (``state_dict`` keys ``curriculum.*``); the
    transform reads them through (``starts``, ``targets``, ``current``, ``track_done``,
    ``last_goal``, ``last_q``, ``track_episodes``, ``episode_count``). Loading a state dict
    continues the curriculum exactly (same next track, same points).

    Args:
        tree_policy (TreePolicy): the trees (any ``TensorDictModule`` with
            :class:`~torchrl_herdt.modules.TreePolicy`'s keys, see
            :class:`~torchrl_herdt.modules.TreeCurriculum`); its grid's dimension must not
            exceed the goal's.
        starts (torch.Tensor): track starts, float ``[K, D]`` in goal space (D = goal dim).
        targets (torch.Tensor): track targets, float ``[K, D]``.

    Keyword Args:
        actor (TensorDictModuleBase, optional): the current (deterministic) actor, reading the
            observation and goal keys and writing the action. Required when
            ``feedback=True``.
        critic (TensorDictModuleBase, optional): the current critic, reading observation, goal
            and action and writing ``value_key`` ``[*B, 1]``. With ``feedback=True`` either
            ``actor`` and ``critic`` or ``value_fn`` is required.
        value_fn (callable, optional): ``value_fn(tensordict) -> Q`` (``[*B]`` or ``[*B, 1]``),
            the value of the reset observation under the goal written at ``desired_goal_key``
            and the policy's action: the feedback for a loss that trains copies of its
            Q-networks (TD3's and SAC's heads), e.g.
            :class:`~torchrl_herdt.objectives.LossQValue` ``(loss)``, which reads the
            parameters the loss trains. Held by reference, as ``actor``/``critic``; excludes
            them.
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
            benchmarks/studies/warm-up.md). Defaults to ``"cell"``.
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
            ``reward_fn``'s success against the episode's goal, the env's own while frozen)
            when the env does not. ``None``: neither. Defaults to ``"is_success"``.
        frozen (bool): start frozen (see above). Defaults to ``False``.
        value_key (NestedKey, optional): the critic's output. Defaults to the critic's only
            ``out_keys`` entry, else ``"state_action_value"``.
        track_key (NestedKey, optional): if given, the track of each env's episode is written
            there (int64 ``[*B]``, ``-1`` while frozen). Defaults to ``None`` (not written).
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
        >>> env.reset()["desired_goal"]
        tensor([0.1000, 0.0000])
        >>> t.track_done.tolist()  # track 1 starts on its target
        [False, True]
        >>> t = t.freeze()
        >>> env_goal = env.reset()["desired_goal"]  # the env's own goal
        >>> t.current  # frozen: the tracks did not move
        tensor([[0.1000, 0.0000],
                [0.0000, 0.0000]])
    """

    _stash_key = _STASH_KEY

    def __init__(
        self,
        tree_policy: nn.Module,
        starts: torch.Tensor,
        targets: torch.Tensor,
        *,
        actor: Callable | None = None,
        critic: Callable | None = None,
        value_fn: Callable | None = None,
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
        frozen: bool = False,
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
        super().__init__(in_keys=[observation_key, achieved_goal_key, desired_goal_key], out_keys=out_keys)
        if env_goal_key == desired_goal_key:
            raise ValueError(f"env_goal_key must differ from desired_goal_key, both are {desired_goal_key!r}.")

        gamma = float(gamma)
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {gamma}.")
        if int(log_size) < 1:
            raise ValueError(f"log_size must be >= 1, got {log_size}.")
        if reward_fn is None:
            reward_fn = SparseGoalReward(float(threshold))
        elif not callable(reward_fn):
            raise TypeError(f"reward_fn must be callable, got {type(reward_fn).__name__}.")
        self.curriculum = TreeCurriculum(
            tree_policy,
            starts,
            targets,
            step=step,
            n_recursive=n_recursive,
            feedback=feedback,
            c=c,
            q_scale=1.0 / (1.0 - gamma) if q_scale is None else q_scale,
            threshold=threshold,
            handover=handover,
            anchor=anchor,
        )
        self.gamma = gamma
        self.reward_fn = reward_fn
        self.observation_key = observation_key
        self.achieved_goal_key = achieved_goal_key
        self.desired_goal_key = desired_goal_key
        self.env_goal_key = env_goal_key
        self.reward_key = reward_key
        self.success_key = success_key
        self.track_key = track_key
        self.frozen = bool(frozen)
        # ---- networks (held by reference: the recipe trains and saves them)
        self.set_networks(actor, critic, value_key=value_key, value_fn=value_fn)
        self.__dict__["_issued"] = collections.deque(maxlen=int(log_size))

    # the curriculum's state and settings, read through
    starts = _from_curriculum("starts")
    targets = _from_curriculum("targets")
    current = _from_curriculum("current")
    track_done = _from_curriculum("track_done")
    last_goal = _from_curriculum("last_goal")
    last_q = _from_curriculum("last_q")
    track_episodes = _from_curriculum("track_episodes")
    episode_count = _from_curriculum("episode_count")
    num_tracks = _from_curriculum("num_tracks")
    goal_dim = _from_curriculum("goal_dim")
    grid_dim = _from_curriculum("grid_dim")
    tree_policy = _from_curriculum("tree_policy")
    step = _from_curriculum("step")
    n_recursive = _from_curriculum("n_recursive")
    feedback = _from_curriculum("feedback")
    c = _from_curriculum("c")
    q_scale = _from_curriculum("q_scale")
    threshold = _from_curriculum("threshold")
    handover = _from_curriculum("handover")
    anchor = _from_curriculum("anchor")

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        # checkpoints written before the curriculum had its own module kept its buffers
        # and the trees at the transform's top level
        for name in [k[len(prefix) :] for k in list(state_dict) if k.startswith(prefix)]:
            if not name.startswith("curriculum.") and (
                name in dict(self.curriculum.named_buffers()) or name.startswith("tree_policy.")
            ):
                state_dict[f"{prefix}curriculum.{name}"] = state_dict.pop(f"{prefix}{name}")
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    # ------------------------------------------------------------------ public helpers
    @property
    def actor(self):
        """The actor used for the feedback (not a submodule)."""
        return self.__dict__["_actor"]

    @property
    def critic(self):
        """The critic used for the feedback (not a submodule)."""
        return self.__dict__["_critic"]

    @property
    def value_fn(self):
        """The callable read by the feedback in place of ``actor``/``critic`` (not a submodule), or ``None``."""
        return self.__dict__["_value_fn"]

    def set_networks(
        self, actor, critic, *, value_key: NestedKey | None = None, value_fn: Callable | None = None
    ) -> None:
        """Sets the actor and critic read by the feedback (e.g. after rebuilding them), or the
        ``value_fn`` read in their place.

        Args:
            actor (TensorDictModuleBase or None): the deterministic actor.
            critic (TensorDictModuleBase or None): the critic.

        Keyword Args:
            value_key (NestedKey, optional): the critic's output key. Defaults to the critic's
                only ``out_keys`` entry, else ``"state_action_value"``.
            value_fn (callable, optional): ``value_fn(tensordict) -> Q`` per env (see the
                class's ``value_fn``); exclusive with ``actor``/``critic``.
        """
        check_feedback_networks(actor, critic, value_fn, feedback=self.feedback)
        if value_key is None:
            value_key = default_value_key(critic)
        # nn.Module.__setattr__ would register them as submodules; keep plain references.
        self.__dict__["_actor"] = actor
        self.__dict__["_critic"] = critic
        self.__dict__["_value_fn"] = value_fn
        self.value_key = unravel_key(value_key)

    def pop_issued_goals(self) -> TensorDict:
        """Returns the goals handed out since the last call, and forgets them.

        Returns:
            a ``TensorDict`` of batch ``[N]`` (one row per episode, in reset order) with
            ``"episode"`` (global episode index, int64), ``"track"`` (int64), ``"goal"``
            (``[N, D]``, the desired goal of the episode), ``"point"`` (``[N, D]``, the track's
            point it was made from: the goal itself unless ``anchor="episode"``), ``"q"`` (the critic's Q at kappa,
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
                point=torch.zeros(0, self.goal_dim, dtype=dtype, device=device),
                q=torch.zeros(0, dtype=dtype, device=device),
                factor=torch.zeros(0, dtype=dtype, device=device),
                handover=torch.zeros(0, dtype=torch.bool, device=device),
                batch_size=[0],
            )
        return torch.cat(rows, 0)

    # ------------------------------------------------------------------ feedback
    def _critic_value(self, td_s0: TensorDictBase, kappa: torch.Tensor) -> torch.Tensor:
        """Q = critic(s0, actor(s0, kappa), kappa) (or ``value_fn`` of it), shape [m]."""
        return goal_values(
            td_s0,
            kappa,
            goal_key=self.desired_goal_key,
            actor=self.actor,
            critic=self.critic,
            value_fn=self.value_fn,
            value_key=self.value_key,
        )

    # ------------------------------------------------------------------ env hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        env_goal = tensordict_reset.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's reset output has no {self.desired_goal_key!r} "
                f"(desired_goal_key); keys: {sorted(map(str, keys_of(tensordict_reset)))}."
            )
        if env_goal.shape[-1] != self.goal_dim:
            raise ValueError(
                f"the env's {self.desired_goal_key!r} has {env_goal.shape[-1]} dims but the "
                f"curriculum goals (starts/targets) have {self.goal_dim}."
            )
        batch_shape = env_goal.shape[:-1]
        tensordict_reset.set(self.env_goal_key, env_goal.clone())
        if self.frozen:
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
                    f"{sorted(map(str, keys_of(tensordict_reset)))}."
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
            idx = flat_idx.to(self.starts.device)
            td_flat = tensordict_reset.reshape(-1)[flat_idx.to(tensordict_reset.device)]
            issued = self.curriculum.assign(
                env_goal.reshape(-1, self.goal_dim)[idx],
                achieved=td_flat.get(self.achieved_goal_key),
                value_fn=(lambda rows, goal: self._critic_value(td_flat[rows], goal)) if self.feedback else None,
            )
            goals[idx] = issued["goal"].to(goals.dtype)
            tracks_flat[idx] = issued["track"]
            self._issued.append(issued)
        goals = goals.reshape(env_goal.shape).to(env_goal.dtype)
        tensordict_reset.set(self.desired_goal_key, goals)
        if self.track_key is not None:
            tensordict_reset.set(self.track_key, tracks_flat.reshape(batch_shape))
        if self.success_key is not None:
            success = self._success(tensordict_reset.get(self.achieved_goal_key), goals)
            set_like(tensordict_reset, self.success_key, success)
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        env_goal = next_tensordict.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's step output has no {self.desired_goal_key!r} (desired_goal_key)."
            )
        next_tensordict.set(self.env_goal_key, env_goal.clone())
        if self.track_key is not None:
            track = tensordict.get(self.track_key, None)
            if track is None or self.frozen:
                track = torch.full(env_goal.shape[:-1], -1, dtype=torch.long, device=env_goal.device)
            next_tensordict.set(self.track_key, track.clone())
        if self.frozen:
            self._add_missing_success(next_tensordict, env_goal)
            return next_tensordict
        goal = self._goal_in_flight(tensordict, env_goal)
        next_tensordict.set(self.desired_goal_key, goal)
        achieved = next_tensordict.get(self.achieved_goal_key, None)
        if achieved is None:
            raise KeyError(
                f"CurriculumGoalTransform: the env's step output has no {self.achieved_goal_key!r} (achieved_goal_key)."
            )
        old_reward = next_tensordict.get(self.reward_key, None)
        if old_reward is None:
            raise KeyError(f"CurriculumGoalTransform: the env's step output has no {self.reward_key!r} (reward_key).")
        reward, success = self._reward_and_success(achieved, goal, self.success_key is not None)
        next_tensordict.set(self.reward_key, reward.reshape(old_reward.shape).to(old_reward.dtype))
        if self.success_key is not None:
            set_like(next_tensordict, self.success_key, success)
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
                    f"the env's {key!r} has {dim} dims but the curriculum goals (starts/targets) have {self.goal_dim}."
                )
        if self.env_goal_key in observation_spec.keys(True, True):
            raise KeyError(
                f"env_goal_key {self.env_goal_key!r} is already an observation of the env; choose another env_goal_key."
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

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.curriculum.extra_repr()}, frozen={self.frozen}, "
            f"reward_fn={self.reward_fn!r}, desired_goal_key={self.desired_goal_key!r}, "
            f"env_goal_key={self.env_goal_key!r})"
        )
