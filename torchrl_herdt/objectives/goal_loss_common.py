"""What the HER extensions of TorchRL's TD3 and SAC losses share: normaliser statistics tied
across the loss's copies of its networks, the clipped TD(0) target, and a deferred NaN check."""

from __future__ import annotations

import contextlib
import math

import torch
from torch import nn
from torchrl.objectives.utils import ValueEstimators

from torchrl_herdt.objectives._stacked_q_heads import StackedQHeads
from torchrl_herdt.objectives.ddpg_her import CLIP_PLACEMENTS, DEFAULT_GAMMA, ClippedTD0Estimator, _check_gamma

__all__ = ["SharedNormalizerLossMixin"]


def _shared_buffer_keys(actor: nn.Module, qvalue: nn.Module | list[nn.Module]) -> list[tuple[tuple, tuple]]:
    """``(actor key, Q key)`` of each buffer the Q-network reads from the actor's own modules
    (the normaliser both networks hold), as ``TensorDict.from_module`` keys."""
    actor_buffers = {id(t): tuple(name.split(".")) for name, t in actor.named_buffers()}
    qvalue = qvalue[0] if isinstance(qvalue, (list, tuple)) else qvalue
    return [
        (actor_buffers[id(t)], tuple(name.split("."))) for name, t in qvalue.named_buffers() if id(t) in actor_buffers
    ]


@contextlib.contextmanager
def _unlocked(params):
    """Lets entries of a (locked) ``TensorDictParams`` be replaced, then locks it as it was."""
    locked = params.is_locked
    if locked:
        params.unlock_()
    try:
        yield params
    finally:
        if locked:
            params.lock_()


