"""What a trained Fetch policy does with the object: distances, contact, and the critic's view.

Loads a run's ``checkpoint.pt``, plays deterministic test episodes on a batched env (the
task's own goals) and prints: the mean gripper-object distance at the start, its minimum
over the episode and at the end (next to a random policy on the same episodes), how often
the object moved >= 1 cm, the success rate, and the critic's Q at the first state for the
env's goal and for the goal "the object stays where it is".

Usage::

    python recipes/inspect_policy.py benchmarks/runs/push-standard/FetchPush-her-seed0 --episodes 20 --seed 123
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

if __package__ in (None, ""):
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from recipes.config import saved_config
from recipes.train import make_networks
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.fetch import make_fetch_env


def gripper_object_distance(rollout) -> torch.Tensor:
    # Fetch observations start with the gripper position (3) and the object position (3)
    return (rollout["observation"][..., :3] - rollout["observation"][..., 3:6]).norm(dim=-1)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.run / "checkpoint.pt")
    cfg = ckpt["config"]
    env = make_fetch_env(cfg["task"], goal_distribution=cfg["goal_distribution"], num_envs=args.episodes)
    # the run's own networks: its normaliser clip shapes what the actor sees
    actor, critic, _ = make_networks(saved_config(cfg), env)
    actor.load_state_dict(ckpt["actor"])
    critic.load_state_dict(ckpt["critic"])

    env.set_seed(args.seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        trained = env.rollout(50, actor, break_when_any_done=False)
    env.set_seed(args.seed)
    random = env.rollout(50, break_when_any_done=False)
    d, d_rand = gripper_object_distance(trained), gripper_object_distance(random)
    moved = (trained["next", "achieved_goal"][:, -1] - trained["achieved_goal"][:, 0]).norm(dim=-1) > 0.01
    first = trained[:, 0].clone()
    stay = first.clone().set("desired_goal", first["achieved_goal"])
    with torch.no_grad():
        q_env = critic(actor(first))["state_action_value"].mean().item()
        q_stay = critic(actor(stay))["state_action_value"].mean().item()
    print(f"run {args.run} (cycle {ckpt['cycle']}), {args.episodes} episodes, seed {args.seed}")
    print(f"gripper-object distance (m): start {d[:, 0].mean():.3f}, min {d.min(1).values.mean():.3f}, end {d[:, -1].mean():.3f}")
    print(f"random policy, same episodes: min {d_rand.min(1).values.mean():.3f}, end {d_rand[:, -1].mean():.3f}")
    print(f"object moved >= 1 cm: {moved.float().mean():.2f}; success: {trained['next', 'is_success'][:, -1].mean():.2f}")
    print(f"critic Q at the first state: env goal {q_env:.3f}, goal = object's own position {q_stay:.3f}")


if __name__ == "__main__":
    main()
