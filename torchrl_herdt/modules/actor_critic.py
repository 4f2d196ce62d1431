"""Goal-conditioned actors and critics (DDPG's, TD3's twin Q heads, SAC's Gaussian actor) with
the observation/goal normaliser inside."""

from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, skip_existing
from tensordict.utils import NestedKey, unravel_key_list
from torch import nn

from torchrl_herdt.modules.normalizer import GoalObservationNormalizer, RunningNormalizer

__all__ = [
    "GoalConditionedActorNet",
    "GoalConditionedCriticNet",
    "TensorOutputModule",
    "GoalConditionedGaussianActorNet",
    "make_ddpg_actor_critic",
    "make_q_heads",
    "make_sac_actor",
]


class TensorOutputModule(TensorDictModule):
    """A :class:`~tensordict.nn.TensorDictModule` that reads and writes plain tensors directly.

    Behaves exactly like ``TensorDictModule``; two of its costs are skipped where they do
    nothing:

    - a call with one tensordict (no keyword inputs, no ``tensordict_out``, no
      ``skip_existing``, every in-key present) runs the module on the entries and sets its
      tensor outputs in place, without ``TensorDictModule.forward``'s dispatch, skip-existing
      and key-unravelling wrappers (a one-env DDPG actor call: 171 Python and C function
      calls instead of 288; the network alone makes 139);
    - writing plain ``torch.Tensor`` outputs skips ``TensorDict.from_any``: in tensordict
      0.14.3 it runs ``importlib.util.find_spec("pandas")`` (a ``sys.path`` scan, ~0.15 ms)
      for every tensor it writes, several percent of a DDPG update.

    Forward hooks and pre-hooks run as for any module (``nn.Module.__call__`` runs them around
    :meth:`forward`); every other call takes ``TensorDictModule``'s path.

    Args:
        module (nn.Module): the wrapped module.
        in_keys (list of NestedKey): keys read.
        out_keys (list of NestedKey): keys written.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> m = TensorOutputModule(torch.nn.Linear(3, 2), in_keys=["x"], out_keys=["y"])
        >>> m(TensorDict(x=torch.randn(4, 3), batch_size=[4]))["y"].shape
        torch.Size([4, 2])
    """

    def forward(self, *args, **kwargs):
        if (
            len(args) == 1
            and not kwargs
            and isinstance(args[0], TensorDictBase)
            and self.inplace is True
            and self._kwargs is None
            and self.method is None
            and not self.method_kwargs
            and not self._get_kwargs
            and not skip_existing()
        ):
            tensordict = args[0]
            tensors = tuple(tensordict.get(key, None) for key in self.in_keys)
            if all(type(t) is torch.Tensor for t in tensors):
                return self._write_to_tensordict(tensordict, self._as_output_tuple(self.module(*tensors)))
        return super().forward(*args, **kwargs)

    def _as_output_tuple(self, out) -> tuple:
        """The module's output as ``TensorDictModule.forward`` orders it: one entry per out-key."""
        if out is None:
            return ()
        if isinstance(out, (dict, TensorDictBase)) and all(key in out for key in self.out_keys):
            if isinstance(out, dict):
                out = dict(zip(unravel_key_list(list(out.keys())), out.values()))
            return tuple(out.get(key) for key in self.out_keys)
        return out if isinstance(out, tuple) else (out,)

    def _write_to_tensordict(self, tensordict, tensors, tensordict_out=None, out_keys=None):
        if out_keys is None:
            out_keys = self.out_keys_source
        if (
            tensordict_out is None
            and self.inplace is True
            and len(tensors) == len(out_keys)
            and all(type(t) is torch.Tensor for t in tensors)
        ):
            for key, tensor in zip(out_keys, tensors):
                if key != "_":
                    tensordict.set(key, tensor)
            return tensordict
        return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)


#: Names accepted by ``make_ddpg_actor_critic(init=...)``.
INITIALISATIONS: tuple[str, ...] = ("torch", "xavier")