class SharedNormalizerLossMixin:
    """Mixed into a TorchRL loss with an ``actor_network`` and ``num_qvalue_nets`` stacked
    ``qvalue_network`` copies (:class:`~torchrl.objectives.TD3Loss`,
    :class:`~torchrl.objectives.SACLoss`).

    - **Normaliser ties.** ``convert_to_functional`` hands the actor's parameters to the loss
      by reference, but clones every buffer it expands for the Q heads and every buffer of a
      target copy: normaliser statistics updated in the live networks would never reach them.
      :meth:`_tie_normalizer_buffers` makes the online Q heads read expanded views of the
      actor's normaliser buffers and every target buffer the online one, so
      ``normalizer.update(...)`` reaches every copy the loss evaluates (also after ``.to()`` and
      ``load_state_dict``, which restores the statistics through the actor's entries).
    - **Clipped target.** TD(0) becomes :class:`~torchrl_herdt.objectives.ClippedTD0Estimator`
      while ``clip_target`` is set (the sparse reward's return range ``[-1 / (1 - gamma), 0]``).
    - **NaN check.** Each forward records, without a host sync, whether its losses were finite;
      :meth:`raise_if_nonfinite` reads the record (as ``HERDDPGLoss``'s does).
    """

    _value_key_name = "state_action_value"  # the tensor key the estimator reads at ("next", ...)

    def _setup_her_extras(
        self, shared_keys, *, clip_target: bool, clip_placement: str, target_clip_range, check_finite: bool
    ) -> None:
        if clip_placement not in CLIP_PLACEMENTS:
            raise ValueError(f"clip_placement must be one of {CLIP_PLACEMENTS}, got {clip_placement!r}.")
        if target_clip_range is not None:
            low, high = (float(v) for v in target_clip_range)
            if not low < high:
                raise ValueError(f"target_clip_range must be (low, high) with low < high, got {target_clip_range!r}.")
            target_clip_range = (low, high)
        self.gamma = DEFAULT_GAMMA  # make_value_estimator(gamma=...) changes it
        self.clip_target = bool(clip_target)
        self.clip_placement = clip_placement
        self._target_clip_range = target_clip_range
        self.check_finite = bool(check_finite)
        self.register_buffer("_nonfinite_seen", torch.zeros((), dtype=torch.bool), persistent=False)
        self._shared_buffer_keys = shared_keys
        self._tie_normalizer_buffers()
        # built now, so that a fresh loss's state_dict has a trained one's entries
        self.make_value_estimator()

    def _make_vmap(self) -> None:
        # TorchRL's hook for its vmapped Q-head calls (TD3Loss: in_dims (0, 0), SACLoss: (None,
        # 0)); the package's critic computes them as batched matrix products, without vmap and
        # the parameter swap inside it (same values up to float rounding)
        super()._make_vmap()
        for name, per_head_inputs in (("_vmap_qvalue_network00", True), ("_vmap_qnetworkN0", False)):
            vmapped = self.__dict__.get(name)
            if vmapped is not None:
                stacked = StackedQHeads.wrap(
                    self.qvalue_network, self.qvalue_network_params, vmapped, per_head_inputs=per_head_inputs
                )
                setattr(self, name, stacked)

    # ------------------------------------------------------------------ ties
    def _tie_normalizer_buffers(self) -> None:
        actor_params, q_params = self.actor_network_params, self.qvalue_network_params
        with _unlocked(q_params):
            for actor_key, q_key in self._shared_buffer_keys:
                source = actor_params.get(actor_key)
                # a stride-0 view: the heads read the actor's tensor, nothing is copied
                q_params.set(q_key, source.expand(self.num_qvalue_nets, *source.shape))
        for name in ("actor_network", "qvalue_network"):
            target = self._modules.get(f"target_{name}_params", None)
            if target is None:
                continue
            with _unlocked(target):
                for key, value in getattr(self, f"{name}_params").items(True, True):
                    if not isinstance(value, nn.Parameter):
                        target.set(key, value)
        self._erase_cache()

    def _untie_normalizer_buffers(self) -> None:
        """Gives every tied entry a storage of its own (an expanded view cannot be written)."""
        q_params = self.qvalue_network_params
        with _unlocked(q_params):
            for _, q_key in self._shared_buffer_keys:
                q_params.set(q_key, q_params.get(q_key).clone())
        for name in ("actor_network", "qvalue_network"):
            target = self._modules.get(f"target_{name}_params", None)
            if target is None:
                continue
            with _unlocked(target):
                for key, value in list(target.items(True, True)):
                    if not isinstance(value, nn.Parameter) and not value.requires_grad:
                        target.set(key, value.clone())

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        # the tied entries are views of the actor's statistics, which the actor's entries
        # restore: they are loaded into copies of their own, then tied again
        self._untie_normalizer_buffers()
        try:
            return super().load_state_dict(state_dict, strict=strict, assign=assign)
        finally:
            self._tie_normalizer_buffers()

    def _apply(self, fn, *args, **kwargs):
        out = super()._apply(fn, *args, **kwargs)
        self._tie_normalizer_buffers()
        return out

    # ------------------------------------------------------------------ value estimator
    @property
    def target_clip_range(self) -> tuple[float, float]:
        """The ``(low, high)`` range of the clipped target."""
        if self._target_clip_range is not None:
            return self._target_clip_range
        return (-math.inf if self.gamma >= 1.0 else -1.0 / (1.0 - self.gamma), 0.0)

    def make_value_estimator(self, value_type=None, **hyperparams):
        """TorchRL's hook: TD(0) (the default) becomes :class:`ClippedTD0Estimator` while
        ``clip_target`` is set; any other estimator is built as the TorchRL loss builds it."""
        if "gamma" in hyperparams:
            self.gamma = _check_gamma(hyperparams["gamma"])
        if self.clip_target and value_type in (None, ValueEstimators.TD0):
            # these losses write the bootstrapped value into the batch: no value network
            estimator = ClippedTD0Estimator(
                **{"gamma": self.gamma, **hyperparams},
                value_network=None,
                clip_range=self.target_clip_range,
                clip_placement=self.clip_placement,
            )
            estimator.set_keys(
                value=getattr(self.tensor_keys, self._value_key_name),
                reward=self.tensor_keys.reward,
                done=self.tensor_keys.done,
                terminated=self.tensor_keys.terminated,
            )
            return super().make_value_estimator(estimator)
        return super().make_value_estimator(value_type, **hyperparams)

    def __repr__(self) -> str:
        # LossModule's repr lists every parameter tensor; show the settings instead
        return f"{type(self).__name__}({self.extra_repr()})"

    # ------------------------------------------------------------------ NaN check
    def _record_finite(self, *losses: torch.Tensor) -> None:
        if self.check_finite:
            for loss in losses:
                self._nonfinite_seen |= ~torch.isfinite(loss.detach()).all()

    def raise_if_nonfinite(self, *, wait: bool = True) -> None:
        """Raises ``ValueError`` if a forward since the last call computed a NaN/inf loss
        (one host read; ``wait=False`` skips it)."""
        if wait and self.check_finite and bool(self._nonfinite_seen):
            self._nonfinite_seen.zero_()
            raise ValueError(f"{type(self).__name__}: non-finite values (NaN/inf) in a loss, found a few updates ago.")
