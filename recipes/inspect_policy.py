"""What a trained policy does: its distance to the goal, the object's statistics, the critic's Q.

Loads a run's ``checkpoint.pt``, plays deterministic test episodes on a batched env (the
task's own goals) and prints, next to a random policy on the same episodes: the mean distance
from the achieved goal to the goal at the start, its minimum over the episode and at the end;
the success rate; and the critic's Q at the first state for the env's goal and for the goal
"stay where you start" (the achieved goal at the start). On a task whose achieved goal is an
object's position (``GoalTask.has_object``: Push, Slide, PickAndPlace) also how often the
object moved >= 1 cm and, on the Fetch tasks, the gripper-object distance; a task without an
object (Reach, the point mass, the mazes) has no object statistics.

Every loss the recipe trains (``loss=ddpg|td3|sac``) is inspected with the weights it trained:
the Q is the one HERDT's curriculum reads (``td3`` and ``sac``: the minimum over the Q heads
the loss trains, see :func:`recipes.run_folder.load_trained_networks`), and a SAC actor plays
its deterministic action (the tanh of its Gaussian's location, as the training's tests do),
which the output says.

Usage::

    python recipes/inspect_policy.py benchmarks/runs/push-standard/FetchPush-her-seed0 --episodes 20 --seed 123
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from recipes.config import saved_config
from recipes.run_folder import CHECKPOINT_FILE, load_trained_networks
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.fetch import FETCH_TASKS
from torchrl_herdt.envs.tasks import GoalTask, get_task

#: the object has moved when its position changed by more than this over an episode (m)
MOVED = 0.01


def gripper_object_distance(rollout) -> torch.Tensor:
    """``[*B, T]`` distance between the gripper and the object (Fetch's observation layout)."""
    # Fetch observations start with the gripper position (3) and the object position (3)
    return (rollout["observation"][..., :3] - rollout["observation"][..., 3:6]).norm(dim=-1)


def goal_distance(rollout) -> torch.Tensor:
    """``[*B, T]`` distance from the achieved goal to the desired goal after each step."""
    return (rollout["next", "achieved_goal"] - rollout["next", "desired_goal"]).norm(dim=-1)


def _fetch_layout(task: GoalTask) -> bool:
    """Whether the task's observations start with the gripper's and the object's positions."""
    return task.name in FETCH_TASKS or (task.gym_id or "").startswith("Fetch")


def inspect_policy(run: Path, *, episodes: int = 20, seed: int = 123) -> dict[str, float | int | str]:
    """The statistics :func:`main` prints, by name, for the run folder ``run``.

    Every task has ``goal_distance_{start,min,end}`` and ``random_goal_distance_{min,end}``
    (means over the episodes), ``success``, ``q_env_goal`` and ``q_stay`` (the trained Q, the
    minimum over ``q_heads`` heads), and the run's ``loss`` and ``cycle``; a task with an object
    (``GoalTask.has_object``) also ``object_moved``, and on Fetch the gripper-object distances
    ``gripper_object_{start,min,end}`` and ``random_gripper_object_{min,end}``.

    Args:
        run (Path): a run folder with a ``checkpoint.pt``.

    Keyword Args:
        episodes (int, optional): test episodes, played side by side. Defaults to ``20``.
        seed (int, optional): the env's seed (the trained and the random policy play the same
            episodes). Defaults to ``123``.
    """
    ckpt = load_checkpoint(Path(run) / CHECKPOINT_FILE)
    # the configuration that wrote these weights (the run's config.yaml holds the same loss)
    cfg = saved_config(ckpt["config"])
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution, num_envs=episodes)
    # the run's own networks (its normaliser clip shapes what the actor sees), with the weights
    # its loss trained: TD3's and SAC's Q heads are the loss's copies, not make_networks' modules
    actor, q_value = load_trained_networks(ckpt, env)

    env.set_seed(seed)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        trained = env.rollout(task.episode_length, actor, break_when_any_done=False)
    env.set_seed(seed)
    with torch.random.fork_rng():  # the random actions too: the same seed, the same report
        torch.manual_seed(seed)
        random = env.rollout(task.episode_length, break_when_any_done=False)
    env.close()

    start = (trained["achieved_goal"][:, 0] - trained["desired_goal"][:, 0]).norm(dim=-1)
    d, d_rand = goal_distance(trained), goal_distance(random)
    first = trained[:, 0].clone()
    stay = first.clone().set("desired_goal", first["achieved_goal"])
    q_env, q_stay = q_value(first).mean().item(), q_value(stay).mean().item()
    stats = {
        "cycle": ckpt["cycle"],
        "loss": cfg.loss,
        "q_heads": getattr(q_value.loss, "num_qvalue_nets", 1),
        "goal_distance_start": start.mean().item(),
        "goal_distance_min": torch.minimum(d.min(1).values, start).mean().item(),
        "goal_distance_end": d[:, -1].mean().item(),
        "random_goal_distance_min": torch.minimum(d_rand.min(1).values, start).mean().item(),
        "random_goal_distance_end": d_rand[:, -1].mean().item(),
        "success": trained["next", "is_success"][:, -1].float().mean().item(),
        "q_env_goal": q_env,
        "q_stay": q_stay,
    }
    if task.has_object:  # the achieved goal is the object: did the policy move it?
        moved = (trained["next", "achieved_goal"][:, -1] - trained["achieved_goal"][:, 0]).norm(dim=-1) > MOVED
        stats["object_moved"] = moved.float().mean().item()
        if _fetch_layout(task):
            g, g_rand = gripper_object_distance(trained), gripper_object_distance(random)
            stats.update(
                gripper_object_start=g[:, 0].mean().item(),
                gripper_object_min=g.min(1).values.mean().item(),
                gripper_object_end=g[:, -1].mean().item(),
                random_gripper_object_min=g_rand.min(1).values.mean().item(),
                random_gripper_object_end=g_rand[:, -1].mean().item(),
            )
    return stats


