"""What a stable-baselines3 SAC / TQC + HER gradient step costs here, against the recipe's SAC update.

The peer that #40 asks for is rl-baselines3-zoo's FetchPush entry: sb3-contrib's TQC with
``HerReplayBuffer`` (``future``, 4 sampled goals), batch 2048, 3 x 512 networks, 2 critics of
25 quantiles, gamma 0.95, tau 0.05, Adam 1e-3, the automatic entropy coefficient, the zoo's
``TimeFeatureWrapper``, and one gradient step per env step. Before a learning run is queued,
this times what one of its gradient steps costs on this machine, so that the run's length at a
budget can be read off rather than guessed.

Candidates, each a block of ``--steps`` gradient steps with its sampling included, interleaved
block by block, this process's CPU time, one torch thread, medians over ``--blocks``:

- the recipe's update under ``loss=sac`` with the FetchPush preset's sizes (batch 256, 3 x 256,
  ``bench_recipe_update.RecipeUpdate``: ``rb.sample()`` with HER and energy sampling, then the
  update; a soft update per 20);
- SB3's ``SAC`` + ``HerReplayBuffer`` at the recipe's sizes (batch 256, 3 x 256, 2 critics):
  the two libraries at equal work;
- sb3-contrib's ``TQC`` + ``HerReplayBuffer`` at the zoo's FetchPush settings above.

SB3's buffers are filled with random-action FetchPush episodes (``learn`` below
``learning_starts``, so nothing is trained while filling); the recipe's with
``--transitions`` Fetch-like transitions, as ``bench_recipe_update`` does. The table adds the
hours each would need for 200k gradient steps (the recipe's 80-cycle FetchPush budget of 200k
env steps at the zoo's one step per env step) and for the zoo's own 1e6.

Usage::

    python benchmarks/bench_sb3_update.py --blocks 5 --steps 20

Needs stable-baselines3 and sb3-contrib (``pip install -e .[sb3]``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings

import torch

from bench_recipe_update import UPDATES_PER_ROUND, RecipeUpdate, fill, make_config
from recipes.utils import make_replay_buffer
from torchrl_herdt.envs.tasks import get_task

ZOO_TQC = dict(
    batch_size=2048,
    buffer_size=1_000_000,
    gamma=0.95,
    learning_rate=1e-3,
    tau=0.05,
    policy_kwargs=dict(net_arch=[512, 512, 512], n_critics=2),
)


def sb3_settings_of(cfg) -> dict:
    """SB3's SAC at the recipe's sizes (``cfg``: the recipe's ``Config``), with SB3's own tau
    after every gradient step (the recipe's polyak update is once per round, not an SB3 option)."""
    return dict(
        batch_size=cfg.batch_size,
        buffer_size=cfg.buffer_size,
        gamma=cfg.gamma,
        learning_rate=cfg.lr_critic,
        tau=0.05,
        policy_kwargs=dict(net_arch=[cfg.hidden_size] * 3, n_critics=2),
    )


def make_sb3_model(algo: str, settings: dict, *, fill_steps: int, time_feature: bool):
    """An SB3 model with a ``HerReplayBuffer`` holding ``fill_steps`` random-action env steps."""
    import gymnasium as gym
    import gymnasium_robotics
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.env_util import make_vec_env

    gym.register_envs(gymnasium_robotics)
    wrapper = None
    if time_feature:
        from sb3_contrib.common.wrappers import TimeFeatureWrapper

        wrapper = TimeFeatureWrapper
    env = make_vec_env("FetchPush-v4", n_envs=1, seed=0, wrapper_class=wrapper)
    if algo == "tqc":
        from sb3_contrib import TQC as model_class
    else:
        model_class = SAC
    model = model_class(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future"),
        learning_starts=fill_steps + 1,  # learn() below only fills the buffer
        device="cpu",
        seed=0,
        verbose=0,
        **settings,
    )
    model.learn(total_timesteps=fill_steps)
    return model


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--blocks", type=int, default=5, help="interleaved blocks per candidate")
    parser.add_argument("--steps", type=int, default=20, help="gradient steps per block")
    parser.add_argument("--fill-steps", type=int, default=5_000, help="random env steps in each SB3 buffer")
    parser.add_argument("--transitions", type=int, default=20_000, help="transitions in the recipe's buffer")
    args = parser.parse_args(argv)
    if args.steps % UPDATES_PER_ROUND:
        parser.error(
            f"--steps ({args.steps}) must be a multiple of the recipe's {UPDATES_PER_ROUND} updates per round."
        )
    warnings.filterwarnings("ignore")
    torch.set_num_threads(1)
    import sb3_contrib
    import stable_baselines3

    load = os.getloadavg()
    cfg = make_config(256, "sac")
    rb = make_replay_buffer(cfg, get_task(cfg.task), torch.device("cpu"))
    fill(args.transitions, rb)
    recipe = RecipeUpdate(cfg, rb)
    recipe.normalizer.update(rb.storage._storage[: len(rb)])
    sb3_sac = make_sb3_model("sac", sb3_settings_of(cfg), fill_steps=args.fill_steps, time_feature=False)
    zoo_tqc = make_sb3_model("tqc", ZOO_TQC, fill_steps=args.fill_steps, time_feature=True)

    def recipe_block() -> None:
        for _ in range(args.steps // UPDATES_PER_ROUND):
            recipe.round()

    recipe_name = "recipe, loss=sac (batch 256, 3 x 256)"
    candidates = {
        recipe_name: recipe_block,
        "SB3 SAC + HER (batch 256, 3 x 256)": lambda: sb3_sac.train(
            gradient_steps=args.steps, batch_size=sb3_sac.batch_size
        ),
        "sb3-contrib TQC + HER, rl-zoo's FetchPush (batch 2048, 3 x 512)": lambda: zoo_tqc.train(
            gradient_steps=args.steps, batch_size=zoo_tqc.batch_size
        ),
    }
    for block in candidates.values():
        block()  # warm-up: Adam state, first allocations
    times = {name: [] for name in candidates}
    for _ in range(args.blocks):
        for name, block in candidates.items():
            start = time.process_time()
            block()
            times[name].append((time.process_time() - start) / args.steps * 1e3)
    ms = {name: statistics.median(v) for name, v in times.items()}
    base = ms[recipe_name]
    print(
        f"torch {torch.__version__}, stable-baselines3 {stable_baselines3.__version__}, sb3-contrib "
        f"{sb3_contrib.__version__}; 1 thread, CPU time, medians of {args.blocks} interleaved blocks of "
        f"{args.steps} gradient steps; load before {'/'.join(f'{x:.2f}' for x in load)} on {os.cpu_count()} cores\n"
    )
    print("| candidate | ms per gradient step | / the recipe's SAC update | h for 200k steps | h for 1e6 steps |")
    print("|---|---:|---:|---:|---:|")
    for name, value in ms.items():
        print(f"| {name} | {value:.2f} | {value / base:.2f} | {value * 2e5 / 3.6e6:.1f} | {value * 1e6 / 3.6e6:.1f} |")
    print(f"\nload after: {'/'.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
