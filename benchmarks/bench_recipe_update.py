"""Times one recipe update, HER and energy sampling included, against plain PyTorch on a plain sample.

The recipe's side is what ``recipes/train.py`` runs per update under the authors' settings
(``replay_priority=energy``, ``init=xavier``, ``clip_placement=bootstrap``): ``rb.sample()`` from
the buffer of ``recipes.utils.make_replay_buffer`` (HER ``future`` relabelling, ``her_ratio`` 0.8,
episodes drawn in proportion to their energy), then ``recipes.utils.make_update``'s update through
``HERDDPGLoss`` (both losses, one backward, fused Adam on both nets), and the polyak-0.95 soft
update once per round of 20 updates, as the recipe steps it.

The floor is the same maths written directly against the networks' ``nn.Module`` s (no
TensorDict in the update, targets as plain module copies, one ``torch._foreach_lerp_`` per
round) on a **plain uniform sample**: ``TensorDictReplayBuffer.sample()`` of the same data with
TorchRL's ``RandomSampler`` and no transform. A second floor indexes the storage's tensors with
``torch.randint`` (no replay buffer at all).

Buffers: capacity 1e6 (the recipe's), holding ``--transitions`` Fetch-like transitions of 50-step
episodes (observation 25, goals 3, action 4); 3 x 256 ReLU nets, the normaliser inside, fed from
the buffer. All candidates run in one process, interleaved round block by round block, one torch
thread; medians over the blocks, of this process's CPU time by default (``--clock wall`` for wall
time): on a loaded machine the process's CPU time leaves out the time other processes held the
core. ``--parts`` adds where each update spends its time, the recipe's and the floor's updates
alternated one by one.

``--losses td3 sac`` also times the recipe's update under ``loss=td3`` and ``loss=sac`` (their
networks from ``recipes.utils.make_networks``, the same buffer), beside the DDPG one;
``--vmapped-heads`` adds each of them once more with TorchRL's own vmapped Q-head calls (the
``TD3Loss`` / ``SACLoss`` path) instead of the package's stacked one.

``--parallel-update`` also times the recipe's update with ``parallel_update=true`` (the actor's
branch in a thread of its own beside the critic's, ``HERDDPGLoss.compute_gradients``); it is
read in wall time (``--clock wall``: the process's CPU time counts both threads' work) and pays
off only where the second core is free.

Usage::

    python benchmarks/bench_recipe_update.py --batch 256 2048 --blocks 15 --rounds 2 --parts
    python benchmarks/bench_recipe_update.py --batch 256 2048 --parallel-update --clock wall
    python benchmarks/bench_recipe_update.py --batch 256 --losses td3 sac --vmapped-heads
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
import types
import warnings

import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.objectives import SACLoss, TD3Loss

from bench_her_sampling import GOAL, OBS, fetch_like_chunk
from recipes.config import AUTHORS_SETTINGS, Config
from recipes.utils import make_loss, make_optimizers, make_replay_buffer, make_update
from recipes.utils import make_networks as make_recipe_networks
from torchrl_herdt.envs.tasks import get_task

ACT = 4
UPDATES_PER_ROUND = 20  # the recipe's updates_per_episode: one soft update after them


def make_config(batch: int, loss: str = "ddpg") -> Config:
    return Config(task="FetchPush", batch_size=batch, loss=loss, **AUTHORS_SETTINGS)


def make_networks(cfg: Config):
    """The recipe's networks for ``cfg.loss`` (``recipes.utils.make_networks``), sized as a Fetch env's."""
    torch.manual_seed(0)
    specs = types.SimpleNamespace(
        observation_spec={"observation": torch.zeros(OBS), "desired_goal": torch.zeros(GOAL)},
        action_spec=torch.zeros(ACT),
    )
    return make_recipe_networks(cfg, specs)


class RecipeUpdate:
    """The recipe's round: ``update(rb.sample())`` ``UPDATES_PER_ROUND`` times, then the soft update."""

    def __init__(self, cfg: Config, rb, *, vmapped_heads: bool = False, parallel_branches: bool = False) -> None:
        self.rb = rb
        actor, critic, self.normalizer = make_networks(cfg)
        self.loss_module, self.target_updater = make_loss(cfg, actor, critic)
        if vmapped_heads:  # TorchRL's own Q-head calls, as the loss's TorchRL base builds them
            base = next(b for b in (TD3Loss, SACLoss) if isinstance(self.loss_module, b))
            base._make_vmap(self.loss_module)
        self.optimizers = make_optimizers(cfg, self.loss_module)
        self.update = make_update(
            self.loss_module, *self.optimizers.values(), compile=False, parallel_branches=parallel_branches
        )

    def round(self, device: str = "cpu") -> None:
        for _ in range(UPDATES_PER_ROUND):
            self.update(self.rb.sample().to(device))
        self.target_updater.step()


