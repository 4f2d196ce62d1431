"""Learning curve of stable-baselines3 DDPG or SAC + ``HerReplayBuffer`` under the recipe's protocols.

The peer of the workers protocol with the plain settings in the lever study
(benchmarks/studies/sixty-minute-target.md): the same task and goals, the same number of envs played side by side
(``--n-envs``, 8), the same samples per env step (after every round of one episode per env,
``--gradient-steps`` 20 updates of batch ``--batch-size`` 2048 = 8 x 256, i.e. 102 samples per
env step), 3 x 256 ReLU actor and critic, Adam 1e-3, gamma 0.98, ``future`` relabelling with 80 % relabelled
(``n_sampled_goal=4``), Gaussian action noise 0.2, 10k random warm-up steps, 1M replay.
What is SB3's own, as a user runs it: its target update (``tau=0.05`` after every gradient
step, where the recipe updates once per round with polyak 0.95), no observation
normaliser, no random-action share, no target clip or action penalty.

``--algo sac`` runs SB3's ``SAC`` instead, with its own automatic entropy coefficient and no
action noise (2 critics, the same sizes and samples): the peer of the recipe's ``loss=sac``.
Under the single-worker protocol (``--n-envs 1 --batch-size 256 --episodes-per-cycle 50
--cycles 80``) it is the recipe's ``preset=FetchPush goal_distribution=standard loss=sac`` run.

It writes ``metrics.csv`` in the recipe's format (one row per cycle of ``--episodes-per-cycle``
episodes: ``cycle, env_steps, success_rate, train_success_rate, wall_s``) and a ``config.yaml``
with the recipe's names for the settings the two share (``algo: sb3-ddpg-her``, the SB3 specifics
under ``sb3:``), so ``recipes/sweep.py`` publishes, aggregates and plots it like a recipe run; ``success_rate``
is over ``--test-rollouts`` deterministic test episodes after every ``--test-every``-th cycle
(NaN in between). It saves the model and the replay buffer every ``--save-every-min`` minutes
and at the end; ``--resume`` continues from them, so a run stopped by a wall-clock limit loses
at most that much.

Usage::

    python benchmarks/bench_sb3_learning.py --out benchmarks/runs/sb3/FetchPush-standard-sb3-workers8-seed0 --seed 0
    python benchmarks/bench_sb3_learning.py --out ... --seed 0 --resume     # after an interruption
    python benchmarks/bench_sb3_learning.py --algo sac --n-envs 1 --batch-size 256 --episodes-per-cycle 50 \
        --cycles 80 --out benchmarks/runs/losses/FetchPush-standard-sb3-sac-her-single-seed0 --seed 0

Needs the optional extra ``pip install -e .[sb3]``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import platform
import sys
import time
from pathlib import Path

import yaml

EPISODE_LENGTH = 50
FIELDS = ("cycle", "env_steps", "success_rate", "train_success_rate", "wall_s", "cycle_time_s")


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, required=True, help="run folder (metrics.csv, config.json, model)")
    parser.add_argument("--task", default="FetchPush-v4")
    parser.add_argument("--algo", choices=("ddpg", "sac"), default="ddpg", help="SB3's DDPG or SAC")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-envs", type=int, default=8)
    parser.add_argument("--batch-size", type=int, default=2048)
    parser.add_argument("--gradient-steps", type=int, default=20, help="updates after every round of n_envs episodes")
    parser.add_argument("--episodes-per-cycle", type=int, default=48)
    parser.add_argument(
        "--cycles", type=int, default=210, help="210 x 48 episodes x 50 steps + 10k warm-up = 514k env steps"
    )
    parser.add_argument("--warmup-steps", type=int, default=10_000)
    parser.add_argument("--test-rollouts", type=int, default=100)
    parser.add_argument("--test-every", type=int, default=5)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--save-every-min", type=float, default=10.0)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)
    if args.episodes_per_cycle % args.n_envs:
        parser.error(
            f"--episodes-per-cycle ({args.episodes_per_cycle}) must be a multiple of --n-envs ({args.n_envs})."
        )
    if args.warmup_steps % (args.n_envs * EPISODE_LENGTH):
        parser.error(
            f"--warmup-steps must be a multiple of n_envs x {EPISODE_LENGTH} = {args.n_envs * EPISODE_LENGTH}."
        )
    return args


def sweep_config(args: argparse.Namespace, config: dict) -> dict:
    """The run's settings under the recipe's names (what ``recipes/sweep.py`` reads), the rest
    of SB3's under ``sb3``."""
    shared = {
        "task": args.task.removesuffix("-v4"),
        "goal_distribution": "standard",
        "algo": config["algo"],
        "seed": args.seed,
        "num_envs": args.n_envs,
        "batch_size": args.batch_size,
        "updates_per_episode": args.gradient_steps,
        "episodes_per_cycle": args.episodes_per_cycle,
        "cycles": args.cycles,
        "warmup_steps": args.warmup_steps,
        "test_rollouts": args.test_rollouts,
        "test_every": args.test_every,
        "threads": args.threads,
    }
    keys = ("tau", "gamma", "learning_rate", "net_arch", "n_sampled_goal", "action_noise", "ent_coef")
    sb3 = {k: config[k] for k in keys if k in config}
    sb3["versions"] = {k: str(v) for k, v in config["versions"].items()}  # torch's is a str subclass yaml refuses
    return {**shared, "sb3": sb3}


