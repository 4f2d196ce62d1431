"""The shared part of the env transforms that hand each episode a goal of their own (HERDT's
:class:`~torchrl_herdt.transforms.CurriculumGoalTransform`, HGG's
:class:`~torchrl_herdt.transforms.HGGGoalTransform`): the base env steps with its own goal while
the transform's rides along under a private key, success is written where the env reports none,
and the tensordict entries they set keep the shape and dtype of the ones they replace."""

from __future__ import annotations

import torch
from tensordict import TensorDictBase, unravel_key
from tensordict.utils import NestedKey
from torchrl.data import Composite
from torchrl.envs.transforms import Transform

from torchrl_herdt.goals import goal_distance


def keys_of(td: TensorDictBase) -> set:
    """Every leaf key of ``td``, nested keys as tuples."""
    return {unravel_key(k) for k in td.keys(include_nested=True, leaves_only=True)}


def set_like(td: TensorDictBase, key: NestedKey, value: torch.Tensor) -> None:
    """Sets ``value`` at ``key`` in the shape and dtype of the entry there, float32 if none."""
    old = td.get(key, None)
    if old is None:
        td.set(key, value.to(torch.float32))
    else:
        td.set(key, value.reshape(old.shape).to(old.dtype))


class GoalOverrideTransform(Transform):
    """Base of the goal-setting env transforms (not for direct use).

    A subclass sets, in its constructor: ``reward_key``, ``desired_goal_key``,
    ``achieved_goal_key``, ``env_goal_key`` (where the env's own goal is kept), ``success_key``
    (``None``: no success entry), ``reward_fn`` (its ``success`` method, where it has one, decides
    success; else ``threshold``), ``threshold`` and ``frozen``; and, as a class attribute,
    ``_stash_key``, the private key its goal travels under past the base env during a step.
    """

    _stash_key: str

    def freeze(self) -> GoalOverrideTransform:
        """Passes the env's own goals through and holds the transform's state still (for
        warm-up and test episodes); returns ``self``."""
        self.frozen = True
        return self

    def unfreeze(self) -> GoalOverrideTransform:
        """Hands out the transform's goals again; returns ``self``."""
        self.frozen = False
        return self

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
                f"{type(self).__name__} adds {self.success_key!r} (success_key), computed from "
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
        # must not adopt the transform's); the transform's goal rides along privately.
        if not self.frozen:
            env_goal = tensordict.get(self.env_goal_key, None)
            goal = tensordict.get(self.desired_goal_key, None)
            if env_goal is not None and goal is not None:
                tensordict.set(self._stash_key, goal)
                tensordict.set(self.desired_goal_key, env_goal)
        return tensordict

    def _goal_in_flight(self, tensordict: TensorDictBase, env_goal: torch.Tensor) -> torch.Tensor:
        """The transform's goal of the episode a step was played in (stashed by :meth:`_inv_call`,
        else still under the desired goal's key), in the env goal's dtype."""
        goal = tensordict.get(self._stash_key, None)
        if goal is None:
            goal = tensordict.get(self.desired_goal_key, None)
        if goal is None:
            raise KeyError(
                f"{type(self).__name__}: the input of env.step has no {self.desired_goal_key!r}: the "
                "episode's goal travels in it (step from the output of env.reset()/the previous step)."
            )
        return goal.to(env_goal.dtype).clone()

    def transform_reward_spec(self, reward_spec: Composite) -> Composite:
        if self.reward_key not in reward_spec.keys(True, True):
            raise KeyError(
                f"{type(self).__name__} recomputes {self.reward_key!r} (reward_key), which the env's "
                f"reward spec lacks; it has {sorted(map(str, reward_spec.keys(True, True)))}."
            )
        return reward_spec
