"""Does ``torch.compile`` or bf16 speed up the DDPG+HER update on this CPU?

The same maths as ``bench_ddpg_update.py``'s plain PyTorch update (target critic and actor,
clipped TD target, critic loss, actor loss with the action penalty, one backward, fused Adam on
both nets, polyak 0.95), written as one function of tensors. ``eager`` runs it as is,
``compiled`` runs ``torch.compile`` of its forward part (losses; backward and Adam stay eager, as
TorchRL's sota recipes compile their loss), alternated in blocks of 10 updates in one process;
medians over the blocks. Here the actor loss also sends gradients into the critic on both sides
(they are zeroed before the next update), so both do the same work. Then one bf16 matmul of the
first hidden layer's shape against fp32: the question is whether the CPU has bf16 units.

``--torchrl`` adds the recipe's own update (``HERDDPGLoss`` and fused Adam,
``bench_ddpg_update.TorchRLUpdate``) eager against ``torch.compile`` of the loss and of the
whole update (loss, backward, optimiser steps).

Usage::

    python benchmarks/bench_compile_update.py --batch 256 2048
    python benchmarks/bench_compile_update.py --batch 256 2048 --torchrl
    python benchmarks/bench_compile_update.py --batch 256 2048 --gemm-share   # what a compiler cannot remove
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

import bench_ddpg_update as ddpg  # the shapes, the batch and the plain networks (a sibling script)
from recipes.utils import make_update as make_recipe_update


def losses(net: ddpg.PlainUpdate, o, g, a, o2, g2, r, term):
    with torch.no_grad():
        q2 = net.target_critic(o2, g2, net.target_actor(o2, g2))
        y = (r + ddpg.GAMMA * (~term).float() * q2).clamp(net.low, 0.0)
    loss_value = (net.critic(o, g, a) - y).pow(2).mean()
    pi = net.actor(o, g)
    loss_actor = -net.critic(o, g, pi).mean() + ddpg.ACTION_L2 * pi.pow(2).mean()
    return loss_actor, loss_value


def make_update(forward):
    net = ddpg.PlainUpdate()

    def update(args):
        loss_actor, loss_value = forward(net, *args)
        net.opt_actor.zero_grad(set_to_none=True)
        net.opt_critic.zero_grad(set_to_none=True)
        (loss_actor + loss_value).backward()
        net.opt_actor.step()
        net.opt_critic.step()
        with torch.no_grad():
            torch._foreach_lerp_(net.targets, net.online, ddpg.TAU)

    return update


def torchrl_update_ms(td, blocks: int) -> dict[str, tuple[float, float]]:
    """``{variant: (ms per update, compile s)}`` of the recipe's update (``HERDDPGLoss`` and the
    two fused Adam steps): ``eager``; ``loss``, ``torch.compile`` of the loss alone; ``update``,
    ``torch.compile`` of loss, backward and both optimiser steps as one function (what
    TorchRL's sota recipes compile). The soft update runs once per round, outside."""
    variants = {}
    for name in ("eager", "loss", "update"):
        net = ddpg.TorchRLUpdate()
        # the recipe's own update: compile=True compiles its loss (after one eager call)
        update = make_recipe_update(net.loss, net.opt_actor, net.opt_critic, compile=name == "loss")
        variants[name] = torch.compile(update) if name == "update" else update
    compile_s = {}
    for name, update in variants.items():
        t0 = time.perf_counter()
        update(td), update(td)
        compile_s[name] = time.perf_counter() - t0
    times = {name: [] for name in variants}
    for _ in range(blocks):
        for name, update in variants.items():
            t0 = time.perf_counter()
            for _ in range(10):
                update(td)
            times[name].append((time.perf_counter() - t0) / 10 * 1e3)
    return {name: (statistics.median(times[name]), compile_s[name]) for name in variants}


def gemm_share(batch: int, updates: int = 20) -> float:
    """The share of the plain eager update's CPU time spent in matrix multiplies (forward and
    backward), from ``torch.profiler``: the part no compiler removes, since compiled code calls
    the same GEMM kernels."""
    from torch.profiler import ProfilerActivity, profile

    td = ddpg.make_batch(batch)
    tensors = [td[k] for k in ("observation", "desired_goal", "action")] + [
        td["next", k] for k in ("observation", "desired_goal", "reward", "terminated")
    ]
    update = make_update(losses)
    for _ in range(3):
        update(tensors)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            update(tensors)
    events = prof.key_averages()
    # self time: each op counted once, however it nests
    total = sum(e.self_cpu_time_total for e in events)
    gemm = sum(e.self_cpu_time_total for e in events if e.key in ("aten::mm", "aten::addmm", "aten::bmm"))
    return gemm / total


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 2048])
    parser.add_argument("--blocks", type=int, default=8)
    parser.add_argument(
        "--torchrl", action="store_true", help="also the recipe's HERDDPGLoss update, eager vs compiled loss"
    )
    parser.add_argument(
        "--gemm-share", action="store_true", help="only the GEMMs' share of the plain eager update (profiler)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(
        f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, 1 thread, "
        f"1-min load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n"
    )
    if args.gemm_share:
        print("| batch | GEMM share of the eager update's CPU time | best compiled / eager if all else vanished |")
        print("|---|---|---|")
        for batch in args.batch:
            share = gemm_share(batch)
            print(f"| {batch} | {share:.2f} | {share:.2f} |", flush=True)
        return 0
    print("| batch | eager ms | compiled ms | eager / compiled | compile time |")
    print("|---|---|---|---|---|")
    for batch in args.batch:
        td = ddpg.make_batch(batch)
        tensors = [td[k] for k in ("observation", "desired_goal", "action")] + [
            td["next", k] for k in ("observation", "desired_goal", "reward", "terminated")
        ]
        eager = make_update(losses)
        compiled = make_update(torch.compile(losses))
        t0 = time.perf_counter()
        compiled(tensors), compiled(tensors)
        compile_s = time.perf_counter() - t0
        times = {"eager": [], "compiled": []}
        for _ in range(args.blocks):
            for name, update in (("eager", eager), ("compiled", compiled)):
                t0 = time.perf_counter()
                for _ in range(10):
                    update(tensors)
                times[name].append((time.perf_counter() - t0) / 10 * 1e3)
        e, c = statistics.median(times["eager"]), statistics.median(times["compiled"])
        print(f"| {batch} | {e:.1f} | {c:.1f} | {e / c:.2f} | {compile_s:.0f} s |", flush=True)
        if args.torchrl:
            ms = torchrl_update_ms(td, args.blocks)
            for name in ("loss", "update"):
                e, c = ms["eager"][0], ms[name][0]
                print(
                    f"| {batch}, HERDDPGLoss, compiled {name} | {e:.1f} | {c:.1f} | {e / c:.2f} | {ms[name][1]:.0f} s |",
                    flush=True,
                )
    x, w = torch.randn(2048, 256), torch.randn(256, 256)
    rates = {}
    for dtype in (torch.float32, torch.bfloat16):
        xd, wd = x.to(dtype), w.to(dtype)
        xd @ wd
        t0 = time.perf_counter()
        for _ in range(3):
            xd @ wd
        rates[dtype] = (time.perf_counter() - t0) / 3 * 1e3
    print(
        f"\none [2048, 256] x [256, 256] matmul: fp32 {rates[torch.float32]:.2f} ms, bf16 {rates[torch.bfloat16]:.1f} ms "
        f"({rates[torch.bfloat16] / rates[torch.float32]:.0f}x slower)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