class PlainUpdate:
    """The same maths on ``nn.Module`` s; ``sample()`` hands it the batch's tensors."""

    def __init__(self, cfg: Config, sample) -> None:
        self.sample = sample
        actor, critic, self.normalizer = make_networks(cfg)
        self.actor, self.critic = actor.module, critic.module
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.target_actor.normalizer = self.target_critic.normalizer = self.actor.normalizer  # one set of statistics
        self.online = [*self.actor.mlp.parameters(), *self.critic.mlp.parameters()]
        self.targets = [*self.target_actor.mlp.parameters(), *self.target_critic.mlp.parameters()]
        self.critic_params = list(self.critic.mlp.parameters())
        self.opt_actor = torch.optim.Adam(self.actor.mlp.parameters(), lr=cfg.lr_actor, fused=True)
        self.opt_critic = torch.optim.Adam(self.critic.mlp.parameters(), lr=cfg.lr_critic, fused=True)
        self.gamma, self.action_l2, self.tau = cfg.gamma, cfg.action_l2, 1.0 - cfg.polyak
        self.low = -1.0 / (1.0 - cfg.gamma)
        self.bootstrap = cfg.clip_placement == "bootstrap"

    def losses(self, o, g, a, o2, g2, r, term) -> torch.Tensor:
        with torch.no_grad():
            q2 = self.target_critic(o2, g2, self.target_actor(o2, g2))
            if self.bootstrap:
                y = r + self.gamma * (~term).float() * q2.clamp(self.low, 0.0)
            else:
                y = (r + self.gamma * (~term).float() * q2).clamp(self.low, 0.0)
        loss_value = (self.critic(o, g, a) - y).pow(2).mean()
        pi = self.actor(o, g)
        for p in self.critic_params:  # the actor loss must not produce critic gradients
            p.requires_grad_(False)
        loss_actor = -self.critic(o, g, pi).mean() + self.action_l2 * pi.pow(2).mean()
        for p in self.critic_params:
            p.requires_grad_(True)
        return loss_actor + loss_value

    def update(self, *batch) -> None:
        loss = self.losses(*batch)
        self.opt_actor.zero_grad(set_to_none=True)
        self.opt_critic.zero_grad(set_to_none=True)
        loss.backward()
        self.opt_actor.step()
        self.opt_critic.step()

    def round(self, device: str = "cpu") -> None:
        for _ in range(UPDATES_PER_ROUND):
            self.update(*self.sample())
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.online, self.tau)


def fill(transitions: int, *rbs) -> None:
    gen = torch.Generator().manual_seed(0)
    episodes = transitions // 50
    for first in range(0, episodes, 200):
        chunk = fetch_like_chunk(min(200, episodes - first), first, gen)
        for rb in rbs:
            rb.extend(chunk.clone())


def uniform_td_sampler(rb):
    """The plain uniform sample: TorchRL's ``RandomSampler``, no transform."""

    def sample():
        td = rb.sample()
        nxt = td.get("next")
        return (
            td.get("observation"),
            td.get("desired_goal"),
            td.get("action"),
            nxt.get("observation"),
            nxt.get("desired_goal"),
            nxt.get("reward"),
            nxt.get("terminated"),
        )

    return sample


def uniform_tensor_sampler(rb, batch: int):
    """The floor without a replay buffer: the storage's tensors indexed by one ``randint``."""
    data = rb.storage._storage
    keys = [
        "observation",
        "desired_goal",
        "action",
        ("next", "observation"),
        ("next", "desired_goal"),
        ("next", "reward"),
        ("next", "terminated"),
    ]
    tensors = [data.get(k) for k in keys]
    n = len(rb)

    def sample():
        index = torch.randint(n, (batch,))
        return tuple(t[index] for t in tensors)

    return sample


def recipe_update_parts(impl: RecipeUpdate, clock) -> list[float]:
    """One recipe update, timed part by part (the sample's pieces as ``rb.sample()`` runs them)."""
    rb, loss_module, opts = impl.rb, impl.loss_module, list(impl.optimizers.values())
    t = [clock()]
    index, _ = rb._sampler.sample(rb._storage, rb._batch_size)
    t.append(clock())
    data = rb._storage.get(index)
    t.append(clock())
    data = rb._transform(data)
    t.append(clock())
    out = loss_module(data)
    t.append(clock())
    for opt in opts:
        opt.zero_grad(set_to_none=True)
    (out["loss_actor"] + out["loss_value"]).backward()
    t.append(clock())
    for opt in opts:
        opt.step()
    t.append(clock())
    return [b - a for a, b in zip(t[:-1], t[1:])]


