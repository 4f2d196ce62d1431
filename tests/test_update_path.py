"""One recipe update does the plain PyTorch update's work, plus its sampling, and little more.

Not a timing test: it counts what one update executes, which does not depend on the machine or
its load: the matrix multiplies, every kernel (ATen op, forward and backward), every Python and
C function call, and TorchRL's parameter swaps (``TensorDictParams.to_module``). The update is
the recipe's own (``recipes.utils``: ``rb.sample()`` from the HER buffer, uniform or
energy-prioritised, then ``make_update``'s losses, backward and Adam steps); the reference is
the same maths written against the networks' ``nn.Module`` s on a uniform
``TensorDictReplayBuffer`` sample of the same data.

What a slower update path looks like here: a network run twice (the matrix multiplies grow),
TorchRL's swap of the parameters around every network call (before ``HERDDPGLoss`` bound its
networks: 8,400 function calls per update at batch 64, 4.8x the reference's 1,760; 2,600 or
1.5x with them), or TensorDict round trips per key.
"""

from __future__ import annotations

import collections
import copy
import types

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torch.utils._python_dispatch import TorchDispatchMode
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from tests.call_count import function_calls
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic

recipes_utils = pytest.importorskip("recipes.utils")
from recipes.config import AUTHORS_SETTINGS, Config  # noqa: E402

BATCH, OBS, GOAL, ACT, T = 64, 10, 3, 4, 50
MATMULS = ("aten.addmm", "aten.mm", "aten.bmm", "aten.matmul", "aten.linear")


def _episodes(n: int, generator: torch.Generator) -> TensorDict:
    """``n`` Fetch-like episodes of ``T`` steps, flat, as a collector writes them."""
    rows = n * T
    path = (
        torch.rand(n, 1, GOAL, generator=generator) + 0.01 * torch.randn(n, T + 1, GOAL, generator=generator)
    ).cumsum(1)
    ag, next_ag = path[:, :-1].reshape(rows, GOAL), path[:, 1:].reshape(rows, GOAL)
    goal = torch.rand(n, 1, GOAL, generator=generator).expand(n, T, GOAL).reshape(rows, GOAL)
    last = (torch.arange(rows) % T == T - 1).unsqueeze(-1)
    no = torch.zeros(rows, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(rows, OBS, generator=generator),
            "achieved_goal": ag,
            "desired_goal": goal.clone(),
            "action": torch.rand(rows, ACT, generator=generator) * 2 - 1,
            "done": no.clone(),
            "terminated": no.clone(),
            "truncated": no.clone(),
            ("collector", "traj_ids"): torch.arange(n).repeat_interleave(T),
            "next": {
                "observation": torch.randn(rows, OBS, generator=generator),
                "achieved_goal": next_ag,
                "desired_goal": goal.clone(),
                "reward": -torch.ones(rows, 1),
                "done": last,
                "terminated": no.clone(),
                "truncated": last.clone(),
            },
        },
        batch_size=[rows],
    )


class _PlainUpdate:
    """The recipe's DDPG update written directly against ``nn.Module`` s (the reference)."""

    def __init__(self, cfg: Config, actor, critic) -> None:
        self.actor, self.critic = actor.module, critic.module
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_params = list(self.critic.parameters())
        self.opts = [
            torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor, fused=True),
            torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, fused=True),
        ]
        self.gamma, self.action_l2, self.low = cfg.gamma, cfg.action_l2, -1.0 / (1.0 - cfg.gamma)

    def __call__(self, td: TensorDictBase) -> None:
        o, g, a = td["observation"], td["desired_goal"], td["action"]
        o2, g2 = td["next", "observation"], td["next", "desired_goal"]
        with torch.no_grad():
            q2 = self.target_critic(o2, g2, self.target_actor(o2, g2))
            y = (td["next", "reward"] + self.gamma * (~td["next", "terminated"]).float() * q2).clamp(self.low, 0.0)
        loss_value = (self.critic(o, g, a) - y).pow(2).mean()
        pi = self.actor(o, g)
        for p in self.critic_params:
            p.requires_grad_(False)
        loss_actor = -self.critic(o, g, pi).mean() + self.action_l2 * pi.pow(2).mean()
        for p in self.critic_params:
            p.requires_grad_(True)
        for opt in self.opts:
            opt.zero_grad(set_to_none=True)
        (loss_actor + loss_value).backward()
        for opt in self.opts:
            opt.step()


class _KernelCount(TorchDispatchMode):
    """Counts the ATen ops dispatched while active, by name (autograd's backward included)."""

    def __init__(self) -> None:
        super().__init__()
        self.ops: collections.Counter = collections.Counter()

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops[str(func.overloadpacket)] += 1
        return func(*args, **(kwargs or {}))


def _kernels(fn) -> collections.Counter:
    counter = _KernelCount()
    with counter:
        fn()
    return counter.ops


