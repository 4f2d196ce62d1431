"""Does ``torch.compile`` or bf16 speed up the DDPG+HER update on this CPU?

The same maths as ``bench_ddpg_update.py``'s plain PyTorch update (target critic and actor,
clipped TD target, critic loss, actor loss with the action penalty, one backward, fused Adam on
both nets, polyak 0.95), written as one function of tensors. ``eager`` runs it as is,
``compiled`` runs ``torch.compile`` of its forward part (losses; backward and Adam stay eager, as
TorchRL's sota recipes compile their loss), alternated in blocks of 10 updates in one process;
medians over the blocks. Here the actor loss also sends gradients into the critic on both sides
(they are zeroed before the next update), so both do the same work. Then one bf16 matmul of the
first hidden layer's shape against fp32: the question is whether the CPU has bf16 units.

``--torchrl`` adds the recipe's own update (``HERDDPGLoss`` + ``ForeachSoftUpdate``,
``bench_ddpg_update.TorchRLUpdate``) eager against ``torch.compile(loss)``.

Usage::

    python benchmarks/bench_compile_update.py --batch 256 2048
    python benchmarks/bench_compile_update.py --batch 2048 --torchrl
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import bench_ddpg_update as ddpg  # noqa: E402  (the shapes, the batch and the plain networks)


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


def torchrl_update_ms(td, blocks: int) -> tuple[float, float, float]:
    """``(eager ms, compiled-loss ms, compile s)`` of the recipe's update."""
    eager, compiled = ddpg.TorchRLUpdate(), ddpg.TorchRLUpdate()
    loss = torch.compile(compiled.loss)

    def compiled_update(batch):
        out = loss(batch)
        compiled.opt_actor.zero_grad(set_to_none=True)
        compiled.opt_critic.zero_grad(set_to_none=True)
        (out["loss_actor"] + out["loss_value"]).backward()
        compiled.opt_actor.step()
        compiled.opt_critic.step()
        compiled.updater.step()

    t0 = time.perf_counter()
    compiled_update(td), compiled_update(td)
    compile_s = time.perf_counter() - t0
    times = {eager: [], compiled_update: []}
    for _ in range(blocks):
        for update in times:
            t0 = time.perf_counter()
            for _ in range(10):
                update(td)
            times[update].append((time.perf_counter() - t0) / 10 * 1e3)
    return statistics.median(times[eager]), statistics.median(times[compiled_update]), compile_s


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 2048])
    parser.add_argument("--blocks", type=int, default=8)
    parser.add_argument("--torchrl", action="store_true", help="also the recipe's HERDDPGLoss update, eager vs compiled loss")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, CPU capability {torch.backends.cpu.get_cpu_capability()}, 1 thread, "
          f"1-min load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| batch | eager ms | compiled ms | eager / compiled | compile time |")
    print("|---|---|---|---|---|")
    for batch in args.batch:
        td = ddpg.make_batch(batch)
        tensors = [td[k] for k in ("observation", "desired_goal", "action")] + [
            td["next", k] for k in ("observation", "desired_goal", "reward", "terminated")]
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
            e, c, compile_s = torchrl_update_ms(td, args.blocks)
            print(f"| {batch}, HERDDPGLoss | {e:.1f} | {c:.1f} | {e / c:.2f} | {compile_s:.0f} s |", flush=True)
    x, w = torch.randn(2048, 256), torch.randn(256, 256)
    rates = {}
    for dtype in (torch.float32, torch.bfloat16):
        xd, wd = x.to(dtype), w.to(dtype)
        xd @ wd
        t0 = time.perf_counter()
        for _ in range(3):
            xd @ wd
        rates[dtype] = (time.perf_counter() - t0) / 3 * 1e3
    print(f"\none [2048, 256] x [256, 256] matmul: fp32 {rates[torch.float32]:.2f} ms, bf16 {rates[torch.bfloat16]:.1f} ms "
          f"({rates[torch.bfloat16] / rates[torch.float32]:.0f}x slower)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