def plain_update_parts(impl: PlainUpdate, clock) -> list[float]:
    """One update of the floor, timed as the recipe's parts (its whole sample in the first)."""
    t = [clock()]
    batch = impl.sample()
    t.append(clock())
    loss = impl.losses(*batch)
    t.append(clock())
    impl.opt_actor.zero_grad(set_to_none=True)
    impl.opt_critic.zero_grad(set_to_none=True)
    loss.backward()
    t.append(clock())
    impl.opt_actor.step()
    impl.opt_critic.step()
    t.append(clock())
    return [b - a for a, b in zip(t[:-1], t[1:])]


RECIPE_PARTS = ("sampler: indices", "storage: gather rows", "HER transform", "loss forward", "backward", "Adam x 2")
PLAIN_PARTS = ("uniform sample", "loss forward", "backward", "Adam x 2")


def parts_table(recipe: RecipeUpdate, plain: PlainUpdate, updates: int, clock) -> dict[str, dict[str, float]]:
    """Median ms of each part, the recipe's and the floor's updates alternated one by one."""
    times = {"recipe": {n: [] for n in RECIPE_PARTS}, "plain": {n: [] for n in PLAIN_PARTS}}
    times["recipe"]["rb.sample() whole"] = []
    times["plain"]["soft update (/ 20)"] = []
    times["recipe"]["soft update (/ 20)"] = []
    for i in range(updates):
        for name, value in zip(RECIPE_PARTS, recipe_update_parts(recipe, clock)):
            times["recipe"][name].append(value)
        for name, value in zip(PLAIN_PARTS, plain_update_parts(plain, clock)):
            times["plain"][name].append(value)
        t0 = clock()
        recipe.rb.sample()
        times["recipe"]["rb.sample() whole"].append(clock() - t0)
        if i % UPDATES_PER_ROUND == UPDATES_PER_ROUND - 1:
            t0 = clock()
            recipe.target_updater.step()
            t1 = clock()
            with torch.no_grad():
                torch._foreach_lerp_(plain.targets, plain.online, plain.tau)
            t2 = clock()
            times["recipe"]["soft update (/ 20)"].append((t1 - t0) / UPDATES_PER_ROUND)
            times["plain"]["soft update (/ 20)"].append((t2 - t1) / UPDATES_PER_ROUND)
    return {side: {n: statistics.median(v) * 1e3 for n, v in parts.items()} for side, parts in times.items()}