def report(stats: dict[str, float | int | str]) -> list[str]:
    """The lines :func:`main` prints for :func:`inspect_policy`'s statistics: the object's only
    where the task has one; which action a SAC actor played, and what a Q over several heads is."""
    s = stats
    achieved = "the object" if "object_moved" in s else "the achieved goal"
    lines = []
    if s.get("loss") == "sac":
        lines.append("policy: SAC's deterministic action (the tanh of its Gaussian's location), not a sample")
    lines += [
        f"distance from {achieved} to the goal: start {s['goal_distance_start']:.3f}, min {s['goal_distance_min']:.3f}, "
        f"end {s['goal_distance_end']:.3f}",
        f"random policy, same episodes: min {s['random_goal_distance_min']:.3f}, end {s['random_goal_distance_end']:.3f}",
    ]
    if "gripper_object_start" in s:
        lines += [
            f"gripper-object distance (m): start {s['gripper_object_start']:.3f}, min {s['gripper_object_min']:.3f}, "
            f"end {s['gripper_object_end']:.3f}",
            f"random policy, same episodes: min {s['random_gripper_object_min']:.3f}, end {s['random_gripper_object_end']:.3f}",
        ]
    if "object_moved" in s:
        lines.append(f"object moved >= {100 * MOVED:g} cm: {s['object_moved']:.2f}")
    stay = "the object's own position" if "object_moved" in s else "where it starts"
    lines += [
        f"success: {s['success']:.2f}",
        f"critic Q at the first state{_heads(s.get('q_heads', 1))}: env goal {s['q_env_goal']:.3f}, "
        f"goal = {stay} {s['q_stay']:.3f}",
    ]
    return lines


def _heads(q_heads: int) -> str:
    return f" (min over the loss's {q_heads} trained Q heads)" if q_heads > 1 else ""


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--seed", type=int, default=123)
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    stats = inspect_policy(args.run, episodes=args.episodes, seed=args.seed)
    print(f"run {args.run} (cycle {stats['cycle']}), {args.episodes} episodes, seed {args.seed}")
    print("\n".join(report(stats)))


if __name__ == "__main__":
    main()
