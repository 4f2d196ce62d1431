"""Times one DDPG+HER update through ``HERDDPGLoss`` against plain PyTorch doing the same maths.

One update = critic target (target actor + target critic), critic loss, actor loss with the
action L2 penalty and target clipping, backward, Adam steps on both nets (lr 1e-3) and a
polyak-0.95 soft update; 3 x 256 ReLU nets with the observation/goal normaliser inside,
batch 256, FetchPush sizes (observation 25, goal 3, action 4). Both implementations run
in the same process, interleaved block by block, for each torch thread count; the table
reports medians over blocks and the torchrl/plain ratio.

Usage::

    python benchmarks/bench_ddpg_update.py --threads 1 2 --out /tmp/ddpg.md   # then paste into benchmarks/studies/performance.md
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import time
import warnings

import tensordict
import torch
import torchrl
from tensordict import TensorDict
from torchrl.objectives import SoftUpdate

from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.objectives import ForeachSoftUpdate, HERDDPGLoss

OBS, GOAL, ACT, BATCH = 25, 3, 4, 256
GAMMA, TAU, LR, ACTION_L2 = 0.98, 0.05, 1e-3, 1.0
FUSED = True  # both sides use the fused Adam kernel, as recipes/train.py does


def make_batch(n: int = BATCH, device: str = "cpu") -> TensorDict:
    g = torch.Generator().manual_seed(0)
    done = torch.zeros(n, 1, dtype=torch.bool)
    return TensorDict(
        {
            "observation": torch.randn(n, OBS, generator=g),
            "desired_goal": torch.randn(n, GOAL, generator=g),
            "achieved_goal": torch.randn(n, GOAL, generator=g),
            "action": torch.rand(n, ACT, generator=g) * 2 - 1,
            ("next", "observation"): torch.randn(n, OBS, generator=g),
            ("next", "desired_goal"): torch.randn(n, GOAL, generator=g),
            ("next", "achieved_goal"): torch.randn(n, GOAL, generator=g),
            ("next", "reward"): -(torch.rand(n, 1, generator=g) < 0.8).float(),
            ("next", "done"): done,
            ("next", "terminated"): done.clone(),
            ("next", "truncated"): done.clone(),
        },
        batch_size=[n],
    ).to(device)


class TorchRLUpdate:
    """The update as a user of this package writes it (``updater_cls`` picks the soft update)."""

    def __init__(self, device: str = "cpu", updater_cls=ForeachSoftUpdate) -> None:
        torch.manual_seed(0)
        actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, device=device)
        normalizer.update(make_batch(device=device))
        self.loss = HERDDPGLoss(actor, critic, action_l2=ACTION_L2)
        self.loss.make_value_estimator(gamma=GAMMA)
        self.updater = updater_cls(self.loss, tau=TAU)
        self.opt_actor = torch.optim.Adam(self.loss.actor_network_params.values(True, True), lr=LR, fused=FUSED)
        self.opt_critic = torch.optim.Adam(self.loss.value_network_params.values(True, True), lr=LR, fused=FUSED)

    def __call__(self, td: TensorDict) -> None:
        out = self.loss(td)
        self.opt_actor.zero_grad(set_to_none=True)
        self.opt_critic.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_value"]).backward()
        self.opt_actor.step()
        self.opt_critic.step()
        self.updater.step()


class PlainUpdate:
    """The same maths written directly against nn.Modules (no TensorDict, no functional params)."""

    def __init__(self, device: str = "cpu") -> None:
        torch.manual_seed(0)
        actor, critic, normalizer = make_ddpg_actor_critic(OBS, GOAL, ACT, device=device)
        normalizer.update(make_batch(device=device))
        self.actor, self.critic = actor.module, critic.module
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        # the targets read the online normaliser (as in the HER baselines)
        self.target_actor.normalizer = self.actor.normalizer
        self.target_critic.normalizer = self.actor.normalizer
        self.online = [*self.actor.mlp.parameters(), *self.critic.mlp.parameters()]
        self.targets = [*self.target_actor.mlp.parameters(), *self.target_critic.mlp.parameters()]
        self.critic_params = list(self.critic.parameters())
        self.opt_actor = torch.optim.Adam(self.actor.parameters(), lr=LR, fused=FUSED)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=LR, fused=FUSED)
        self.low = -1.0 / (1.0 - GAMMA)

    def __call__(self, td: TensorDict) -> None:
        o, g, a = td["observation"], td["desired_goal"], td["action"]
        o2, g2 = td["next", "observation"], td["next", "desired_goal"]
        r, term = td["next", "reward"], td["next", "terminated"]
        with torch.no_grad():
            q2 = self.target_critic(o2, g2, self.target_actor(o2, g2))
            y = (r + GAMMA * (~term).float() * q2).clamp(self.low, 0.0)
        loss_value = (self.critic(o, g, a) - y).pow(2).mean()
        pi = self.actor(o, g)
        for p in self.critic_params:  # the actor loss must not produce critic gradients
            p.requires_grad_(False)
        loss_actor = -self.critic(o, g, pi).mean() + ACTION_L2 * pi.pow(2).mean()
        for p in self.critic_params:
            p.requires_grad_(True)
        self.opt_actor.zero_grad(set_to_none=True)
        self.opt_critic.zero_grad(set_to_none=True)
        (loss_actor + loss_value).backward()
        self.opt_actor.step()
        self.opt_critic.step()
        with torch.no_grad():
            torch._foreach_lerp_(self.targets, self.online, TAU)


def time_block(update, td, n: int) -> float:
    start = time.perf_counter()
    for _ in range(n):
        update(td)
    return (time.perf_counter() - start) / n * 1e3


def profile_parts(impl: TorchRLUpdate, td: TensorDict, n: int = 50) -> dict[str, float]:
    """Median ms of the parts of a torchrl update (loss forward / backward+Adam / soft update)."""
    parts = {"loss forward": [], "backward + Adam": [], "soft update": []}
    for _ in range(n):
        t0 = time.perf_counter()
        out = impl.loss(td)
        t1 = time.perf_counter()
        impl.opt_actor.zero_grad(set_to_none=True)
        impl.opt_critic.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_value"]).backward()
        impl.opt_actor.step()
        impl.opt_critic.step()
        t2 = time.perf_counter()
        impl.updater.step()
        t3 = time.perf_counter()
        parts["loss forward"].append(t1 - t0)
        parts["backward + Adam"].append(t2 - t1)
        parts["soft update"].append(t3 - t2)
    return {k: statistics.median(v) * 1e3 for k, v in parts.items()}


def profile_plain_parts(impl: PlainUpdate, td: TensorDict, n: int = 50) -> dict[str, float]:
    parts = {"loss forward": [], "backward + Adam": [], "soft update": []}
    o, g, a = td["observation"], td["desired_goal"], td["action"]
    o2, g2 = td["next", "observation"], td["next", "desired_goal"]
    r, term = td["next", "reward"], td["next", "terminated"]
    for _ in range(n):
        t0 = time.perf_counter()
        with torch.no_grad():
            q2 = impl.target_critic(o2, g2, impl.target_actor(o2, g2))
            y = (r + GAMMA * (~term).float() * q2).clamp(impl.low, 0.0)
        loss_value = (impl.critic(o, g, a) - y).pow(2).mean()
        pi = impl.actor(o, g)
        for p in impl.critic_params:
            p.requires_grad_(False)
        loss_actor = -impl.critic(o, g, pi).mean() + ACTION_L2 * pi.pow(2).mean()
        for p in impl.critic_params:
            p.requires_grad_(True)
        t1 = time.perf_counter()
        impl.opt_actor.zero_grad(set_to_none=True)
        impl.opt_critic.zero_grad(set_to_none=True)
        (loss_actor + loss_value).backward()
        impl.opt_actor.step()
        impl.opt_critic.step()
        t2 = time.perf_counter()
        with torch.no_grad():
            torch._foreach_lerp_(impl.targets, impl.online, TAU)
        t3 = time.perf_counter()
        parts["loss forward"].append(t1 - t0)
        parts["backward + Adam"].append(t2 - t1)
        parts["soft update"].append(t3 - t2)
    return {k: statistics.median(v) * 1e3 for k, v in parts.items()}


def adam_step_ms(blocks: int = 5, steps: int = 200) -> dict[str, float]:
    """Median ms of one Adam step over both nets' parameters: per-tensor loop, foreach, fused."""
    actor, critic, _ = make_ddpg_actor_critic(OBS, GOAL, ACT)
    params = [*actor.parameters(), *critic.parameters()]
    for p in params:
        p.grad = torch.randn_like(p)
    kinds = {"per-tensor (CPU default)": {"foreach": False}, "foreach": {"foreach": True}, "fused": {"fused": True}}
    opts = {
        name: torch.optim.Adam([p.detach().clone().requires_grad_() for p in params], lr=LR, **kw)
        for name, kw in kinds.items()
    }
    for opt in opts.values():
        for p, q in zip(opt.param_groups[0]["params"], params):
            p.grad = q.grad
        opt.step()
    times = {name: [] for name in opts}
    for _ in range(blocks):
        for name, opt in opts.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                opt.step()
            times[name].append((time.perf_counter() - t0) / steps * 1e3)
    return {name: statistics.median(v) for name, v in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--blocks", type=int, default=7, help="timed blocks per implementation")
    parser.add_argument("--updates", type=int, default=30, help="updates per block")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=None, help="write a Markdown table here")
    args = parser.parse_args()
    warnings.filterwarnings("ignore", category=UserWarning)

    td = make_batch(device=args.device)
    load_before = os.getloadavg()
    rows, parts_rows = [], []
    for threads in args.threads:
        torch.set_num_threads(threads)
        impls = {
            "HERDDPGLoss (torchrl)": TorchRLUpdate(args.device),
            "HERDDPGLoss + SoftUpdate": TorchRLUpdate(args.device, SoftUpdate),
            "plain PyTorch": PlainUpdate(args.device),
        }
        for impl in impls.values():
            time_block(impl, td, 20)  # warm-up
        times = {name: [] for name in impls}
        for _ in range(args.blocks):
            for name, impl in impls.items():
                times[name].append(time_block(impl, td, args.updates))
        med = {name: statistics.median(v) for name, v in times.items()}
        ratio = med["HERDDPGLoss (torchrl)"] / med["plain PyTorch"]
        rows.append(
            (threads, med["HERDDPGLoss (torchrl)"], med["HERDDPGLoss + SoftUpdate"], med["plain PyTorch"], ratio)
        )
        parts_rows.append(
            (
                threads,
                profile_parts(impls["HERDDPGLoss (torchrl)"], td),
                profile_plain_parts(impls["plain PyTorch"], td),
            )
        )
        print(
            f"threads={threads}: torchrl {med['HERDDPGLoss (torchrl)']:.2f} ms "
            f"(stock SoftUpdate {med['HERDDPGLoss + SoftUpdate']:.2f} ms), "
            f"plain {med['plain PyTorch']:.2f} ms, ratio {ratio:.2f}"
        )

    lines = [
        "# One DDPG+HER update: `HERDDPGLoss` vs plain PyTorch",
        "",
        f"Command: `python benchmarks/bench_ddpg_update.py --threads {' '.join(map(str, args.threads))} "
        f"--blocks {args.blocks} --updates {args.updates}`",
        "",
        f"Machine: {platform.machine()}, {torch.get_num_interop_threads()} interop threads, "
        f"device {args.device}; torch {torch.__version__}, torchrl {torchrl.__version__}, "
        f"tensordict {tensordict.__version__}; seed 0.",
        "",
        f"Update: batch {BATCH}, 3 x 256 ReLU actor (tanh) and critic with the normaliser inside, "
        f"obs {OBS}, goal {GOAL}, action {ACT}, Adam lr {LR} on both nets (fused={FUSED} on both sides), target clipping, "
        f"action L2 {ACTION_L2}, soft update tau {TAU} (polyak 0.95). Medians over {args.blocks} "
        f"interleaved blocks of {args.updates} updates.",
        "",
        f"Load average (1/5/15 min) before: {'/'.join(f'{x:.2f}' for x in load_before)}, after: "
        f"{'/'.join(f'{x:.2f}' for x in os.getloadavg())} on {os.cpu_count()} cores. A load above "
        "the core count means other processes shared the CPU: absolute times are inflated and "
        "only the ratios measured in the same run are meaningful (2-thread rows under load are not).",
        "",
        "`HERDDPGLoss` uses this package's actor/critic and `ForeachSoftUpdate`; the second column "
        "swaps in torchrl's stock `SoftUpdate` (same maths).",
        "",
        "| torch threads | HERDDPGLoss + ForeachSoftUpdate (ms) | HERDDPGLoss + SoftUpdate (ms) "
        "| plain PyTorch (ms) | ratio ours/plain | ratio stock/plain |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [f"| {t} | {a:.2f} | {s:.2f} | {b:.2f} | {r:.2f} | {s / b:.2f} |" for t, a, s, b, r in rows]
    torch.set_num_threads(1)
    adam = adam_step_ms()
    lines += ["", "One Adam step over both nets (1 thread, medians of 5 interleaved blocks of 200 steps):", ""]
    lines += ["| Adam implementation | ms per step |", "|---|---:|"]
    lines += [f"| {name} | {ms:.2f} |" for name, ms in adam.items()]
    lines += [
        "",
        "Where the time goes (median ms of each part, same run):",
        "",
        "| torch threads | part | HERDDPGLoss | plain |",
        "|---:|---|---:|---:|",
    ]
    for t, ours, plain in parts_rows:
        lines += [f"| {t} | {k} | {ours[k]:.2f} | {plain[k]:.2f} |" for k in ours]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)


if __name__ == "__main__":
    main()
