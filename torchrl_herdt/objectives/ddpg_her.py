"""DDPG loss with the HER-paper extras: clipped TD targets and an action L2 penalty."""

from __future__ import annotations

import math
from collections import deque
from concurrent.futures import Executor, wait
from dataclasses import dataclass
from typing import NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, dispatch
from tensordict.utils import NestedKey, unravel_key
from torch import nn
from torchrl.objectives import DDPGLoss
from torchrl.objectives.utils import ValueEstimators, distance_loss
from torchrl.objectives.value import TD0Estimator

from torchrl_herdt.objectives._bound_modules import bind_module_copy, plain_module

__all__ = ["DEFAULT_GAMMA", "ClippedTD0Estimator", "HERDDPGLoss"]


#: Names accepted by ``HERDDPGLoss(clip_placement=...)``.
CLIP_PLACEMENTS: tuple[str, ...] = ("target", "bootstrap")

#: What each NaN/inf check of ``check_finite`` looks at, in the order of the loss's flags.
_FINITE_CHECKS: tuple[str, ...] = ("critic prediction Q(s, a)", "critic target")

#: The discount a fresh :class:`HERDDPGLoss` is built with (the HER papers'); another is set,
#: as for every TorchRL loss, with ``loss.make_value_estimator(gamma=...)``.
DEFAULT_GAMMA = 0.98


def _check_gamma(gamma) -> float:
    if isinstance(gamma, torch.Tensor):
        gamma = gamma.item()
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)):
        raise TypeError(f"gamma must be a float in (0, 1], got {gamma!r}.")
    gamma = float(gamma)
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}.")
    return gamma


class ClippedTD0Estimator(TD0Estimator):
    """TorchRL's :class:`~torchrl.objectives.value.TD0Estimator` with the HER-paper clip.

    With a sparse ``{-1, 0}`` reward every return lies in ``[-1 / (1 - gamma), 0]``; clipping
    the target to that range keeps the critic from extrapolating outside it.
    ``clip_placement="target"`` clips the whole target ``r + gamma * (1 - terminated) * Q'``
    (the HER baselines); ``"bootstrap"`` clips the bootstrapped value alone,
    ``r + gamma * (1 - terminated) * clip(Q')`` (the authors' HGG-based code).

    Keyword Args:
        clip_range (tuple of float): ``(low, high)``.
        clip_placement (str, optional): one of :data:`CLIP_PLACEMENTS`. Defaults to ``"target"``.
        **kwargs: :class:`~torchrl.objectives.value.TD0Estimator`'s (``gamma``, ``value_network``, ...).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> est = ClippedTD0Estimator(gamma=0.9, value_network=None, clip_range=(-10.0, 0.0))
        >>> td = TensorDict({("next", "reward"): -torch.ones(2, 1), ("next", "done"): torch.zeros(2, 1, dtype=torch.bool),
        ...                  ("next", "terminated"): torch.zeros(2, 1, dtype=torch.bool)}, batch_size=[2])
        >>> est.value_estimate(td, next_value=torch.tensor([[5.0], [-20.0]])).squeeze(-1)
        tensor([  0., -10.])
    """

    def __init__(self, *, clip_range: tuple[float, float], clip_placement: str = "target", **kwargs) -> None:
        if clip_placement not in CLIP_PLACEMENTS:
            raise ValueError(f"clip_placement must be one of {CLIP_PLACEMENTS}, got {clip_placement!r}.")
        super().__init__(**kwargs)
        self.clip_range = (float(clip_range[0]), float(clip_range[1]))
        self.clip_placement = clip_placement

    def value_estimate(self, tensordict, target_params=None, next_value=None, **kwargs):
        low, high = self.clip_range
        if self.clip_placement == "bootstrap":
            if next_value is None:
                next_value = self._next_value(tensordict, target_params, kwargs=kwargs)
            next_value = next_value.clamp(low, high)
        value = super().value_estimate(tensordict, target_params=target_params, next_value=next_value, **kwargs)
        return value.clamp(low, high) if self.clip_placement == "target" else value


