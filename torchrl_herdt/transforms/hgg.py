"""Hindsight Goal Generation (HGG, Ren et al., NeurIPS 2019): goals matched to the achieved-goal pool."""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.data import Composite, Unbounded

from torchrl_herdt.data.hgg_pool import AchievedGoalPool, _adopt_loaded_shapes, _distance_name
from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.transforms._goal_override import GoalOverrideTransform, keys_of, set_like

__all__ = ["HGGGoalTransform", "hgg_matching_cost", "min_cost_matching"]

# Private key under which the HGG goal travels past the base env during a step: the base
# env always sees its own goal (as with CurriculumGoalTransform).
_STASH_KEY = "_hgg_goal"


def hgg_matching_cost(
    achieved_goals: torch.Tensor,
    values: torch.Tensor,
    initial_achieved: torch.Tensor,
    desired: torch.Tensor,
    *,
    c: float,
    value_scale: float,
    distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """HGG's cost of giving episode ``j`` a goal from trajectory ``i``, and the step it picks.

    ``cost[i, j] = min_t (||ag_{i,t} - g_j|| - V_{i,t} / value_scale) + c ||ag_{i,0} - a0_j||``,
    with ``value_scale = L / max_dis / (1 - gamma)`` in HGG's terms; with ``distance``, the last
    term is ``c distance(ag_{i,0}, a0_j)`` (the min over ``t`` stays Euclidean, as the authors have it).

    Args:
        achieved_goals (torch.Tensor): the pool's trajectories ``[P, T + 1, G]``.
        values (torch.Tensor): ``V(s_i, ag_{i,t})`` ``[P, T + 1]`` (already clipped).
        initial_achieved (torch.Tensor): the episodes' achieved goals at reset ``a0`` ``[N, G]``.
        desired (torch.Tensor): the episodes' desired goals ``g`` ``[N, G]``.

    Keyword Args:
        c (float): weight of the initial-state distance.
        value_scale (float): ``V`` is divided by it.
        distance (callable, optional): ``distance(goal_a, goal_b)`` over the last dimension,
            broadcasting (called with ``[P, 1, G]`` and ``[1, N, G]``), e.g.
            :func:`~torchrl_herdt.goals.detour_distance`. Defaults to ``None``: the
            Euclidean distance.

    Returns:
        ``(cost, step)``: the cost ``[P, N]`` and the minimising ``t`` ``[P, N]`` (int64).

    Examples:
        >>> ag = torch.tensor([[[0.0, 0.0], [1.0, 0.0]]])  # one trajectory, two points
        >>> cost, step = hgg_matching_cost(ag, torch.zeros(1, 2), torch.zeros(1, 2),
        ...                                torch.tensor([[2.0, 0.0]]), c=3.0, value_scale=1.0)
        >>> cost, step
        (tensor([[1.]]), tensor([[1]]))
    """
    p, t1, g = achieved_goals.shape
    n = desired.shape[0]
    # exact distances: the matmul shortcut of cdist loses digits on nearby goals
    mode = "donot_use_mm_for_euclid_dist"
    to_desired = torch.cdist(achieved_goals, desired.expand(p, n, g), compute_mode=mode)  # [P, T+1, N]
    res = to_desired - (values / value_scale).unsqueeze(-1)
    best, step = res.min(dim=1)
    if distance is None:
        start = torch.cdist(achieved_goals[:, 0], initial_achieved, compute_mode=mode)  # [P, N]
    else:
        start = distance(achieved_goals[:, 0].unsqueeze(1), initial_achieved.unsqueeze(0))
        if start.shape != (p, n):
            raise ValueError(
                f"distance must broadcast [P, 1, G] and [1, N, G] goals to [P, N] = [{p}, {n}], got shape "
                f"{tuple(start.shape)}."
            )
    return best + c * start, step


def min_cost_matching(cost: torch.Tensor) -> torch.Tensor:
    """The minimum-cost bipartite matching of rows (trajectories) to columns (episodes).

    Every column is matched when there are at least as many rows; otherwise as many columns
    as rows are, the ones giving the least total cost.

    Args:
        cost (torch.Tensor): ``[P, N]``, finite.

    Returns:
        the row matched to each column, int64 ``[N]``, ``-1`` where none is.

    Examples:
        >>> min_cost_matching(torch.tensor([[1.0, 0.0], [0.0, 5.0], [2.0, 2.0]]))
        tensor([1, 0])
    """
    if cost.ndim != 2:
        raise ValueError(f"cost must be [P, N], got shape {tuple(cost.shape)}.")
    if not torch.isfinite(cost).all():
        raise ValueError("the matching cost has NaN or infinite entries (check the value_fn).")
    from scipy.optimize import linear_sum_assignment  # here, not at import: scipy.optimize is slow to load

    rows, cols = linear_sum_assignment(cost.detach().to("cpu", torch.float64).numpy())
    matched = torch.full((cost.shape[1],), -1, dtype=torch.long)
    matched[torch.as_tensor(cols, dtype=torch.long)] = torch.as_tensor(rows, dtype=torch.long)
    return matched.to(cost.device)


class HGGGoalTransform(GoalOverrideTransform):
    """Hands out Hindsight Goal Generation goals: the pool's achieved goals, matched to episodes.

    HGG (Ren et al., 2019) replaces hard desired goals by intermediate goals that are both
    easy (already achieved: they lie on trajectories in an :class:`AchievedGoalPool`) and
    valuable (close to the desired goal, rated well by the critic). For a batch of ``N``
    episodes with achieved goals at reset ``a0_j`` and desired goals ``g_j``, :meth:`plan`
    solves the minimum-cost bipartite matching between the pool's trajectories ``i`` and
    the episodes, with cost

    ``min_t (||ag_{i,t} - g_j|| - V(s_i, ag_{i,t}) / (L / max_dis / (1 - gamma))) + c ||ag_{i,0} - a0_j||``

    (``V`` the critic's value of trajectory ``i``'s first observation ``s_i`` under goal
    ``ag_{i,t}``, clipped to ``[-1 / (1 - gamma), 0]``; one batched ``value_fn`` call over the
    whole pool), and gives episode ``j`` its matched trajectory's minimising ``ag_{i,t}``
    plus Gaussian noise of std ``noise`` on the first ``noise_dims`` coordinates. With
    ``distance``, the last term (and the pool's ``min_move`` test, for the pool this transform
    makes) measures ``distance(ag_{i,0}, a0_j)`` instead: the authors' distance around the box
    in the obstacle setting, :func:`~torchrl_herdt.goals.detour_distance`.

    While the pool holds fewer trajectories than the pool size, it is padded as the authors'
    code does (``pad_pool=True``): the trajectories repeat cyclically up to ``pool_size``, so
    one trajectory can serve several episodes. An empty pool (no episode has moved the object
    yet) plans the env's own desired goals with the same noise, as the authors' code does;
    ``pad_pool=False`` with fewer trajectories than episodes leaves the unmatched episodes the
    env's own desired goals (no noise).

    Resets hand the planned goals out in order (envs that reset together take consecutive
    goals in the order of their flattened batch index; :meth:`seek` moves where the hand-out
    stands, for a caller that throws resets away). Once the plan is spent, a reset plans
    for its own resetting episodes (their real ``a0`` and ``g``) if ``plan_at_reset``, else
    keeps the env's goals and counts them in ``unplanned_episodes``. ``desired_goal`` is the
    handed-out goal for the whole episode, the env's own goal is kept under ``env_goal_key``,
    and reward and success are recomputed against it at every step with ``reward_fn``.

    **Frozen** (:meth:`freeze`, or ``frozen=True``), everything passes through unchanged (the
    env's goal, reward and success; only ``env_goal_key`` is added so the specs hold) and the
    plan is not consumed: for the random-action warm-up and the tests on the env's goals.

    The pool is fed by the trainer, once per batch of finished episodes, with
    :meth:`add_episodes` (or ``transform.pool.extend``). Put the transform outside batched
    envs, in the process that trains the critic (``value_fn`` is held by reference, not as a
    submodule, as :class:`CurriculumGoalTransform` holds its networks).

    State (``state_dict``): the pool (``pool.*``), the plan and where its hand-out stands,
    and the noise generator; loading it continues exactly (same next goals, same next plan).

    Args:
        max_dis (float): the largest distance between achieved and desired goal at reset over
            the task's reset distribution (the authors estimate it from 1000 resets).

    Keyword Args:
        value_fn (callable, optional): ``value_fn(observation [M, O], goal [M, G]) -> Q``
            (``[M]`` or ``[M, 1]``): the critic's value of the policy's action, e.g.
            ``Q(s, pi(s, g), g)``. Required by :meth:`plan`; see :meth:`set_value_fn`.
        pool (AchievedGoalPool, optional): the trajectory pool. Defaults to a new one of
            ``pool_size``, ``min_move`` and ``distance``.
        pool_size (int): defaults to ``1000`` (ignored with ``pool``).
        min_move (float): defaults to ``0.01`` (ignored with ``pool``).
        distance (callable, optional): ``distance(goal_a, goal_b)`` over the last dimension,
            broadcasting: the distance of the initial-state term of the cost, and of the
            ``min_move`` test of the pool made here (a given ``pool`` keeps its own). Not part
            of the ``state_dict``. Defaults to ``None``: the Euclidean distance.
        c (float): weight of the initial-state distance. Defaults to ``3.0`` (the authors').
        lipschitz (float): ``L``, the assumed Lipschitz constant of ``V``. Defaults to ``5.0``
            (the authors').
        gamma (float): the discount of the critic. Defaults to ``0.98``.
        noise (float, optional): std of the goal noise. Defaults to ``threshold``.
        noise_dims (int): how many leading goal coordinates get noise (``2``: the table plane
            of the Fetch tasks). Defaults to ``2``.
        pad_pool (bool): pad a partly filled pool as the authors do (see above). Defaults to
            ``True``.
        plan_at_reset (bool): plan at a reset once the plan is spent. Defaults to ``False``.
        threshold (float): success distance of the default reward. Defaults to ``0.05``.
        reward_fn (callable, optional): ``reward_fn(achieved_goal, goal) -> reward``, with
            ``.success`` when it has one. Defaults to ``SparseGoalReward(threshold)``.
        observation_key, achieved_goal_key, desired_goal_key, env_goal_key, reward_key
            (NestedKey): as in :class:`CurriculumGoalTransform`.
        success_key (NestedKey, optional): recomputed (or added) success. Defaults to
            ``"is_success"``.
        seed (int, optional): seed of the noise generator. Defaults to one drawn from torch's
            global generator.
        frozen (bool): start frozen. Defaults to ``False``.

    Examples:
        >>> import torch
        >>> from torchrl.envs import TransformedEnv
        >>> from torchrl_herdt.envs.point import PointGoalEnv
        >>> t = HGGGoalTransform(2.0, value_fn=lambda obs, goal: torch.zeros(goal.shape[0]),
        ...                      pool_size=10, noise=0.0, seed=0)
        >>> env = TransformedEnv(PointGoalEnv(batch_size=(2,), episode_length=5, seed=0), t)
        >>> rollout = env.rollout(5, lambda td: td.set("action", torch.ones(2, 2)))
        >>> t.add_episodes(rollout)  # both moved
        2
        >>> reset = env.reset()
        >>> goals = t.plan(reset["achieved_goal"], reset["env_desired_goal"])
        >>> t.planned_trajectory.tolist()  # each episode matched to one pool trajectory
        [0, 1]
        >>> points = t.pool.achieved_goals.reshape(-1, 2)  # the goals are points of them
        >>> torch.cdist(goals, points).min(-1).values.tolist()
        [0.0, 0.0]
        >>> torch.equal(env.reset()["desired_goal"], goals)  # the next reset hands them out
        True
        >>> _ = t.freeze()
        >>> frozen = env.reset()  # the env's own goals
        >>> torch.equal(frozen["desired_goal"], frozen["env_desired_goal"])
        True
    """

    _stash_key = _STASH_KEY

    _LAZY_BUFFERS = ("planned_goals", "planned_trajectory")

    def __init__(
        self,
        max_dis: float,
        *,
        value_fn: Callable | None = None,
        pool: AchievedGoalPool | None = None,
        pool_size: int = 1000,
        min_move: float = 0.01,
        distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
        c: float = 3.0,
        lipschitz: float = 5.0,
        gamma: float = 0.98,
        noise: float | None = None,
        noise_dims: int = 2,
        pad_pool: bool = True,
        plan_at_reset: bool = False,
        threshold: float = 0.05,
        reward_fn: Callable | None = None,
        observation_key: NestedKey = "observation",
        achieved_goal_key: NestedKey = "achieved_goal",
        desired_goal_key: NestedKey = "desired_goal",
        env_goal_key: NestedKey = "env_desired_goal",
        reward_key: NestedKey = "reward",
        success_key: NestedKey | None = "is_success",
        seed: int | None = None,
        frozen: bool = False,
    ) -> None:
        observation_key = unravel_key(observation_key)
        achieved_goal_key = unravel_key(achieved_goal_key)
        desired_goal_key = unravel_key(desired_goal_key)
        env_goal_key = unravel_key(env_goal_key)
        reward_key = unravel_key(reward_key)
        success_key = unravel_key(success_key) if success_key is not None else None
        out_keys = [desired_goal_key, env_goal_key, reward_key]
        if success_key is not None:
            out_keys.append(success_key)
        super().__init__(in_keys=[observation_key, achieved_goal_key, desired_goal_key], out_keys=out_keys)
        if env_goal_key == desired_goal_key:
            raise ValueError(f"env_goal_key must differ from desired_goal_key, both are {desired_goal_key!r}.")
        max_dis, c, lipschitz, gamma = float(max_dis), float(c), float(lipschitz), float(gamma)
        threshold = float(threshold)
        if not max_dis > 0:
            raise ValueError(f"max_dis must be positive, got {max_dis}.")
        if not lipschitz > 0:
            raise ValueError(f"lipschitz must be positive, got {lipschitz}.")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must lie in [0, 1), got {gamma}.")
        if not c >= 0:
            raise ValueError(f"c must be >= 0, got {c}.")
        noise = threshold if noise is None else float(noise)
        if not noise >= 0:
            raise ValueError(f"noise must be >= 0, got {noise}.")
        if isinstance(noise_dims, bool) or not isinstance(noise_dims, int) or noise_dims < 0:
            raise ValueError(f"noise_dims must be an int >= 0, got {noise_dims!r}.")
        if distance is not None and not callable(distance):
            raise TypeError(f"distance must be callable, got {type(distance).__name__}.")
        if reward_fn is None:
            reward_fn = SparseGoalReward(threshold)
        elif not callable(reward_fn):
            raise TypeError(f"reward_fn must be callable, got {type(reward_fn).__name__}.")

        self.pool = AchievedGoalPool(pool_size, min_move=min_move, distance=distance) if pool is None else pool
        # a plain reference, as value_fn: a module distance would join the state_dict as a submodule
        self.__dict__["_distance"] = distance
        self.max_dis, self.c, self.lipschitz, self.gamma = max_dis, c, lipschitz, gamma
        self.noise, self.noise_dims, self.threshold = noise, noise_dims, threshold
        self.pad_pool, self.plan_at_reset = bool(pad_pool), bool(plan_at_reset)
        self.reward_fn = reward_fn
        self.observation_key, self.achieved_goal_key = observation_key, achieved_goal_key
        self.desired_goal_key, self.env_goal_key = desired_goal_key, env_goal_key
        self.reward_key, self.success_key = reward_key, success_key
        self.frozen = bool(frozen)
        self.set_value_fn(value_fn)

        # the plan: goals [N, G], the trajectory each came from (-1: the env's goal) and the
        # next one to hand out
        self.register_buffer("planned_goals", torch.zeros(0, 0))
        self.register_buffer("planned_trajectory", torch.zeros(0, dtype=torch.long))
        self.register_buffer("next_goal", torch.zeros((), dtype=torch.long))
        self.register_buffer("plans", torch.zeros((), dtype=torch.long))
        self.register_buffer("unplanned_episodes", torch.zeros((), dtype=torch.long))
        self._rng = torch.Generator()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self._rng.manual_seed(int(seed))
        self.register_buffer("rng_state", self._rng.get_state())

    # ------------------------------------------------------------------ public API
    @property
    def value_fn(self) -> Callable | None:
        """The critic's value ``value_fn(observation, goal)`` (not a submodule), or ``None``."""
        return self.__dict__["_value_fn"]

    def set_value_fn(self, value_fn: Callable | None) -> None:
        """Sets the ``value_fn`` read by :meth:`plan` (e.g. after rebuilding the networks)."""
        if value_fn is not None and not callable(value_fn):
            raise TypeError(f"value_fn must be callable, got {type(value_fn).__name__}.")
        # nn.Module.__setattr__ would register a module as a submodule; keep a plain reference.
        self.__dict__["_value_fn"] = value_fn

    @property
    def distance(self) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None:
        """The distance of the cost's initial-state term (``None``: Euclidean)."""
        return self.__dict__["_distance"]

    @property
    def value_scale(self) -> float:
        """``L / max_dis / (1 - gamma)``: what ``V`` is divided by in the cost."""
        return self.lipschitz / self.max_dis / (1.0 - self.gamma)

    @property
    def remaining(self) -> int:
        """Planned goals not handed out yet."""
        return self.planned_goals.shape[0] - int(self.next_goal)

    def seek(self, index: int) -> "HGGGoalTransform":
        """Makes planned goal ``index`` the next one a reset hands out; returns ``self``.

        For a caller that throws away resets: a collector resets its envs at the end of its
        batch, and a caller that resets them again before the next batch (with seeds of its
        own) seeks back to the goals those discarded episodes took.

        Args:
            index (int): in ``[0, len(planned_goals)]`` (the length: the plan is spent).
        """
        if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index <= self.planned_goals.shape[0]:
            raise ValueError(
                f"index must be an int in [0, {self.planned_goals.shape[0]}] (the plan's goals), got {index!r}."
            )
        self.next_goal.fill_(index)
        return self

    def add_episodes(self, rollout: TensorDictBase) -> int:
        """Feeds the pool with finished episodes; returns how many entered (moved ones).

        Args:
            rollout (TensorDictBase): whole episodes ``[B, T]`` (or one, ``[T]``), as
                ``env.rollout`` writes them: ``achieved_goal_key`` and ``observation_key`` at
                each step and ``("next", achieved_goal_key)``.
        """
        if rollout.ndim == 1:
            rollout = rollout.unsqueeze(0)
        if rollout.ndim != 2:
            raise ValueError(f"rollout must be [B, T] episodes, got batch size {tuple(rollout.batch_size)}.")
        achieved = rollout.get(self.achieved_goal_key)
        after = rollout.get(("next", *_as_tuple(self.achieved_goal_key)))
        trajectories = torch.cat([achieved[:, :1], after], dim=1)
        return self.pool.extend(trajectories, rollout.get(self.observation_key)[:, 0])

    def plan(self, initial_achieved: torch.Tensor, desired: torch.Tensor) -> torch.Tensor:
        """Matches the pool to a batch of episodes; the next resets hand the goals out.

        Args:
            initial_achieved (torch.Tensor): the episodes' achieved goals at reset ``[N, G]``.
            desired (torch.Tensor): their desired goals (the env's) ``[N, G]``.

        Returns:
            the ``N`` goals, ``[N, G]`` (a copy of :attr:`planned_goals`); the trajectory each
            came from is in :attr:`planned_trajectory` (``-1``: the env's goal).
        """
        if desired.ndim != 2 or initial_achieved.shape != desired.shape:
            raise ValueError(
                f"initial_achieved and desired must both be [N, G], got {tuple(initial_achieved.shape)} "
                f"and {tuple(desired.shape)}."
            )
        n, dim = desired.shape
        dtype = desired.dtype if desired.is_floating_point() else torch.float32
        desired = desired.to(dtype)
        goals = desired.clone()
        trajectory = torch.full((n,), -1, dtype=torch.long, device=desired.device)
        # drawn whatever the matching, so the generator advances the same way every plan
        noise = torch.randn(n, min(self.noise_dims, dim), generator=self._rng).to(goals) * self.noise
        held = len(self.pool)
        if held and n:
            if self.value_fn is None:
                raise RuntimeError("HGGGoalTransform.plan needs a value_fn: pass value_fn= or call set_value_fn.")
            achieved = self.pool.achieved_goals.to(desired)
            cost, step = hgg_matching_cost(
                achieved,
                self.trajectory_values(self.pool.initial_observations.to(desired.device), achieved),
                initial_achieved.to(desired),
                desired,
                c=self.c,
                value_scale=self.value_scale,
                distance=self.distance,
            )
            rows = self._candidate_rows(held, n, desired.device)
            matched = min_cost_matching(cost[rows])
            ok = matched >= 0
            trajectory[ok] = rows[matched[ok]]
            episodes = ok.nonzero().squeeze(-1)
            goals[episodes] = achieved[trajectory[episodes], step[trajectory[episodes], episodes]]
            goals[episodes, : noise.shape[1]] += noise[episodes]
        elif n:  # the authors' empty pool is the desired goals themselves, sampled with the same noise
            goals[:, : noise.shape[1]] += noise
        self.rng_state = self._rng.get_state()
        self.planned_goals = goals
        self.planned_trajectory = trajectory
        self.next_goal.zero_()
        self.plans += 1
        return goals.clone()

    # ------------------------------------------------------------------ planning helpers
    def trajectory_values(self, observations: torch.Tensor, achieved: torch.Tensor) -> torch.Tensor:
        """``V(s_i, ag_{i,t})``: the value of each trajectory's first state under each of its
        achieved goals, in one ``value_fn`` call, clipped to ``[-1/(1-gamma), 0]``: the values
        :meth:`plan` matches the pool with.

        Args:
            observations (torch.Tensor): each trajectory's first observation ``s_i`` ``[P, O]``.
            achieved (torch.Tensor): its achieved goals ``ag_{i,t}`` ``[P, T + 1, G]``.

        Returns:
            the clipped values ``[P, T + 1]``.
        """
        p, t1, g = achieved.shape
        obs = observations.unsqueeze(1).expand(p, t1, observations.shape[-1]).reshape(p * t1, -1)
        with torch.no_grad():
            q = self.value_fn(obs, achieved.reshape(p * t1, g))
        if not isinstance(q, torch.Tensor) or q.numel() != p * t1:
            raise ValueError(
                f"value_fn must return one Q per (observation, goal) row, [{p * t1}] or [{p * t1}, 1], got "
                f"{tuple(q.shape) if isinstance(q, torch.Tensor) else type(q).__name__}."
            )
        return q.reshape(p, t1).to(achieved).clamp(-1.0 / (1.0 - self.gamma), 0.0)

    def _candidate_rows(self, held: int, n: int, device) -> torch.Tensor:
        """Pool rows offered to the matching: each trajectory once, or padded as the authors do.

        The authors tile a partly filled pool up to its size; trajectory ``i`` then appears
        ``size // held + (i < size % held)`` times. More than ``n`` copies can never be
        matched, so at most ``n`` are offered: the same optimum on a smaller matrix.
        """
        size = self.pool.pool_size
        if not self.pad_pool or held >= size:
            return torch.arange(held, device=device)
        index = torch.arange(held, device=device)
        copies = (size // held + (index < size % held).long()).clamp_max(n)
        return torch.repeat_interleave(index, copies)

    # ------------------------------------------------------------------ state
    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        _adopt_loaded_shapes(self, state_dict, prefix, self._LAZY_BUFFERS)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)
        self._rng.set_state(self.rng_state.cpu())

    # ------------------------------------------------------------------ env hooks
    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        env_goal = tensordict_reset.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(
                f"HGGGoalTransform: the env's reset output has no {self.desired_goal_key!r} "
                f"(desired_goal_key); keys: {sorted(map(str, keys_of(tensordict_reset)))}."
            )
        tensordict_reset.set(self.env_goal_key, env_goal.clone())
        if self.frozen:
            self._add_missing_success(tensordict_reset, env_goal)
            return tensordict_reset
        achieved = tensordict_reset.get(self.achieved_goal_key, None)
        if achieved is None:
            raise KeyError(
                f"HGGGoalTransform: the env's reset output has no {self.achieved_goal_key!r}; keys: "
                f"{sorted(map(str, keys_of(tensordict_reset)))}."
            )
        batch_shape, dim = env_goal.shape[:-1], env_goal.shape[-1]
        reset = tensordict.get(self._reset_key, None) if tensordict is not None else None
        if reset is None:
            mask = torch.ones(batch_shape, dtype=torch.bool, device=env_goal.device)
        else:
            mask = reset.reshape(*batch_shape, -1).any(-1)
        rows = mask.reshape(-1).nonzero().squeeze(-1)
        goals = env_goal.reshape(-1, dim).clone()
        if self.planned_goals.numel() and self.planned_goals.shape[-1] != dim:
            raise ValueError(f"the plan's goals have {self.planned_goals.shape[-1]} dims, the env's {dim}.")
        take = min(rows.numel(), self.remaining)
        if take:
            start = int(self.next_goal)
            goals[rows[:take]] = self.planned_goals[start : start + take].to(goals)
            self.next_goal += take
        rest = rows[take:]
        if rest.numel():
            if self.plan_at_reset:
                goals[rest] = self.plan(achieved.reshape(-1, dim)[rest], env_goal.reshape(-1, dim)[rest]).to(goals)
                self.next_goal.fill_(rest.numel())
            else:
                self.unplanned_episodes += rest.numel()
        goals = goals.reshape(env_goal.shape)
        tensordict_reset.set(self.desired_goal_key, goals)
        if self.success_key is not None:
            set_like(tensordict_reset, self.success_key, self._success(achieved, goals))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        env_goal = next_tensordict.get(self.desired_goal_key, None)
        if env_goal is None:
            raise KeyError(f"HGGGoalTransform: the env's step output has no {self.desired_goal_key!r}.")
        next_tensordict.set(self.env_goal_key, env_goal.clone())
        if self.frozen:
            self._add_missing_success(next_tensordict, env_goal)
            return next_tensordict
        goal = self._goal_in_flight(tensordict, env_goal)
        next_tensordict.set(self.desired_goal_key, goal)
        achieved = next_tensordict.get(self.achieved_goal_key, None)
        old_reward = next_tensordict.get(self.reward_key, None)
        if achieved is None or old_reward is None:
            raise KeyError(
                f"HGGGoalTransform: the env's step output needs {self.achieved_goal_key!r} and {self.reward_key!r}."
            )
        reward = self.reward_fn(achieved, goal)
        next_tensordict.set(self.reward_key, reward.reshape(old_reward.shape).to(old_reward.dtype))
        if self.success_key is not None:
            set_like(next_tensordict, self.success_key, self._success(achieved, goal))
        return next_tensordict

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        keys = observation_spec.keys(True, True)
        for key in (self.observation_key, self.achieved_goal_key, self.desired_goal_key):
            if key not in keys:
                raise KeyError(
                    f"HGGGoalTransform needs {key!r} in the env's observation spec; it has {sorted(map(str, keys))}."
                )
        if self.env_goal_key in keys:
            raise KeyError(f"env_goal_key {self.env_goal_key!r} is already an observation of the env; choose another.")
        goal_spec = observation_spec[self.desired_goal_key]
        observation_spec[self.env_goal_key] = goal_spec.clone()
        if self.success_key is not None and self.success_key not in keys:
            observation_spec[self.success_key] = Unbounded(
                shape=observation_spec.shape, dtype=torch.float32, device=goal_spec.device
            )
        return observation_spec

    def __repr__(self) -> str:
        # a given pool may filter with another distance than the cost's: then both are shown
        pool_distance = (
            f"pool_distance={_distance_name(self.pool.distance)}, " if self.pool.distance is not self.distance else ""
        )
        return (
            f"{type(self).__name__}(pool={len(self.pool)}/{self.pool.pool_size}, min_move={self.pool.min_move}, "
            f"distance={_distance_name(self.distance)}, {pool_distance}max_dis={self.max_dis}, c={self.c}, "
            f"lipschitz={self.lipschitz}, gamma={self.gamma}, "
            f"noise={self.noise}, noise_dims={self.noise_dims}, pad_pool={self.pad_pool}, "
            f"plan_at_reset={self.plan_at_reset}, planned={self.planned_goals.shape[0]}, remaining={self.remaining}, "
            f"frozen={self.frozen}, reward_fn={self.reward_fn!r}, desired_goal_key={self.desired_goal_key!r}, "
            f"env_goal_key={self.env_goal_key!r})"
        )


def _as_tuple(key: NestedKey) -> tuple:
    return key if isinstance(key, tuple) else (key,)
