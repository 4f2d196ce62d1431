"""Training throughput of the recipe vs stable-baselines3 DDPG + ``HerReplayBuffer``, same run.

Both sides train DDPG + HER ("future" relabelling, 80 % relabelled: ``n_sampled_goal=4``) on
``FetchPush-v4`` with the standard goals, 3 x 256 actor and critic, batch 256, one torch
thread, and the same update ratio: 20 gradient steps after every 50 env steps (0.4 updates
per env step). Each side runs in its own fresh subprocess, one after the other (never in
parallel), interleaved ``ours, sb3, ours, sb3, ...``; the figures are medians over the
repeats, and the ratio is also given per back-to-back pair.

Only the steady-state training phase is timed (env steps + buffer writes + updates; no test
rollouts, no random-action warm-up, no checkpointing):

- **ours**: ``recipes/train.py`` with ``warmup_steps`` random steps, then ``1 + measure``
  cycles of ``episodes`` episodes; the first cycle (the buffer still filling, first Adam
  steps) is discarded and the rate is the measured cycles' env steps over their
  ``train_time_s``. ``test_rollouts=1`` (its time is outside ``train_time_s`` anyway).
- **sb3**: ``DDPG("MultiInputPolicy", ...)`` with ``learning_starts=warmup_steps``,
  ``train_freq=(50, "step")``, ``gradient_steps=20``, ``NormalActionNoise(0, 0.2)``; a
  callback reads the clock at the start of each rollout, so the window from env step
  ``warmup_steps + episodes * 50`` to ``warmup_steps + (1 + measure) * episodes * 50`` holds
  exactly the same env steps and gradient steps as the recipe's measured cycles.

``--envs N`` runs both sides under the workers-equivalent protocol (``recipes/config.py``,
``WORKERS``): N episodes side by side (ours: one batched env; SB3: ``DummyVecEnv`` with
``n_envs=N``), then ``--updates`` gradient steps of batch N x 256 per round of N x 50 env
steps, so the samples per env step stay those of N = 1. ``--collection async`` plays our
next round in a process of its own while the learner updates (``collection=async``: the
second core works; SB3 has no such mode and stays on one).

After the main pairs, ``--collect-pairs`` pairs run the same protocol with 0 updates
(collection, exploration and buffer writes alone), which splits each side's time into
collection and updates.

Usage::

    python benchmarks/bench_sb3_throughput.py                 # 2 pairs of 25-episode cycles; prints the Markdown for benchmarks/studies/performance.md
    python benchmarks/bench_sb3_throughput.py --repeats 3 --no-write
    python benchmarks/bench_sb3_throughput.py --collection async          # collection beside the updates
    python benchmarks/bench_sb3_throughput.py --envs 8 --episodes 48      # the workers protocol, n_envs=8

Needs the optional extra ``pip install -e .[sb3]``. ``--sb3-python`` runs the SB3 side with
another interpreter (a separate venv), should SB3 ever need a different torch or gymnasium.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EPISODE_LENGTH = 50
TASK = "FetchPush"
RESULT_TAG = "RESULT "


# --------------------------------------------------------------------------- workers
def run_ours(args: argparse.Namespace) -> dict:
    """Trains the recipe in this process; returns the steady-state env steps per second."""
    import torch

    from recipes.config import parse_config
    from recipes.train import train

    torch.set_num_threads(1)
    cycle_steps = args.episodes * EPISODE_LENGTH
    with tempfile.TemporaryDirectory() as out:
        cfg = parse_config(
            [
                f"task={TASK}",
                "goal_distribution=standard",
                "algo=her",
                f"seed={args.seed}",
                f"cycles={1 + args.measure}",
                f"episodes_per_cycle={args.episodes}",
                f"updates_per_episode={args.updates}",
                f"batch_size={256 * args.envs}",
                "hidden_size=256",
                f"num_envs={args.envs}",
                f"collection={args.collection[0]}",
                f"warmup_steps={args.warmup_steps}",
                "test_rollouts=1",
                f"buffer_size={args.buffer_size}",
                "threads=1",
                "progress=false",
                "checkpoint_buffer=false",
                f"out_dir={out}/run",
            ]
        )
        history = train(cfg)["history"]
    measured = history[1:]
    seconds = sum(row["train_time_s"] for row in measured)
    steps = cycle_steps * len(measured)
    return {
        "side": our_side(args.collection[0]),
        "steps": steps,
        "updates": args.updates * args.episodes // args.envs * len(measured),  # updates per round of N episodes
        "seconds": seconds,
        "steps_per_s": steps / seconds,
        "discarded_cycle_s": history[0]["train_time_s"],
        "torch_threads": torch.get_num_threads(),
    }


def run_sb3(args: argparse.Namespace) -> dict:
    """Trains SB3 DDPG + HerReplayBuffer in this process; returns steady-state env steps/s."""
    import gymnasium as gym
    import gymnasium_robotics
    import numpy as np
    import torch
    from stable_baselines3 import DDPG, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.noise import NormalActionNoise

    torch.set_num_threads(1)
    gym.register_envs(gymnasium_robotics)
    from stable_baselines3.common.env_util import make_vec_env

    cycle_steps = args.episodes * EPISODE_LENGTH
    round_steps = args.envs * EPISODE_LENGTH  # a rollout: 50 steps of each of the N envs
    start_step = args.warmup_steps + cycle_steps
    end_step = start_step + args.measure * cycle_steps
    if args.warmup_steps % round_steps:
        raise ValueError(
            f"--warmup-steps must be a multiple of {round_steps} (--envs x {EPISODE_LENGTH}), got {args.warmup_steps}."
        )

    class RolloutClock(BaseCallback):
        """Reads the clock when a rollout starts at the window's first and last env step."""

        def __init__(self) -> None:
            super().__init__()
            self.marks: dict[int, float] = {}

        def _on_rollout_start(self) -> None:
            if self.num_timesteps in (start_step, end_step):
                self.marks[self.num_timesteps] = time.perf_counter()

        def _on_step(self) -> bool:
            return True

    # TimeLimit 50: episodes end by truncation, as in the recipe; N copies step one after the
    # other in this process, as the recipe's batched env does
    env = make_vec_env(f"{TASK}-v4", n_envs=args.envs, seed=args.seed)
    action_dim = env.action_space.shape[0]
    model = DDPG(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
        policy_kwargs={"net_arch": [256, 256, 256]},
        buffer_size=args.buffer_size,
        batch_size=256 * args.envs,
        learning_rate=1e-3,
        gamma=0.98,
        tau=0.05,
        learning_starts=args.warmup_steps,
        train_freq=(EPISODE_LENGTH, "step"),
        gradient_steps=args.updates,
        action_noise=NormalActionNoise(np.zeros(action_dim), 0.2 * np.ones(action_dim)),
        device="cpu",
        seed=args.seed,
        verbose=0,
    )
    clock = RolloutClock()
    # one more rollout so that the rollout starting at end_step (after the last timed
    # training) is reached and its clock mark taken
    model.learn(total_timesteps=end_step + round_steps, callback=clock)
    env.close()
    if set(clock.marks) != {start_step, end_step}:
        raise RuntimeError(f"SB3 rollouts did not start at steps {start_step} and {end_step}: {sorted(clock.marks)}.")
    seconds = clock.marks[end_step] - clock.marks[start_step]
    steps = end_step - start_step
    return {
        "side": "sb3",
        "steps": steps,
        "updates": steps // round_steps * args.updates,
        "seconds": seconds,
        "steps_per_s": steps / seconds,
        "torch_threads": torch.get_num_threads(),
    }