def _mlp(in_features: int, hidden_sizes: Sequence[int], out_features: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for size in hidden_sizes:
        layers += [nn.Linear(in_features, size), nn.ReLU()]
        in_features = size
    layers.append(nn.Linear(in_features, out_features))
    return nn.Sequential(*layers)


class GoalConditionedActorNet(nn.Module):
    """Deterministic policy ``a = max_action * tanh(MLP([norm(obs), norm(goal)]))``.

    Args:
        normalizer (GoalObservationNormalizer): the (shared) normaliser applied to the
            observation and the goal before the MLP.
        action_dim (int): size of the action.

    Keyword Args:
        hidden_sizes (sequence of int, optional): hidden layer widths (ReLU).
            Defaults to ``(256, 256, 256)``.
        max_action (float, optional): action bound. Defaults to ``1.0``.

    Examples:
        >>> import torch
        >>> net = GoalConditionedActorNet(GoalObservationNormalizer(4, 2), 2, hidden_sizes=(8,))
        >>> net(torch.randn(5, 4), torch.randn(5, 2)).shape
        torch.Size([5, 2])
    """

    def __init__(
        self,
        normalizer: GoalObservationNormalizer,
        action_dim: int,
        *,
        hidden_sizes: Sequence[int] = (256, 256, 256),
        max_action: float = 1.0,
    ) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.max_action = float(max_action)
        self.mlp = _mlp(normalizer.observation_dim + normalizer.goal_dim, hidden_sizes, action_dim)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        obs, goal = self.normalizer(observation, goal)
        return self.mlp(torch.cat([obs, goal], -1)).tanh() * self.max_action


class GoalConditionedCriticNet(nn.Module):
    """Action value ``Q = MLP([norm(obs), norm(goal), action / max_action])`` of shape ``[*B, 1]``.

    Args:
        normalizer (GoalObservationNormalizer): the (shared) normaliser.
        action_dim (int): size of the action.

    Keyword Args:
        hidden_sizes (sequence of int, optional): hidden layer widths (ReLU).
            Defaults to ``(256, 256, 256)``.
        max_action (float, optional): action bound the action is divided by.
            Defaults to ``1.0``.

    Examples:
        >>> import torch
        >>> net = GoalConditionedCriticNet(GoalObservationNormalizer(4, 2), 2, hidden_sizes=(8,))
        >>> net(torch.randn(5, 4), torch.randn(5, 2), torch.rand(5, 2)).shape
        torch.Size([5, 1])
    """

    def __init__(
        self,
        normalizer: GoalObservationNormalizer,
        action_dim: int,
        *,
        hidden_sizes: Sequence[int] = (256, 256, 256),
        max_action: float = 1.0,
    ) -> None:
        super().__init__()
        self.normalizer = normalizer
        self.max_action = float(max_action)
        in_features = normalizer.observation_dim + normalizer.goal_dim + action_dim
        self.mlp = _mlp(in_features, hidden_sizes, 1)

    def forward(self, observation: torch.Tensor, goal: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        obs, goal = self.normalizer(observation, goal)
        return self.mlp(torch.cat([obs, goal, action / self.max_action], -1))

    @property
    def stackable(self) -> bool:
        """Whether :meth:`forward_stacked` computes what :meth:`forward` does for this network: its
        MLP is Linear and ReLU layers and its normaliser the package's own (not a subclass)."""
        norm = self.normalizer
        return (
            type(norm) is GoalObservationNormalizer
            and type(norm.observation) is RunningNormalizer
            and type(norm.goal) is RunningNormalizer
            and all(type(layer) in (nn.Linear, nn.ReLU) for layer in self.mlp)
        )

    def forward_stacked(
        self,
        params: TensorDictBase,
        observation: torch.Tensor,
        goal: torch.Tensor,
        action: torch.Tensor,
        *,
        per_head_inputs: bool,
    ) -> torch.Tensor:
        """The Q values of ``K`` networks of this structure at once, each with its own weights.

        What ``torch.vmap`` of :meth:`forward` over stacked weights computes (TorchRL's TD3 and
        SAC losses evaluate their Q heads that way), as one batched matrix product per layer:
        no functional swap of the weights into the module per call.

        Args:
            params (TensorDictBase): every parameter and buffer of this network, keyed as
                ``TensorDict.from_module(self)`` keys them, each with a leading dim ``K``.
            observation, goal, action (torch.Tensor): the inputs, ``[*B, D]`` (the same for
                every head) or ``[K, *B, D]`` (one per head, ``per_head_inputs=True``).

        Keyword Args:
            per_head_inputs (bool): whether the inputs carry the leading ``K`` dim.

        Returns:
            the values, ``[K, *B, 1]``.

        Examples:
            >>> import torch
            >>> from tensordict import TensorDict
            >>> net = GoalConditionedCriticNet(GoalObservationNormalizer(4, 2), 2, hidden_sizes=(8,))
            >>> params = TensorDict.from_module(net).expand(3).clone()
            >>> q = net.forward_stacked(params, torch.randn(5, 4), torch.randn(5, 2), torch.rand(5, 2),
            ...     per_head_inputs=False)
            >>> q.shape
            torch.Size([3, 5, 1])
        """
        weights = params.get("mlp")
        heads = weights.get((next(iter(self.mlp._modules)), "weight")).shape[0]
        batch = observation.shape[1:-1] if per_head_inputs else observation.shape[:-1]
        # the statistics as [K, 1, ..., 1, D], to broadcast over the batch dims
        stats = params.get("normalizer")

        def normalise(x, key, normalizer):
            loc, scale = stats.get((key, "loc")), stats.get((key, "scale"))
            view = (heads,) + (1,) * len(batch) + loc.shape[1:]
            return ((x - loc.reshape(view)) / scale.reshape(view)).clamp(-normalizer.clip, normalizer.clip)

        obs = normalise(observation, "observation", self.normalizer.observation)
        goal = normalise(goal, "goal", self.normalizer.goal)
        action = action / self.max_action
        if not per_head_inputs:
            action = action.expand(heads, *action.shape)
        x = torch.cat([obs, goal, action], -1)
        x = x.reshape(heads, -1, x.shape[-1])
        for name, layer in self.mlp.named_children():
            if type(layer) is nn.Linear:
                weight, bias = weights.get((name, "weight")), weights.get((name, "bias"))
                x = torch.baddbmm(bias.unsqueeze(-2), x, weight.transpose(-1, -2))
            elif type(layer) is nn.ReLU:
                x = x.relu()
            else:
                raise TypeError(
                    f"forward_stacked runs Linear and ReLU layers (see stackable), not {type(layer).__name__}."
                )
        return x.reshape(heads, *batch, x.shape[-1])


def make_ddpg_actor_critic(
    observation_dim: int,
    goal_dim: int,
    action_dim: int,
    *,
    hidden_sizes: Sequence[int] = (256, 256, 256),
    clip: float = 5.0,
    eps: float = 1e-2,
    max_action: float = 1.0,
    observation_key: NestedKey = "observation",
    goal_key: NestedKey = "desired_goal",
    achieved_goal_key: NestedKey = "achieved_goal",
    action_key: NestedKey = "action",
    value_key: NestedKey = "state_action_value",
    init: str = "torch",
    device: torch.device | str | None = None,
) -> tuple[TensorOutputModule, TensorOutputModule, GoalObservationNormalizer]:
    """Builds the HER-paper goal-conditioned DDPG actor and critic sharing one normaliser.

    The actor reads ``(observation_key, goal_key)`` and writes ``action_key`` in
    ``[-max_action, max_action]`` (tanh); the critic reads ``(observation_key, goal_key,
    action_key)`` and writes ``value_key`` of shape ``[*B, 1]``. Both networks normalise the
    observation and the goal *inside the model* with the returned ``normalizer`` (the very
    same module object is a submodule of both), so the replay buffer and the HER relabelling
    only ever see raw goals. Its statistics are buffers: they appear in the ``state_dict``
    of the actor and of the critic (under ``module.normalizer.*``) and change only through
    ``normalizer.update(td)``, which reads ``observation_key``, ``goal_key`` and
    ``achieved_goal_key``. Build the networks on their final ``device`` before creating the
    loss (:class:`~torchrl_herdt.objectives.ddpg_her.HERDDPGLoss`) and optimisers.

    Args:
        observation_dim (int): observation size.
        goal_dim (int): goal size.
        action_dim (int): action size.

    Keyword Args:
        hidden_sizes (sequence of int, optional): hidden widths of both MLPs.
            Defaults to ``(256, 256, 256)``.
        clip (float, optional): clip range of the normalised inputs. Defaults to ``5.0``.
        eps (float, optional): standard-deviation floor of the normaliser.
            Defaults to ``1e-2``.
        max_action (float, optional): action bound. Defaults to ``1.0``.
        observation_key (NestedKey, optional): defaults to ``"observation"``.
        goal_key (NestedKey, optional): the goal the networks condition on.
            Defaults to ``"desired_goal"``.
        achieved_goal_key (NestedKey, optional): extra goal key the normaliser learns
            goal statistics from (``None`` to use ``goal_key`` only).
            Defaults to ``"achieved_goal"``.
        action_key (NestedKey, optional): defaults to ``"action"``.
        value_key (NestedKey, optional): defaults to ``"state_action_value"``.
        init (str, optional): weight initialisation of every linear layer: ``"torch"``
            (PyTorch's default, Kaiming-uniform) or ``"xavier"`` (Xavier-uniform weights and
            zero biases, what the authors' HGG-based code uses). Defaults to ``"torch"``.
        device (torch.device, optional): where the networks live. Defaults to ``None``.

    Returns:
        ``(actor, critic, normalizer)``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor, critic, normalizer = make_ddpg_actor_critic(10, 3, 4, hidden_sizes=(32, 32))
        >>> td = TensorDict(
        ...     observation=torch.randn(8, 10),
        ...     desired_goal=torch.randn(8, 3),
        ...     achieved_goal=torch.randn(8, 3),
        ...     batch_size=[8],
        ... )
        >>> normalizer.update(td)
        >>> td = critic(actor(td))
        >>> td["action"].shape, td["state_action_value"].shape
        (torch.Size([8, 4]), torch.Size([8, 1]))
    """
    for name, dim in (
        ("observation_dim", observation_dim),
        ("goal_dim", goal_dim),
        ("action_dim", action_dim),
    ):
        if not isinstance(dim, int) or dim <= 0:
            raise ValueError(f"{name} must be a positive int, got {dim!r}.")
    hidden_sizes = tuple(hidden_sizes)
    if any(not isinstance(h, int) or h <= 0 for h in hidden_sizes):
        raise ValueError(f"hidden_sizes must be positive ints, got {hidden_sizes!r}.")
    if not max_action > 0:
        raise ValueError(f"max_action must be > 0, got {max_action}.")
    if init not in INITIALISATIONS:
        raise ValueError(f"init must be one of {INITIALISATIONS}, got {init!r}.")
    goal_keys = (goal_key,) if achieved_goal_key is None else (goal_key, achieved_goal_key)
    normalizer = GoalObservationNormalizer(
        observation_dim,
        goal_dim,
        eps=eps,
        clip=clip,
        observation_key=observation_key,
        goal_keys=goal_keys,
        device=device,
    )
    actor_net = GoalConditionedActorNet(normalizer, action_dim, hidden_sizes=hidden_sizes, max_action=max_action).to(
        device
    )
    critic_net = GoalConditionedCriticNet(normalizer, action_dim, hidden_sizes=hidden_sizes, max_action=max_action).to(
        device
    )
    if init == "xavier":
        for layer in (*actor_net.modules(), *critic_net.modules()):
            if isinstance(layer, nn.Linear):
                nn.init.xavier_uniform_(layer.weight)
                nn.init.zeros_(layer.bias)
    actor = TensorOutputModule(actor_net, in_keys=[observation_key, goal_key], out_keys=[action_key])
    critic = TensorOutputModule(critic_net, in_keys=[observation_key, goal_key, action_key], out_keys=[value_key])
    return actor, critic, normalizer


def _initialise(module: nn.Module, init: str) -> None:
    for layer in module.modules():
        if isinstance(layer, nn.Linear):
            if init == "xavier":
                nn.init.xavier_uniform_(layer.weight)
                nn.init.zeros_(layer.bias)
            else:
                layer.reset_parameters()


def make_q_heads(critic: TensorDictModule, num_heads: int, *, init: str = "torch") -> list[TensorDictModule]:
    """``num_heads`` Q-networks for a twin-critic loss (TD3, SAC): ``critic`` itself, then copies
    of it with weights initialised anew (``init``, as in :func:`make_ddpg_actor_critic`) that
    share ``critic``'s normaliser: a loss given the list reads one set of statistics.

    Args:
        critic (TensorDictModule): a critic of :func:`make_ddpg_actor_critic` (its module holds
            the normaliser as ``normalizer``).
        num_heads (int): how many heads, ``>= 1``.

    Keyword Args:
        init (str, optional): ``"torch"`` or ``"xavier"``. Defaults to ``"torch"``.

    Examples:
        >>> actor, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
        >>> heads = make_q_heads(critic, 2)
        >>> heads[0] is critic, heads[1].module.normalizer is normalizer
        (True, True)
    """
    if isinstance(num_heads, bool) or not isinstance(num_heads, int) or num_heads < 1:
        raise ValueError(f"num_heads must be an int >= 1, got {num_heads!r}.")
    if init not in INITIALISATIONS:
        raise ValueError(f"init must be one of {INITIALISATIONS}, got {init!r}.")
    normalizer = critic.module.normalizer
    heads = [critic]
    for _ in range(num_heads - 1):
        head = copy.deepcopy(critic, memo={id(normalizer): normalizer})  # the normaliser is shared, not copied
        _initialise(head.module.mlp, init)
        heads.append(head)
    return heads


class GoalConditionedGaussianActorNet(nn.Module):
    """Gaussian policy parameters ``(loc, scale)`` of ``MLP([norm(obs), norm(goal)])``.

    The MLP writes ``2 * action_dim`` values, split by TorchRL's
    :class:`~tensordict.nn.NormalParamExtractor` into a location and a positive scale (biased
    softplus); :func:`make_sac_actor` puts a ``TanhNormal`` over them.

    Args:
        normalizer (GoalObservationNormalizer): the (shared) normaliser.
        action_dim (int): size of the action.

    Keyword Args:
        hidden_sizes (sequence of int, optional): hidden widths. Defaults to ``(256, 256, 256)``.

    Examples:
        >>> import torch
        >>> net = GoalConditionedGaussianActorNet(GoalObservationNormalizer(4, 2), 2, hidden_sizes=(8,))
        >>> loc, scale = net(torch.randn(5, 4), torch.randn(5, 2))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([5, 2]), True)
    """

    def __init__(
        self, normalizer: GoalObservationNormalizer, action_dim: int, *, hidden_sizes: Sequence[int] = (256, 256, 256)
    ) -> None:
        super().__init__()
        from tensordict.nn import NormalParamExtractor

        self.normalizer = normalizer
        self.mlp = _mlp(normalizer.observation_dim + normalizer.goal_dim, hidden_sizes, 2 * action_dim)
        self.extractor = NormalParamExtractor()

    def forward(self, observation: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        obs, goal = self.normalizer(observation, goal)
        return self.extractor(self.mlp(torch.cat([obs, goal], -1)))


def make_sac_actor(
    normalizer: GoalObservationNormalizer,
    action_dim: int,
    *,
    hidden_sizes: Sequence[int] = (256, 256, 256),
    max_action: float = 1.0,
    init: str = "torch",
    observation_key: NestedKey = "observation",
    goal_key: NestedKey = "desired_goal",
    action_key: NestedKey = "action",
    device: torch.device | str | None = None,
):
    """SAC's stochastic goal-conditioned actor: a ``TanhNormal`` in ``[-max_action, max_action]``
    over :class:`GoalConditionedGaussianActorNet`, reading the observation and goal through
    ``normalizer`` (pass the critic's, so both see the same statistics).

    Under ``ExplorationType.RANDOM`` (collectors, SAC's loss) it samples; under
    ``DETERMINISTIC`` (the tests, the curriculum's feedback) it writes the tanh of the
    Gaussian's location. Its ``state_dict`` holds the normaliser, as the DDPG actor's does.

    Args:
        normalizer (GoalObservationNormalizer): the shared normaliser.
        action_dim (int): size of the action.

    Keyword Args:
        hidden_sizes (sequence of int, optional): defaults to ``(256, 256, 256)``.
        max_action (float, optional): action bound. Defaults to ``1.0``.
        init (str, optional): ``"torch"`` or ``"xavier"``. Defaults to ``"torch"``.
        observation_key, goal_key, action_key (NestedKey, optional): the keys read and written.
        device (torch.device, optional): where the network lives.

    Returns:
        a :class:`~torchrl.modules.ProbabilisticActor`.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> _, critic, normalizer = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(8,))
        >>> actor = make_sac_actor(normalizer, 2, hidden_sizes=(8,))
        >>> td = TensorDict(observation=torch.randn(3, 4), desired_goal=torch.randn(3, 2), batch_size=[3])
        >>> with set_exploration_type(ExplorationType.DETERMINISTIC):
        ...     actor(td)["action"].shape
        torch.Size([3, 2])
    """
    from torchrl.data import Bounded
    from torchrl.modules import ProbabilisticActor, TanhNormal

    if init not in INITIALISATIONS:
        raise ValueError(f"init must be one of {INITIALISATIONS}, got {init!r}.")
    if not max_action > 0:
        raise ValueError(f"max_action must be > 0, got {max_action}.")
    net = GoalConditionedGaussianActorNet(normalizer, action_dim, hidden_sizes=tuple(hidden_sizes)).to(device)
    if init == "xavier":
        _initialise(net.mlp, init)
    params = TensorOutputModule(net, in_keys=[observation_key, goal_key], out_keys=["loc", "scale"])
    return ProbabilisticActor(
        params,
        in_keys=["loc", "scale"],
        out_keys=[action_key],
        spec=Bounded(-max_action, max_action, shape=(action_dim,), device=device),
        distribution_class=TanhNormal,
        distribution_kwargs={"low": -max_action, "high": max_action},
        return_log_prob=False,
    )
