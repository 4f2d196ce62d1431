"""The critic's feedback on curriculum goals: the value of the policy's action at a proposed goal,
read on the observations the envs reset to (HERDT, paper Eq. 7).

:class:`~torchrl_herdt.transforms.CurriculumGoalTransform` holds the networks that give it (the
live actor and critic, or a ``value_fn`` in their place, e.g.
:class:`~torchrl_herdt.objectives.LossQValue`) and hands :func:`goal_values` to its
:class:`~torchrl_herdt.modules.TreeCurriculum`, which scales each track's step by the value.
The networks are read as they are when a reset happens, without gradients and with
deterministic exploration.
"""

from __future__ import annotations

from typing import Callable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_herdt.transforms._goal_override import keys_of


def module_device(module: nn.Module) -> torch.device | None:
    """The device of ``module``'s first parameter (else buffer), or ``None`` if it has neither."""
    for tensor in module.parameters():
        return tensor.device
    for tensor in module.buffers():
        return tensor.device
    return None


def check_feedback_networks(
    actor: Callable | None, critic: Callable | None, value_fn: Callable | None, *, feedback: bool
) -> None:
    """Raises unless the networks can give the feedback: ``value_fn`` alone, or actor and critic.

    Args:
        actor (callable or None): the deterministic actor.
        critic (callable or None): the critic.
        value_fn (callable or None): ``value_fn(tensordict) -> Q``, exclusive with ``actor`` /
            ``critic``.

    Keyword Args:
        feedback (bool): whether the curriculum reads the feedback; without it ``actor`` and
            ``critic`` may be missing.

    Examples:
        >>> check_feedback_networks(None, None, None, feedback=False)
        >>> check_feedback_networks(None, None, None, feedback=True)
        Traceback (most recent call last):
        ...
        ValueError: feedback=True needs both an actor and a critic (got actor=NoneType, critic=NoneType), or a value_fn; pass them or set feedback=False.
    """
    if value_fn is not None:
        if actor is not None or critic is not None:
            raise ValueError("pass either value_fn or actor and critic, not both.")
        if not callable(value_fn):
            raise TypeError(f"value_fn must be callable, got {type(value_fn).__name__}.")
    elif feedback and (actor is None or critic is None):
        raise ValueError(
            "feedback=True needs both an actor and a critic (got "
            f"actor={type(actor).__name__}, critic={type(critic).__name__}), or a value_fn; pass them or "
            "set feedback=False."
        )
    for name, net in (("actor", actor), ("critic", critic)):
        if net is not None and not callable(net):
            raise TypeError(f"{name} must be a callable TensorDictModule, got {type(net).__name__}.")


def default_value_key(critic: Callable | None) -> NestedKey:
    """The critic's only ``out_keys`` entry, else ``"state_action_value"`` (TorchRL's name)."""
    out_keys = list(getattr(critic, "out_keys", []) or [])
    return out_keys[0] if len(out_keys) == 1 else "state_action_value"


def goal_values(
    reset_td: TensorDictBase,
    goal: torch.Tensor,
    *,
    goal_key: NestedKey,
    actor: Callable | None,
    critic: Callable | None,
    value_fn: Callable | None,
    value_key: NestedKey,
) -> torch.Tensor:
    """``Q = critic(s0, actor(s0, goal), goal)`` (or ``value_fn`` of it) for each reset env.

    Args:
        reset_td (TensorDictBase): the reset output of the ``m`` envs the goals are for, batch
            ``[m]``; left unchanged (the networks read a shallow copy).
        goal (torch.Tensor): the proposed goals ``[m, D]``, written at ``goal_key`` for the
            networks.

    Keyword Args:
        goal_key (NestedKey): the goal entry the networks read.
        actor (callable or None): the deterministic actor (with ``critic``).
        critic (callable or None): the critic, writing ``value_key`` ``[m, 1]``.
        value_fn (callable or None): ``value_fn(tensordict) -> Q`` (``[m]`` or ``[m, 1]``) in
            place of ``actor`` and ``critic``.
        value_key (NestedKey): the critic's output.

    Returns:
        the values ``[m]``, in ``goal``'s device and dtype.

    Examples:
        >>> from tensordict import TensorDict
        >>> reset_td = TensorDict(observation=torch.zeros(2, 3), batch_size=[2])
        >>> q = lambda td: -td["desired_goal"].norm(dim=-1)
        >>> goal_values(reset_td, torch.tensor([[3.0, 4.0], [0.0, 1.0]]), goal_key="desired_goal",
        ...             actor=None, critic=None, value_fn=q, value_key="state_action_value")
        tensor([-5., -1.])
    """
    td = reset_td.clone(False)
    td.set(goal_key, goal)
    if value_fn is not None:
        nets, device = (("value_fn", value_fn),), getattr(value_fn, "device", None)
    else:
        nets = (("actor", actor), ("critic", critic))
        device = module_device(critic) if isinstance(critic, nn.Module) else None
    if device is not None and td.device != device:
        td = td.to(device)
    q = None
    for name, net in nets:
        missing = [k for k in getattr(net, "in_keys", []) if unravel_key(k) not in keys_of(td)]
        if missing:
            raise KeyError(
                f"the {name} reads {missing}, missing from the env's reset output (keys: "
                f"{sorted(map(str, keys_of(td)))}): the networks do not fit the env."
            )
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            out = net(td)
        if value_fn is not None:
            q = out
        elif isinstance(out, TensorDictBase):
            td = out
    if value_fn is None:
        q = td.get(value_key, None)
    m = goal.shape[0]
    if q is None:
        raise KeyError(f"the critic did not write {value_key!r} (value_key).")
    if not isinstance(q, torch.Tensor):
        raise TypeError(f"value_fn must return a tensor of Q-values, got {type(q).__name__}.")
    if q.shape not in (torch.Size([m, 1]), torch.Size([m])):
        raise ValueError(
            f"the {'value_fn' if value_fn is not None else 'critic'}'s Q ({value_key!r}) has shape {tuple(q.shape)}, expected "
            f"[{m}, 1] (one Q per resetting env)."
        )
    q = q.reshape(m).to(device=goal.device, dtype=goal.dtype)
    if torch.isnan(q).any():
        raise ValueError(f"the critic returned NaN Q-values for curriculum goals {goal[torch.isnan(q)].tolist()}.")
    return q