# --------------------------------------------------------------------------- driver
def versions(python: str) -> dict:
    code = (
        "import json, importlib.metadata as m\n"
        "out = {}\n"
        "for p in ('torch', 'torchrl', 'tensordict', 'stable-baselines3', 'gymnasium', 'gymnasium-robotics', 'mujoco', 'numpy'):\n"
        "    try: out[p] = m.version(p)\n"
        "    except m.PackageNotFoundError: out[p] = 'absent'\n"
        "print(json.dumps(out))\n"
    )
    return json.loads(subprocess.run([python, "-c", code], check=True, capture_output=True, text=True).stdout)


def worker_cmd(python: str, side: str, args: argparse.Namespace) -> list[str]:
    return [
        python,
        str(Path(__file__).resolve()),
        "--worker",
        side,
        "--warmup-steps",
        str(args.warmup_steps),
        "--episodes",
        str(args.episodes),
        "--measure",
        str(args.measure),
        "--updates",
        str(args.updates),
        "--buffer-size",
        str(args.buffer_size),
        "--seed",
        str(args.seed),
        "--envs",
        str(args.envs),
        "--collection",
        args.collection[0],
    ]


def run_worker(python: str, side: str, args: argparse.Namespace) -> dict:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    proc = subprocess.run(worker_cmd(python, side, args), cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{side} worker failed (exit {proc.returncode}):\n{proc.stderr[-4000:]}")
    lines = [line for line in proc.stdout.splitlines() if line.startswith(RESULT_TAG)]
    if not lines:
        raise RuntimeError(f"{side} worker printed no result:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    result = json.loads(lines[-1][len(RESULT_TAG) :])
    result["wall_s"] = time.perf_counter() - t0
    return result


def load() -> str:
    return "/".join(f"{x:.2f}" for x in os.getloadavg())


def our_side(collection: str) -> str:
    return "ours" if collection == "sync" else f"ours, {collection}"


def rates(runs, side: str) -> list[float]:
    return [r["steps_per_s"] for r in runs if r["side"] == side]


def render(args, runs, ver, load_before, load_after, started, command, collect_runs=()) -> str:
    """The Markdown report: protocol, medians, the ratios, the target verdict, every run."""
    sb3 = rates(runs, "sb3")
    med_sb3 = statistics.median(sb3)
    ours = {our_side(c): rates(runs, our_side(c)) for c in args.collection}
    med_ours = {side: statistics.median(r) for side, r in ours.items()}
    best = max(med_ours, key=med_ours.get)
    ratio = med_ours[best] / med_sb3
    met = "met" if ratio >= 1.5 else "NOT met"
    round_steps = args.envs * EPISODE_LENGTH
    cycle_steps = args.episodes * EPISODE_LENGTH
    lines = [
        "# Training throughput: recipe vs stable-baselines3 DDPG + HerReplayBuffer",
        "",
        f"Command: `{command}`",
        "",
        f"Run of {started}. Machine: {platform.machine()}, {os.cpu_count()} CPU cores, no GPU; "
        f"1 torch thread on each side (`torch.set_num_threads(1)`, `OMP_NUM_THREADS=1`); seed {args.seed}.",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in ver.items()) + ".",
        "",
        f"Load average (1/5/15 min) before: {load_before}, after: {load_after} on {os.cpu_count()} cores. "
        "Absolute rates depend on what else runs on the cores (see the load); the ratio of the "
        "two sides measured back to back in this run is what counts.",
        "",
        f"Protocol: FetchPush-v4, standard goals; DDPG + HER future (80 % relabelled, SB3 "
        f"`n_sampled_goal=4`), 3 x 256 actor and critic, {args.envs} env(s) side by side, batch {256 * args.envs}, "
        f"{args.updates} updates after every {round_steps} env steps "
        f"({args.updates / round_steps:.2f} updates per env step), collection {' and '.join(args.collection)} "
        f"(ours), buffer "
        f"{args.buffer_size}. Each side: {args.warmup_steps} random-action steps, then {cycle_steps} "
        f"training steps discarded (steady-state warm-up), then {args.measure * cycle_steps} timed training "
        f"steps ({args.measure * args.episodes // args.envs * args.updates} updates). Timed = env steps + buffer writes + "
        "updates; no test rollouts, no warm-up, no checkpointing. Ours: `recipes/train.py` "
        "(`train_time_s` of the cycles after the first; collector + `HERExploration` + HER buffer + "
        "`HERDDPGLoss`). SB3: `DDPG('MultiInputPolicy', replay_buffer_class=HerReplayBuffer, "
        f"n_envs={args.envs}, batch_size={256 * args.envs}, "
        f"train_freq=(50, 'step'), gradient_steps={args.updates}, learning_starts={args.warmup_steps}, "
        "action_noise=NormalActionNoise(0, 0.2), net_arch=[256, 256, 256], tau=0.05, gamma=0.98)`, "
        "timed by a callback at rollout starts. Each run is a fresh subprocess; runs are one after the "
        f"other, interleaved ours, sb3, ours, sb3, ... ({args.repeats} pairs); medians.",
        "",
        "| side | env steps/s (median) | runs (env steps/s) | ratio ours/SB3 |",
        "|---|---:|---|---:|",
        *(
            f"| {side} (recipe) | {med_ours[side]:.1f} | {', '.join(f'{x:.1f}' for x in r)} | **{med_ours[side] / med_sb3:.2f}** |"
            for side, r in ours.items()
        ),
        f"| SB3 DDPG + HerReplayBuffer | {med_sb3:.1f} | {', '.join(f'{x:.1f}' for x in sb3)} | 1.00 |",
        "",
        *(
            f"Per back-to-back pair, ratio {side}/SB3: "
            + ", ".join(f"{o / b:.2f}" for o, b in zip(r, sb3))
            + f" (median {statistics.median([o / b for o, b in zip(r, sb3)]):.2f})."
            for side, r in ours.items()
        ),
        "",
        f"Target ≥ 1.5x env steps/s: **{met}** ({ratio:.2f}x, {best}).",
        "",
    ]
    if collect_runs:
        # the 0-update pairs run the first of the collections asked for
        first = our_side(args.collection[0])
        c_ours = rates(collect_runs, first)
        c_sb3 = rates(collect_runs, "sb3")
        per_update = lambda rate, rate0: (1 / rate - 1 / rate0) * round_steps / args.updates * 1e3
        lines += [
            "Decomposition (same run, after the main pairs): the same protocol with **0 updates** "
            "(collection + exploration + buffer writes only), and the update cost it implies "
            f"((1/rate - 1/rate_0 updates) x {round_steps}/{args.updates}, medians):",
            "",
            "| side | env steps/s, 0 updates (median) | runs | implied ms per update (incl. sampling) |",
            "|---|---:|---|---:|",
            f"| {first} (recipe) | {statistics.median(c_ours):.1f} | {', '.join(f'{x:.1f}' for x in c_ours)} | "
            f"{per_update(med_ours[first], statistics.median(c_ours)):.1f} |",
            f"| SB3 | {statistics.median(c_sb3):.1f} | {', '.join(f'{x:.1f}' for x in c_sb3)} | "
            f"{per_update(med_sb3, statistics.median(c_sb3)):.1f} |",
            "",
            f"Ratio ours/SB3 with 0 updates: {statistics.median(c_ours) / statistics.median(c_sb3):.2f}.",
            "",
        ]
    lines += [
        "All runs in order:",
        "",
        "| # | side | timed env steps | updates | timed (s) | env steps/s | process wall (s) |",
        "|---:|---|---:|---:|---:|---:|---:|",
    ]
    for i, r in enumerate(list(runs) + list(collect_runs), 1):
        lines.append(
            f"| {i} | {r['side']}{' (0 updates)' if r['updates'] == 0 else ''} | {r['steps']} | {r['updates']} | {r['seconds']:.2f} | {r['steps_per_s']:.1f} | {r['wall_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=2, help="pairs (ours, sb3) to run, interleaved")
    parser.add_argument("--warmup-steps", type=int, default=2500, help="random-action steps before any update")
    parser.add_argument("--episodes", type=int, default=25, help="episodes per cycle (the first cycle is discarded)")
    parser.add_argument("--measure", type=int, default=1, help="timed cycles after the discarded one")
    parser.add_argument("--updates", type=int, default=20, help="gradient steps after every 50 env steps")
    parser.add_argument(
        "--collect-pairs",
        type=int,
        default=2,
        help="extra pairs with 0 updates (collection overhead alone), run after the main pairs; 0 = none",
    )
    parser.add_argument("--buffer-size", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--envs",
        type=int,
        default=1,
        help="N envs side by side per round, updates of batch N x 256 (the workers protocol); both sides",
    )
    parser.add_argument(
        "--collection",
        nargs="+",
        default=["sync"],
        choices=("sync", "async"),
        help="ours only: async plays the next round in its own process while the learner updates; "
        "several values run one 'ours' side each, interleaved with SB3",
    )
    parser.add_argument("--sb3-python", default=sys.executable, help="interpreter for the SB3 side")
    parser.add_argument(
        "--out",
        default="/tmp/results_sb3.md",
        help="where the Markdown report goes (paste it into benchmarks/studies/performance.md)",
    )
    parser.add_argument("--no-write", action="store_true", help="print the table only")
    parser.add_argument("--worker", choices=("ours", "sb3"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.repeats < 1 or args.measure < 1 or args.episodes < 1 or args.updates < 0 or args.envs < 1:
        raise ValueError("--repeats, --measure, --episodes and --envs must be positive, --updates non-negative.")
    if args.episodes % args.envs:
        raise ValueError(
            f"--episodes ({args.episodes}) must be a multiple of --envs ({args.envs}): a round plays one episode per env."
        )
    if not args.worker and args.updates == 0:
        raise ValueError("--updates must be positive for the comparison (--collect-pairs measures 0 updates).")

    if args.worker:
        result = (run_ours if args.worker == "ours" else run_sb3)(args)
        print(RESULT_TAG + json.dumps(result), flush=True)
        return

    command = "python benchmarks/bench_sb3_throughput.py" + "".join(f" {a}" for a in sys.argv[1:])
    started = datetime.now().strftime("%Y-%m-%d %H:%M")
    ver = versions(sys.executable)
    if args.sb3_python != sys.executable:
        ver_sb3 = versions(args.sb3_python)
        ver["stable-baselines3"] = ver_sb3["stable-baselines3"] + f" (in {args.sb3_python}, torch {ver_sb3['torch']})"
    load_before = load()

    def interleaved(run_args, pairs: int, label: str) -> list:
        """ours, sb3, ours, sb3, ...: each side in a fresh subprocess, one after the other."""
        results = []
        for i in range(pairs):
            sides = [("ours", sys.executable, [c]) for c in run_args.collection] + [("sb3", args.sb3_python, ["sync"])]
            for side, python, collection in sides:
                result = run_worker(python, side, argparse.Namespace(**{**vars(run_args), "collection": collection}))
                results.append(result)
                print(
                    f"[{label}{i + 1}/{pairs}] {result['side']}: {result['steps_per_s']:.1f} env steps/s "
                    f"({result['steps']} steps in {result['seconds']:.2f} s; load {load()})",
                    flush=True,
                )
        return results

    runs = interleaved(args, args.repeats, "")
    collect_runs = interleaved(
        argparse.Namespace(**{**vars(args), "updates": 0, "collection": args.collection[:1]}),
        args.collect_pairs,
        "0 updates ",
    )
    load_after = load()
    text = render(args, runs, ver, load_before, load_after, started, command, collect_runs)
    print(text)
    if not args.no_write:
        Path(args.out).write_text(text)


if __name__ == "__main__":
    main()