def main(argv=None) -> int:
    args = parse_args(argv)
    import gymnasium as gym
    import gymnasium_robotics
    import numpy as np
    import stable_baselines3
    import torch
    from stable_baselines3 import DDPG, SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise

    torch.set_num_threads(args.threads)
    gym.register_envs(gymnasium_robotics)
    model_class = DDPG if args.algo == "ddpg" else SAC
    out: Path = args.out
    model_path, buffer_path, metrics_path = out / "model.zip", out / "replay_buffer.pkl", out / "metrics.csv"
    if args.resume and not model_path.exists():
        print(f"error: --resume but {model_path} does not exist.", file=sys.stderr)
        return 2
    if not args.resume and metrics_path.exists():
        print(
            f"error: {metrics_path} exists; pass --resume to continue that run or choose another --out.",
            file=sys.stderr,
        )
        return 2
    out.mkdir(parents=True, exist_ok=True)
    config = {
        **{k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items() if k != "resume"},
        "algo": f"sb3-{args.algo}-her",
        "goal_distribution": "standard",
        "tau": 0.05,
        "gamma": 0.98,
        "learning_rate": 1e-3,
        "net_arch": [256, 256, 256],
        "n_sampled_goal": 4,
        # DDPG explores with Gaussian action noise, SAC with its own policy's entropy
        **({"action_noise": 0.2} if args.algo == "ddpg" else {"ent_coef": "auto"}),
        "versions": {
            "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__,
            "python": platform.python_version(),
        },
    }
    (out / "config.json").write_text(json.dumps(config, indent=1) + "\n")
    (out / "config.yaml").write_text(yaml.safe_dump(sweep_config(args, config), sort_keys=False))

    round_steps = args.n_envs * EPISODE_LENGTH
    cycle_steps = args.episodes_per_cycle * EPISODE_LENGTH
    total_steps = args.warmup_steps + args.cycles * cycle_steps
    env = make_vec_env(args.task, n_envs=args.n_envs, seed=args.seed)  # DummyVecEnv: one process, as the recipe
    test_env = gym.make_vec(args.task, num_envs=min(args.test_rollouts, 50), vectorization_mode="sync")

    def test_success(model, cycle: int) -> float:
        successes = []
        seed = 1_000_003 * (args.seed + 1) + 1_000 * cycle  # fresh test goals every test
        while len(successes) < args.test_rollouts:
            obs, _ = test_env.reset(seed=seed)
            seed += test_env.num_envs
            for _ in range(EPISODE_LENGTH):
                action, _ = model.predict(obs, deterministic=True)
                obs, _, _, _, info = test_env.step(action)
            successes.extend(info["is_success"].astype(float).tolist())
        return float(np.mean(successes[: args.test_rollouts]))

    if args.resume:
        model = model_class.load(model_path, env=env, device="cpu")
        model.load_replay_buffer(buffer_path)
        with metrics_path.open() as f:
            rows = [r for r in csv.DictReader(f) if int(r["env_steps"]) <= model.num_timesteps]
        with metrics_path.open("w", newline="") as f:  # drop rows logged after the last save
            writer = csv.DictWriter(f, FIELDS)
            writer.writeheader()
            writer.writerows(rows)
        wall_before = float(rows[-1]["wall_s"]) if rows else 0.0
    else:
        if args.algo == "ddpg":
            noise = NormalActionNoise(np.zeros(4), 0.2 * np.ones(4))
            exploration = {"action_noise": VectorizedActionNoise(noise, args.n_envs)}
        else:
            exploration = {"ent_coef": "auto"}
        model = model_class(
            "MultiInputPolicy",
            env,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
            policy_kwargs={"net_arch": [256, 256, 256]},
            buffer_size=1_000_000,
            batch_size=args.batch_size,
            learning_rate=1e-3,
            gamma=0.98,
            tau=0.05,
            learning_starts=args.warmup_steps,
            train_freq=(EPISODE_LENGTH, "step"),
            gradient_steps=args.gradient_steps,
            **exploration,
            device="cpu",
            seed=args.seed,
            verbose=0,
        )
        with metrics_path.open("w", newline="") as f:
            csv.writer(f).writerow(FIELDS)
        wall_before = 0.0
    if model.num_timesteps >= total_steps:
        print(f"{out}: already complete ({model.num_timesteps} env steps).")
        return 0

    start = time.perf_counter()

    def save(model) -> None:
        model.save(model_path)
        model.save_replay_buffer(buffer_path)

    class CycleLogger(BaseCallback):
        """At the end of every cycle's last round: test (every k-th cycle), log a row, maybe save."""

        def __init__(self) -> None:
            super().__init__()
            self.train_successes: list[float] = []
            self.cycle_start = time.perf_counter()
            self.last_save = time.perf_counter()
            self.pending: int | None = None  # env steps of a cycle whose last round just ended

        def _on_step(self) -> bool:
            for done, info in zip(self.locals["dones"], self.locals["infos"]):
                if done and self.num_timesteps > args.warmup_steps:
                    self.train_successes.append(float(info.get("is_success", 0.0)))
            return True

        def _on_rollout_end(self) -> None:
            steps = self.num_timesteps
            if steps <= args.warmup_steps or (steps - args.warmup_steps) % cycle_steps:
                return
            # the round's updates run after this hook: count the cycle when the next round starts
            self.pending = steps

        def _on_rollout_start(self) -> None:
            steps = self.pending
            if steps is None:
                return
            self.pending = None
            cycle = (steps - args.warmup_steps) // cycle_steps
            tested = cycle % args.test_every == 0 or cycle == args.cycles
            success = test_success(self.model, cycle) if tested else math.nan
            now = time.perf_counter()
            row = [
                cycle,
                steps,
                success,
                float(np.mean(self.train_successes)) if self.train_successes else math.nan,
                round(wall_before + now - start, 1),
                round(now - self.cycle_start, 2),
            ]
            with metrics_path.open("a", newline="") as f:
                csv.writer(f).writerow(row)
            print(
                f"cycle {cycle} steps {steps} success {success:.2f} train {row[3]:.2f} wall {row[4]:.0f}s", flush=True
            )
            self.train_successes, self.cycle_start = [], time.perf_counter()
            if now - self.last_save > 60 * args.save_every_min:
                save(self.model)
                self.last_save = time.perf_counter()

    logger = CycleLogger()
    # one round past the budget, so that the last cycle's updates run and its row is written
    # (SB3 counts total_timesteps from the current step when it continues a run)
    remaining = total_steps + round_steps - (model.num_timesteps if args.resume else 0)
    model.learn(total_timesteps=remaining, callback=logger, reset_num_timesteps=not args.resume)
    save(model)
    env.close()
    test_env.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