def bench(
    batch: int,
    transitions: int,
    blocks: int,
    rounds: int,
    parts: bool,
    clock,
    losses=(),
    vmapped_heads=False,
    parallel_update=False,
) -> dict:
    cfg = make_config(batch)
    rb = make_replay_buffer(cfg, get_task(cfg.task), torch.device("cpu"))
    plain_rb = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.buffer_size), batch_size=batch)
    fill(transitions, rb, plain_rb)
    impls = {
        "recipe": RecipeUpdate(cfg, rb),
        "plain + uniform sample": PlainUpdate(cfg, uniform_td_sampler(plain_rb)),
        "plain + randint index": PlainUpdate(cfg, uniform_tensor_sampler(plain_rb, batch)),
    }
    if parallel_update:
        impls["recipe, parallel_update"] = RecipeUpdate(cfg, rb, parallel_branches=True)
    # the other losses' updates on the same buffer (their sampling is the same)
    impls.update({f"recipe, loss={loss}": RecipeUpdate(make_config(batch, loss), rb) for loss in losses})
    if vmapped_heads:
        impls.update(
            {
                f"recipe, loss={loss}, vmapped heads": RecipeUpdate(make_config(batch, loss), rb, vmapped_heads=True)
                for loss in losses
            }
        )
    stats = rb.storage._storage[: min(len(rb), 100_000)]
    for impl in impls.values():
        impl.normalizer.update(stats)
        impl.round()  # warm-up
    times = {name: [] for name in impls}
    for _ in range(blocks):  # interleaved: the machine's load hits every candidate alike
        for name, impl in impls.items():
            t0 = clock()
            for _ in range(rounds):
                impl.round()
            times[name].append((clock() - t0) / (rounds * UPDATES_PER_ROUND) * 1e3)
    out = {"ms": {name: statistics.median(v) for name, v in times.items()}}
    if parts:
        updates = max(rounds * blocks, 1) * UPDATES_PER_ROUND
        out["parts"] = parts_table(impls["recipe"], impls["plain + uniform sample"], updates, clock)
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 2048])
    parser.add_argument("--transitions", type=int, default=100_000, help="transitions in the buffers")
    parser.add_argument("--blocks", type=int, default=15, help="interleaved blocks per candidate")
    parser.add_argument("--rounds", type=int, default=2, help="rounds of 20 updates per block")
    parser.add_argument("--parts", action="store_true", help="also time the parts of one update")
    parser.add_argument(
        "--losses",
        nargs="*",
        choices=("td3", "sac"),
        default=[],
        help="also time the recipe's update under these losses (loss=td3|sac), beside the DDPG one",
    )
    parser.add_argument(
        "--vmapped-heads",
        action="store_true",
        help="with --losses: also time each with TorchRL's vmapped Q-head calls instead of the stacked ones",
    )
    parser.add_argument(
        "--parallel-update",
        action="store_true",
        help="also time the DDPG update with parallel_update=true (read it with --clock wall)",
    )
    parser.add_argument(
        "--clock",
        choices=("cpu", "wall"),
        default="cpu",
        help="cpu: this process's CPU time (time.process_time; robust to other processes on the cores); wall: wall time",
    )
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore", category=UserWarning)
    torch.set_num_threads(1)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    load = os.getloadavg()
    print(
        f"torch {torch.__version__}, 1 thread, {args.clock} time, {args.transitions} transitions in a 1e6 buffer, "
        f"medians of {args.blocks} interleaved blocks of {args.rounds} x {UPDATES_PER_ROUND} updates; load before "
        f"{'/'.join(f'{x:.2f}' for x in load)} on {os.cpu_count()} cores\n"
    )
    print(
        "| batch | recipe (ms) | plain + uniform sample (ms) | plain + randint index (ms) "
        "| recipe / plain + uniform sample | recipe / plain + randint index |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    results = {}
    for batch in args.batch:
        res = results[batch] = bench(
            batch,
            args.transitions,
            args.blocks,
            args.rounds,
            args.parts,
            clock,
            args.losses,
            args.vmapped_heads,
            args.parallel_update,
        )
        ms = res["ms"]
        print(
            f"| {batch} | {ms['recipe']:.2f} | {ms['plain + uniform sample']:.2f} | "
            f"{ms['plain + randint index']:.2f} | {ms['recipe'] / ms['plain + uniform sample']:.3f} | "
            f"{ms['recipe'] / ms['plain + randint index']:.3f} |",
            flush=True,
        )
    if args.losses:
        print("\n| batch | loss | recipe update (ms) | / the DDPG recipe update | / plain DDPG + uniform sample |")
        print("|---:|---|---:|---:|---:|")
        for batch, res in results.items():
            ms = res["ms"]
            for loss in args.losses:
                for label in (loss, f"{loss}, vmapped heads") if args.vmapped_heads else (loss,):
                    own = ms[f"recipe, loss={label}"]
                    print(
                        f"| {batch} | {label} | {own:.2f} | {own / ms['recipe']:.3f} | "
                        f"{own / ms['plain + uniform sample']:.3f} |"
                    )
    if args.parallel_update:
        print("\n| batch | recipe, parallel_update (ms) | / the recipe update | / plain DDPG + uniform sample |")
        print("|---:|---:|---:|---:|")
        for batch, res in results.items():
            ms = res["ms"]
            own = ms["recipe, parallel_update"]
            print(f"| {batch} | {own:.2f} | {own / ms['recipe']:.3f} | {own / ms['plain + uniform sample']:.3f} |")
    if args.parts:
        for batch, res in results.items():
            recipe, plain = res["parts"]["recipe"], res["parts"]["plain"]
            print(f"\nWhere one update goes, batch {batch} (median ms of each part, updates alternated):\n")
            print("| part | recipe | plain + uniform sample |")
            print("|---|---:|---:|")
            print(f"| sample (whole) | {recipe['rb.sample() whole']:.3f} | {plain['uniform sample']:.3f} |")
            for name in RECIPE_PARTS[:3]:
                print(f"| - {name} | {recipe[name]:.3f} | |")
            for name in ("loss forward", "backward", "Adam x 2", "soft update (/ 20)"):
                print(f"| {name} | {recipe[name]:.3f} | {plain[name]:.3f} |")
    print(f"\nload after: {'/'.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