class _BoundNetworks(NamedTuple):
    """The five networks one DDPG update evaluates, each holding its parameters as its own."""

    actor: nn.Module  # the online actor (its gradients train the actor)
    critic: nn.Module  # the online critic (the critic loss)
    detached_critic: nn.Module  # the online critic's values without gradients (the actor loss)
    target_actor: nn.Module
    target_critic: nn.Module
    actor_in_keys: tuple  # what the actor reads, in its order
    critic_in_keys: tuple  # what the critic reads; the action key stands for the actor's action


def _rebind_after_load(module, incompatible_keys) -> None:
    # a load with assign=True replaces parameter tensors: the bound copies are made anew
    module._erase_cache()
    module._bound_networks()


class HERDDPGLoss(DDPGLoss):
    """TorchRL's :class:`~torchrl.objectives.DDPGLoss` with the HER-paper extras.

    Compared to :class:`~torchrl.objectives.DDPGLoss` (whose functional parameters,
    target parameters and TD(0) value estimator it reuses unchanged):

    - the critic target ``y = r + gamma * (1 - terminated) * Q'(s', pi'(s'))`` (bootstrapping
      through truncation, as ``DDPGLoss``) is clipped to ``[-1 / (1 - gamma), 0]`` — the
      range of returns of a sparse ``{-1, 0}`` reward — when ``clip_target`` is set;
    - the actor loss is ``-Q(s, pi(s)) + action_l2 * mean((pi(s) / max_action) ** 2)``
      (the mean over action dims, then the usual reduction over the batch);
    - target networks exist for both the actor and the critic (``delay_actor=True``), and the
      target networks share the online networks' *buffers* (e.g. the observation/goal
      normaliser statistics of
      :func:`~torchrl_herdt.modules.actor_critic.make_ddpg_actor_critic`): the targets see
      the same statistics as the online nets, and soft updates touch parameters only.

    Polyak averaging with coefficient 0.95 (``target <- 0.95 * target + 0.05 * online``, the
    HER baselines convention) is ``torchrl.objectives.SoftUpdate(loss, tau=0.05)``
    (equivalently ``eps=0.95``): in torchrl 0.14.1 ``SoftUpdate`` does
    ``target.lerp_(source, tau)``.

    The losses are computed with copies of the actor and critic that hold the loss's
    parameters (online, detached and target) as their own, rather than by TorchRL's
    ``params.to_module(network)`` swap around every call: the same tensors and the same
    operations, so the same values and gradients bit for bit, at a fraction of the cost per
    update (benchmarks/bench_recipe_update.py). The copies are made again after ``.to()``,
    ``load_state_dict`` and a switch of a network's train/eval mode. Networks other than a
    plain one-output ``TensorDictModule`` and value estimators other than TD(0) take
    ``DDPGLoss``'s own path.

    Build the networks on their final device before creating the loss. Moving the loss
    afterwards with ``.to()`` moves its copies of the parameters but leaves the caller's
    normaliser module where it was.

    Args:
        actor_network (TensorDictModule): the deterministic policy, writing ``action``.
        value_network (TensorDictModule): the critic, reading the actor's in-keys and
            ``action``, writing ``state_action_value``.

    The discount is set as for every TorchRL loss, through the value-estimator hook:
    ``loss.make_value_estimator(gamma=0.9)`` (the clip range follows it); a fresh loss uses
    :data:`DEFAULT_GAMMA` (0.98).

    Keyword Args:
        action_l2 (float, optional): weight (``>= 0``) of the action penalty.
            Defaults to ``1.0``.
        clip_target (bool, optional): clip the TD target. Defaults to ``True``.
        clip_placement (str, optional): what is clipped: ``"target"`` clips the whole
            target ``r + gamma * Q'`` (the HER baselines), ``"bootstrap"`` clips only the
            bootstrapped value, ``r + gamma * clip(Q')`` (the authors' HGG-based code). The
            two differ where ``Q' > 0`` and ``r = -1``. Defaults to ``"target"``.
        target_clip_range (tuple of float, optional): ``(low, high)`` used instead of
            ``(-1 / (1 - gamma), 0)`` for rewards other than ``{-1, 0}``. Defaults to ``None``.
        max_action (float, optional): action bound used to scale the penalty.
            Defaults to ``1.0``.
        check_finite (bool, optional): raise a ``ValueError`` if the critic's predictions
            or the targets contain NaN/inf. On CPU the check is immediate; on an accelerator
            it costs no host sync: the flag is copied to host memory behind an event and read
            by a later call once the event has passed (a few updates late at most), or by
            :meth:`raise_if_nonfinite`. Inside ``torch.compile`` (any device) the flags are
            kept in a buffer, so the loss compiles as one graph, and
            :meth:`raise_if_nonfinite` reads them. Defaults to ``True``.
        loss_function (str, optional): critic loss, ``"l2"`` (mean squared error, the
            HER choice), ``"l1"`` or ``"smooth_l1"``. Defaults to ``"l2"``.
        delay_actor (bool, optional): use a target actor. Defaults to ``True``.
        delay_value (bool, optional): use a target critic. Defaults to ``True``.
        separate_losses (bool, optional): see ``DDPGLoss``. Defaults to ``False``.
        reduction (str, optional): ``"mean"``, ``"sum"`` or ``"none"``.
            Defaults to ``"mean"``.
        use_prioritized_weights (str or bool, optional): see ``DDPGLoss``.
            Defaults to ``"auto"``.
        gamma: not taken: as for ``DDPGLoss``, passing it raises a ``TypeError`` (use
            ``make_value_estimator(gamma=...)``).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.objectives import SoftUpdate
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
        >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
        >>> loss = HERDDPGLoss(actor, critic, action_l2=1.0)
        >>> loss = loss.make_value_estimator(gamma=0.98)  # returns the loss, as in TorchRL
        >>> loss.target_clip_range == (-1 / (1 - 0.98), 0.0)
        True
        >>> updater = SoftUpdate(loss, tau=0.05)
        >>> n = 8
        >>> data = TensorDict(
        ...     {
        ...         "observation": torch.randn(n, 4),
        ...         "desired_goal": torch.randn(n, 2),
        ...         "action": torch.rand(n, 2) * 2 - 1,
        ...         ("next", "observation"): torch.randn(n, 4),
        ...         ("next", "desired_goal"): torch.randn(n, 2),
        ...         ("next", "reward"): -torch.ones(n, 1),
        ...         ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
        ...         ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        ...     },
        ...     batch_size=[n],
        ... )
        >>> out = loss(data)
        >>> (out["loss_actor"] + out["loss_value"]).backward()
        >>> updater.step()
        >>> bool(out["target_value_max"] <= 0)
        True
    """

    @dataclass
    class _AcceptedKeys(DDPGLoss._AcceptedKeys):
        """Keys of :class:`~torchrl.objectives.DDPGLoss`, plus the actor's ``action``.

        Attributes:
            action (NestedKey): where the actor writes its action. Defaults to ``"action"``.
        """

        action: NestedKey = "action"

    default_keys = _AcceptedKeys
    tensor_keys: _AcceptedKeys
    out_keys = [*DDPGLoss.out_keys, "action_penalty"]

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        *,
        action_l2: float = 1.0,
        clip_target: bool = True,
        clip_placement: str = "target",
        target_clip_range: tuple[float, float] | None = None,
        max_action: float = 1.0,
        check_finite: bool = True,
        loss_function: str = "l2",
        delay_actor: bool = True,
        delay_value: bool = True,
        separate_losses: bool = False,
        reduction: str | None = None,
        use_prioritized_weights: str | bool = "auto",
        gamma: None = None,
    ) -> None:
        if gamma is not None:
            # TorchRL's losses take the discount through the value-estimator hook only
            raise TypeError(
                "HERDDPGLoss does not take gamma in its constructor (as TorchRL's DDPGLoss): "
                f"call loss.make_value_estimator(gamma={gamma!r}) after building it."
            )
        if isinstance(action_l2, bool) or not isinstance(action_l2, (int, float)):
            raise TypeError(f"action_l2 must be a float >= 0, got {action_l2!r}.")
        if not (action_l2 >= 0 and math.isfinite(action_l2)):
            raise ValueError(f"action_l2 must be a finite float >= 0, got {action_l2}.")
        if not (isinstance(max_action, (int, float)) and max_action > 0):
            raise ValueError(f"max_action must be > 0, got {max_action!r}.")
        if loss_function not in ("l2", "l1", "smooth_l1"):
            raise ValueError(f"loss_function must be 'l2', 'l1' or 'smooth_l1', got {loss_function!r}.")
        if target_clip_range is not None:
            low, high = (float(v) for v in target_clip_range)
            if not low < high:
                raise ValueError(f"target_clip_range must be (low, high) with low < high, got {target_clip_range!r}.")
            target_clip_range = (low, high)
        if clip_placement not in CLIP_PLACEMENTS:
            raise ValueError(f"clip_placement must be one of {CLIP_PLACEMENTS}, got {clip_placement!r}.")
        if reduction not in (None, "mean", "sum", "none"):
            raise ValueError(f"reduction must be 'mean', 'sum' or 'none', got {reduction!r}.")
        super().__init__(
            actor_network,
            value_network,
            loss_function=loss_function,
            delay_actor=delay_actor,
            delay_value=delay_value,
            separate_losses=separate_losses,
            reduction=reduction,
            use_prioritized_weights=use_prioritized_weights,
        )
        self.gamma = DEFAULT_GAMMA  # make_value_estimator(gamma=...) changes it
        self.action_l2 = float(action_l2)
        self.clip_target = bool(clip_target)
        self.clip_placement = clip_placement
        self._target_clip_range = target_clip_range
        self.max_action = float(max_action)
        self.check_finite = bool(check_finite)
        self._pending_finite_checks: deque = deque()
        # one flag per entry of _FINITE_CHECKS, set by compiled updates (not saved: a
        # checkpoint of a loss that has raised holds nothing to restore)
        self.register_buffer("_nonfinite_seen", torch.zeros(len(_FINITE_CHECKS), dtype=torch.bool), persistent=False)
        self.register_load_state_dict_post_hook(_rebind_after_load)
        self._tie_target_buffers()
        # built now rather than at the first forward, so that a fresh loss's state_dict has
        # the same entries as a trained one's (a checkpoint loads into either)
        self.make_value_estimator()

    # ------------------------------------------------------------------ target nets
    def _tie_target_buffers(self) -> None:
        """Makes every target-net buffer share storage with the online-net buffer.

        ``convert_to_functional`` clones buffers into the target parameters and
        ``SoftUpdate`` only averages parameters, so cloned normaliser statistics would
        freeze at their initial values. Sharing them mirrors the HER baselines, where the
        target networks read the very same normalisers. Buffers the actor and the critic
        share (the common normaliser) are kept shared, also after ``.to()`` / ``.double()``.
        """
        actor_params = self.actor_network_params
        value_params = self.value_network_params
        if not hasattr(self, "_shared_buffer_keys"):
            actor_buffers = {k: v for k, v in actor_params.items(True, True) if not isinstance(v, torch.nn.Parameter)}
            self._shared_buffer_keys = [
                k
                for k, v in value_params.items(True, True)
                if k in actor_buffers and v.data_ptr() == actor_buffers[k].data_ptr()
            ]
        for key in self._shared_buffer_keys:
            value_params.set(key, actor_params.get(key))
        for name in ("actor_network", "value_network"):
            target = self._modules.get(f"target_{name}_params", None)
            if target is None:
                continue
            source = getattr(self, f"{name}_params")
            for key, value in source.items(True, True):
                if not isinstance(value, torch.nn.Parameter):
                    target.set(key, value)
        self._erase_cache()
        self._bound_networks()

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        self._tie_target_buffers()
        return out

    def __getstate__(self):
        # the bound copies hold this loss's tensors: a copy or an unpickled loss binds its own
        state = super().__getstate__()
        return {key: value for key, value in state.items() if not key.startswith("_cache")}

    def _bound_networks(self) -> _BoundNetworks | None:
        """The networks bound to the loss's parameters, or ``None`` where the loss keeps
        ``DDPGLoss``'s swapping path. Built eagerly (construction, ``.to()``, loading) so that
        ``torch.compile`` finds them; dropped with TorchRL's ``_erase_cache``."""
        nets = self.__dict__.get("_cache_bound_networks", False)
        if nets is not False and nets is not None:
            # the copies took the networks' train/eval modes: a network switched since is copied anew
            if (
                nets.actor.training != self.actor_network.training
                or nets.critic.training != self.value_network.training
            ):
                nets = False
        if nets is False:
            if torch.compiler.is_compiling():  # deep copies cannot be traced: the swapping path
                return None
            nets = self.__dict__["_cache_bound_networks"] = self._bind_networks()
        return nets

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        super()._forward_value_estimator_keys(**kwargs)
        self.__dict__.pop("_cache_bound_networks", None)  # set_keys: checked again at the next forward

    def _target_params(self, name: str):
        # LossModule.__getattr__'s target parameters, without its warning about a missing
        # updater (the bound copies are made before the caller has built one)
        target = self._modules.get(f"target_{name}_params", None)
        return target if target is not None else getattr(self, f"{name}_params").data

    def _bind_networks(self) -> _BoundNetworks | None:
        actor, critic = plain_module(self.actor_network), plain_module(self.value_network)
        keys = self.tensor_keys
        if (
            actor is None
            or critic is None
            or self.actor_network.out_keys != [unravel_key(keys.action)]
            or self.value_network.out_keys != [unravel_key(keys.state_action_value)]
        ):
            return None
        bound = (
            bind_module_copy(self.actor_network, self.actor_network_params),
            bind_module_copy(self.value_network, self.value_network_params),
            bind_module_copy(self.value_network, self._cached_detached_value_params),
            bind_module_copy(self.actor_network, self._target_params("actor_network")),
            bind_module_copy(self.value_network, self._target_params("value_network")),
        )
        if any(b is None for b in bound):
            return None
        return _BoundNetworks(
            *(b.module for b in bound),
            actor_in_keys=tuple(self.actor_network.in_keys),
            critic_in_keys=tuple(self.value_network.in_keys),
        )

    # ------------------------------------------------------------------ value estimator
    def make_value_estimator(self, value_type=None, **hyperparams):
        """TorchRL's hook: TD(0) (the default) becomes :class:`ClippedTD0Estimator` while
        ``clip_target`` is set; any other estimator is built as ``DDPGLoss`` builds it."""
        if "gamma" in hyperparams:
            self.gamma = _check_gamma(hyperparams["gamma"])
        if self.clip_target and value_type in (None, ValueEstimators.TD0):
            estimator = ClippedTD0Estimator(
                **{"gamma": self.gamma, **hyperparams},
                value_network=self.actor_critic,
                clip_range=self.target_clip_range,
                clip_placement=self.clip_placement,
            )
            estimator.set_keys(
                value=self.tensor_keys.state_action_value,
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
            return super().make_value_estimator(estimator)
        return super().make_value_estimator(value_type, **hyperparams)

    @property
    def target_clip_range(self) -> tuple[float, float]:
        """The ``(low, high)`` range of the clipped target."""
        if self._target_clip_range is not None:
            return self._target_clip_range
        low = -math.inf if self.gamma >= 1.0 else -1.0 / (1.0 - self.gamma)
        return (low, 0.0)

    # ------------------------------------------------------------------ losses
    def _nonfinite_error(self, what: str) -> ValueError:
        return ValueError(
            f"HERDDPGLoss: non-finite values (NaN/inf) in the {what} (key {self.tensor_keys.state_action_value!r})."
        )

    def _check_finite(self, value: torch.Tensor, slot: int) -> None:
        if not self.check_finite:
            return
        finite = torch.isfinite(value).all()
        if torch.compiler.is_compiling():
            # reading the flag would break the graph (a data-dependent branch): compiled code
            # records it in a buffer instead, read by the next raise_if_nonfinite()
            self._nonfinite_seen[slot] |= ~finite
            return
        what = _FINITE_CHECKS[slot]
        if finite.device.type == "cpu":  # reading it is free here
            if not bool(finite):
                raise self._nonfinite_error(what)
            return
        # on an accelerator, reading the flag now would wait for the whole update to finish
        # (a host sync per update): it is copied to host memory behind an event instead
        event = torch.Event(device=finite.device)
        host_flag = finite.to("cpu", non_blocking=True)
        event.record()
        self._queue_finite_check(host_flag, event, what)

    def _queue_finite_check(self, host_flag: torch.Tensor, event, what: str) -> None:
        self._pending_finite_checks.append((host_flag, event, what))

    def raise_if_nonfinite(self, *, wait: bool = True) -> None:
        """Reads the finite checks still in flight: those of eager updates on an accelerator
        and those compiled updates recorded (eager updates on CPU raise at once).

        Raises the ``ValueError`` of ``check_finite`` if one of them found NaN/inf.

        Keyword Args:
            wait (bool, optional): wait for the checks whose event has not passed yet and
                read the compiled updates' flags (a host sync); ``False`` reads only the
                checks already passed, as every eager forward does. Defaults to ``True``.
        """
        pending = self._pending_finite_checks
        while pending and (wait or pending[0][1].query()):
            host_flag, event, what = pending.popleft()
            event.synchronize()
            if not bool(host_flag):
                pending.clear()
                raise self._nonfinite_error(what + ", found a few updates ago")
        if wait and self.check_finite:
            # the flags compiled updates recorded (one read: a host sync on an accelerator)
            seen = self._nonfinite_seen.tolist()
            if any(seen):
                self._nonfinite_seen.zero_()
                raise self._nonfinite_error(_FINITE_CHECKS[seen.index(True)] + ", found by a compiled update")

    def _check_keys(self, tensordict: TensorDictBase) -> None:
        required = [
            *self.value_network.in_keys,
            *(unravel_key(("next", key)) for key in self.actor_in_keys),
            unravel_key(("next", self.tensor_keys.reward)),
            unravel_key(("next", self.tensor_keys.done)),
        ]
        keys = tensordict.keys(True)
        missing = [key for key in required if key not in keys]
        if missing:
            raise KeyError(f"HERDDPGLoss: the batch lacks the keys {missing}.")

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """The critic and actor losses of a batch of transitions (``DDPGLoss.forward``'s output).

        Also writes the squared TD error under ``tensor_keys.priority`` (``"td_error"``) into
        ``tensordict``, as ``DDPGLoss`` does, for prioritised replay.
        """
        nets = self._bound_path_networks()
        if nets is None:
            return super().forward(tensordict)
        return self._forward_bound(tensordict, nets)

    def _bound_path_networks(self) -> _BoundNetworks | None:
        """The bound networks where the loss takes its own path (plain networks, TD(0));
        ``None`` where it takes ``DDPGLoss``'s."""
        nets = self._bound_networks()
        return nets if isinstance(self.value_estimator, TD0Estimator) else None

    def _forward_bound(self, tensordict: TensorDictBase, nets: _BoundNetworks) -> TensorDict:
        # DDPGLoss.loss_value, then HERDDPGLoss.loss_actor, op for op, on the bound networks
        inputs, next_inputs, weights = self._bound_inputs(tensordict, nets)
        critic = self._critic_branch(tensordict, nets, inputs, next_inputs, weights)
        actor = self._actor_branch(tensordict, nets, inputs, weights)
        return self._losses(critic, actor)

    @staticmethod
    def _losses(critic: dict, actor: dict) -> TensorDict:
        # the entries in forward's order since before the branches were split
        return TensorDict(
            {"loss_actor": actor["loss_actor"], **critic, "action_penalty": actor["action_penalty"]}, batch_size=[]
        )

    def _bound_inputs(self, tensordict: TensorDictBase, nets: _BoundNetworks) -> tuple[dict, dict, torch.Tensor | None]:
        """The batch's entries the two branches read: ``(inputs, next_inputs, weights)``."""
        if not torch.compiler.is_compiling():
            self.raise_if_nonfinite(wait=False)  # earlier updates' checks that have completed
        keys = self.tensor_keys
        action_key = unravel_key(keys.action)
        inputs = {key: tensordict.get(key, None) for key in {*nets.actor_in_keys, *nets.critic_in_keys}}
        next_keys = {*nets.actor_in_keys, *(key for key in nets.critic_in_keys if key != action_key)}
        next_inputs = {key: tensordict.get(("next", key), None) for key in next_keys}
        if (
            any(value is None for value in (*inputs.values(), *next_inputs.values()))
            or tensordict.get(("next", keys.reward), None) is None
            or tensordict.get(("next", keys.done), None) is None
        ):
            self._check_keys(tensordict)  # raises, naming every missing key
        inputs = {key: value.detach() for key, value in inputs.items()}
        return inputs, next_inputs, self._maybe_get_priority_weight(tensordict)

    def _critic_branch(self, tensordict, nets: _BoundNetworks, inputs, next_inputs, weights) -> dict:
        # critic loss: Q(s, a) against the (clipped) TD(0) target of the target networks
        keys = self.tensor_keys
        action_key = unravel_key(keys.action)
        pred_value = nets.critic(*(inputs[key] for key in nets.critic_in_keys)).squeeze(-1)
        with torch.no_grad():
            next_action = nets.target_actor(*(next_inputs[key] for key in nets.actor_in_keys))
            next_value = nets.target_critic(
                *(next_action if key == action_key else next_inputs[key] for key in nets.critic_in_keys)
            )
            target_value = self.value_estimator.value_estimate(tensordict, next_value=next_value).squeeze(-1)
        loss_value = distance_loss(pred_value, target_value, loss_function=self.loss_function)
        with torch.no_grad():
            td_error = (pred_value - target_value).pow(2)
            if tensordict.device is not None:
                td_error = td_error.to(tensordict.device)
            tensordict.set(keys.priority, td_error, inplace=True)
            pred_value_max, target_value_max = pred_value.max(), target_value.max()
        loss_value = self._reduce_loss(loss_value, tensordict=tensordict, weights=weights)
        self._check_finite(pred_value, 0)
        self._check_finite(target_value, 1)
        return {
            "loss_value": loss_value,
            "td_error": td_error,
            "pred_value": pred_value.detach(),
            "target_value": target_value,
            "target_value_max": target_value_max,
            "pred_value_max": pred_value_max,
        }

    def _actor_branch(self, tensordict, nets: _BoundNetworks, inputs, weights) -> dict:
        # actor loss: -Q(s, pi(s)) through the critic's values only, plus the action penalty
        action_key = unravel_key(self.tensor_keys.action)
        action = nets.actor(*(inputs[key] for key in nets.actor_in_keys))
        value = nets.detached_critic(*(action if key == action_key else inputs[key] for key in nets.critic_in_keys))
        loss_actor = -value.squeeze(-1)
        penalty = (action / self.max_action).pow(2).mean(-1)
        if self.action_l2:
            loss_actor = loss_actor + self.action_l2 * penalty
        loss_actor = self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights)
        return {"loss_actor": loss_actor, "action_penalty": penalty.detach().mean()}

    def compute_gradients(self, tensordict: TensorDictBase, *, executor: Executor | None = None) -> TensorDict:
        """The losses of :meth:`forward` and the gradients of ``loss_actor + loss_value``,
        accumulated into the parameters' ``.grad`` as that sum's ``backward()`` would.

        The two losses share no parameter with gradients (the actor's loss reads the critic's
        detached parameters, the critic's reads the target actor), so with an ``executor`` the
        actor's loss and its backward pass run in one of the executor's threads while the
        critic's run in the caller's: the same operations on the same tensors, hence the same
        losses and gradients bit for bit, in about 0.7x the time of one after the other where a
        second core is free (PyTorch's kernels and backward passes release the GIL;
        benchmarks/studies/performance.md). Step the optimisers after this returns: both
        branches read the critic's parameters until then. Networks or value estimators that
        take ``DDPGLoss``'s own path, and compiled code, compute the two one after the other.

        Args:
            tensordict (TensorDictBase): a batch of transitions, as for :meth:`forward`.

        Keyword Args:
            executor (concurrent.futures.Executor, optional): where the actor's branch runs,
                e.g. a ``ThreadPoolExecutor(max_workers=1)`` kept for the whole training.
                Defaults to ``None`` (both in the caller's thread).

        Returns:
            the losses of :meth:`forward`, detached.

        Examples:
            >>> import torch
            >>> from concurrent.futures import ThreadPoolExecutor
            >>> from tensordict import TensorDict
            >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
            >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
            >>> loss = HERDDPGLoss(actor, critic)
            >>> n = 8
            >>> data = TensorDict(
            ...     {
            ...         "observation": torch.randn(n, 4),
            ...         "desired_goal": torch.randn(n, 2),
            ...         "action": torch.rand(n, 2) * 2 - 1,
            ...         ("next", "observation"): torch.randn(n, 4),
            ...         ("next", "desired_goal"): torch.randn(n, 2),
            ...         ("next", "reward"): -torch.ones(n, 1),
            ...         ("next", "done"): torch.zeros(n, 1, dtype=torch.bool),
            ...         ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
            ...     },
            ...     batch_size=[n],
            ... )
            >>> with ThreadPoolExecutor(max_workers=1) as executor:
            ...     out = loss.compute_gradients(data, executor=executor)
            >>> all(p.grad is not None for p in loss.actor_network_params.values(True, True) if p.requires_grad)
            True
        """
        nets = self._bound_path_networks()
        if executor is None or nets is None or torch.compiler.is_compiling():
            out = self(tensordict)
            (out["loss_actor"] + out["loss_value"]).backward()
            return out.detach()
        inputs, next_inputs, weights = self._bound_inputs(tensordict, nets)

        def actor_backward() -> dict:
            actor = self._actor_branch(tensordict, nets, inputs, weights)
            actor["loss_actor"].backward()
            return actor

        actor_future = executor.submit(actor_backward)
        try:
            critic = self._critic_branch(tensordict, nets, inputs, next_inputs, weights)
            critic["loss_value"].backward()
        except BaseException:
            wait([actor_future])  # its backward writes into .grad: let it end before the caller goes on
            raise
        return self._losses(critic, actor_future.result()).detach()

    def loss_value(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        # DDPGLoss's own critic loss; the clip lives in the value estimator
        if not torch.compiler.is_compiling():
            self.raise_if_nonfinite(wait=False)  # earlier updates' checks that have completed
        self._check_keys(tensordict)
        loss_value, metadata = super().loss_value(tensordict)
        self._check_finite(metadata["pred_value"], 0)
        self._check_finite(metadata["target_value"], 1)
        metadata["pred_value"] = metadata["pred_value"].detach()
        return loss_value, metadata

    def loss_actor(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        # DDPGLoss.loss_actor does not hand back the action it computes, and the penalty needs
        # it: its two passes (actor, then the critic with detached parameters) are run here
        # once rather than the actor twice
        weights = self._maybe_get_priority_weight(tensordict)
        td_copy = tensordict.select(*self.actor_in_keys, *self.value_exclusive_keys, strict=False).detach()
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            td_copy = self.actor_network(td_copy)
        action = td_copy.get(self.tensor_keys.action)
        # Critic parameters are detached: the actor loss only moves the actor.
        with self._cached_detached_value_params.to_module(self.value_network, preserve_module_state=False):
            td_copy = self.value_network(td_copy)
        loss_actor = -td_copy.get(self.tensor_keys.state_action_value).squeeze(-1)
        penalty = (action / self.max_action).pow(2).mean(-1)
        if self.action_l2:
            loss_actor = loss_actor + self.action_l2 * penalty
        loss_actor = self._reduce_loss(loss_actor, tensordict=tensordict, weights=weights)
        return loss_actor, {"action_penalty": penalty.detach().mean()}

    def __repr__(self) -> str:
        # LossModule's repr lists every parameter tensor; show the settings instead.
        return (
            f"{type(self).__name__}({self.extra_repr()},\n"
            f"  actor_network={self.actor_network},\n  value_network={self.value_network})"
        )

    def extra_repr(self) -> str:
        return (
            f"gamma={self.gamma}, action_l2={self.action_l2}, clip_target={self.clip_target}, "
            f"clip_placement={self.clip_placement!r}, "
            f"target_clip_range={self.target_clip_range}, max_action={self.max_action}, "
            f"loss_function={self.loss_function!r}, delay_actor={self.delay_actor}, "
            f"delay_value={self.delay_value}"
        )