def _recipe_update(cfg: Config, actor, critic, data: TensorDict):
    """The recipe's update, ``make_update``'s step on an ``rb.sample()`` of ``data`` from the
    recipe's buffer, and the loss's soft update."""
    task = types.SimpleNamespace(threshold=0.05, height_dim=2)  # all make_replay_buffer reads of the task
    rb = recipes_utils.make_replay_buffer(cfg, task, torch.device("cpu"))
    rb.extend(data.clone())
    loss_module, target_updater = recipes_utils.make_loss(cfg, actor, critic)
    update = recipes_utils.make_update(
        loss_module, *recipes_utils.make_optimizers(cfg, loss_module).values(), compile=False
    )

    def recipe_update():
        update(rb.sample())

    return recipe_update, target_updater


@pytest.fixture(scope="module", params=["default", "authors"])
def updates(request):
    """The recipe's update and the plain one, each with its sample, over the same episodes."""
    settings = AUTHORS_SETTINGS if request.param == "authors" else {}
    cfg = Config(task="FetchPush", batch_size=BATCH, buffer_size=5_000, hidden_size=32, **settings)
    plain_rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=BATCH)
    data = _episodes(60, torch.Generator().manual_seed(0))
    plain_rb.extend(data)
    torch.manual_seed(0)
    actor, critic, normalizer = make_ddpg_actor_critic(
        OBS, GOAL, ACT, hidden_sizes=(cfg.hidden_size,) * 3, init=cfg.init
    )
    normalizer.update(data)
    plain = _PlainUpdate(cfg, copy.deepcopy(actor), copy.deepcopy(critic))
    recipe_update, target_updater = _recipe_update(cfg, actor, critic, data)

    def plain_update():
        plain(plain_rb.sample())

    for _ in range(3):  # first calls build caches and optimiser state
        recipe_update()
        plain_update()
    target_updater.step()
    return recipe_update, plain_update


def test_the_update_runs_each_network_as_often_as_the_plain_update(updates):
    recipe_update, plain_update = updates
    recipe, plain = _kernels(recipe_update), _kernels(plain_update)
    count = {name: sum(ops[m] for m in MATMULS) for name, ops in (("recipe", recipe), ("plain", plain))}
    assert count["recipe"] == count["plain"] > 0, count


def test_the_update_dispatches_few_kernels_beyond_the_plain_update(updates):
    # HER relabelling, the energy sampler and the loss's bookkeeping (td_error, finite checks,
    # the penalty) cost kernels of their own: about 1.2x the plain update's
    recipe_update, plain_update = updates
    recipe, plain = sum(_kernels(recipe_update).values()), sum(_kernels(plain_update).values())
    assert recipe <= 1.4 * plain, (recipe, plain)


def test_the_update_makes_few_function_calls_beyond_the_plain_update(updates):
    # about 1.5x the plain update's (TorchRL's sampling machinery, HER, the loss's TensorDict
    # output); swapping the parameters per network call made it 4.8x
    recipe_update, plain_update = updates
    recipe, plain = function_calls(recipe_update), function_calls(plain_update)
    assert recipe <= 2.0 * plain, (recipe, plain)


def test_the_update_never_swaps_parameters_into_the_networks(updates, monkeypatch):
    recipe_update, _ = updates
    swaps = []
    original = TensorDictBase.to_module

    def counting_to_module(self, *args, **kwargs):
        swaps.append(1)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(TensorDictBase, "to_module", counting_to_module)
    recipe_update()
    assert not swaps


#: Function calls of one update of the recipe's TD3 and SAC losses at batch 64 under the
#: authors' settings (tensordict 0.14.3, torchrl 0.14.1: TD3 6,866 / 7,102 with and without
#: the delayed actor step, SAC 8,041; DDPG's 2,619), with a margin of 1.4x. Most of it is
#: TorchRL's loss bookkeeping and the actors' parameter swaps; with TorchRL's vmapped Q heads
#: instead of the stacked ones it was 11,963 / 12,199 and 13,220
#: (benchmarks/studies/performance.md), which fails.
OTHER_LOSS_BUDGET = {"td3": 9_900, "sac": 11_200}


@pytest.mark.parametrize("loss", sorted(OTHER_LOSS_BUDGET))
def test_td3_and_sac_updates_stay_within_their_call_budgets(loss):
    cfg = Config(task="FetchPush", batch_size=BATCH, buffer_size=5_000, hidden_size=32, loss=loss, **AUTHORS_SETTINGS)
    data = _episodes(60, torch.Generator().manual_seed(0))
    specs = types.SimpleNamespace(  # all make_networks reads of the env
        observation_spec={"observation": torch.zeros(OBS), "desired_goal": torch.zeros(GOAL)},
        action_spec=torch.zeros(ACT),
    )
    torch.manual_seed(0)
    actor, critic, normalizer = recipes_utils.make_networks(cfg, specs)
    normalizer.update(data)
    recipe_update, _ = _recipe_update(cfg, actor, critic, data)
    for _ in range(4):  # first calls build caches and optimiser state
        recipe_update()
    # two updates: TD3 steps its actor on every second one
    calls = [function_calls(recipe_update) for _ in range(2)]
    assert max(calls) <= OTHER_LOSS_BUDGET[loss], calls
