"""What the agent did with the object, cycle by cycle, read from a run's saved replay buffer.

Sparse-reward manipulation only learns once episodes move the object: HER can only relabel
goals the object actually reached. This reads the last ``replay_buffer-NNNNN`` folder of a
training run (single env, so episodes are contiguous 50-step blocks) and prints, for the
warm-up block and every cycle: how often the object moved at least 1 cm and 5 cm, its mean
displacement along +y (towards FetchPush's interval goals) and along the line from where it
started to the episode's desired goal (the curriculum goal in a HERDT run; positive: towards
it, any task), how far that goal lay from where the object started, and how often it was
reached at the last step; with 3-D goals also how often the object rose at least 5 cm above
where it started at some step (``lifted_5cm``: FetchPickAndPlace's interval goals lie up to
45 cm in the air, so HER relabels goals there only from episodes that lift it). The warm-up
length and the episodes per cycle are read from the run's ``config.yaml``.

Usage::

    python recipes/analyse_replay.py benchmarks/runs/push-interval/FetchPush-her-seed0 \
        benchmarks/runs/push-interval/FetchPush-herdt-seed0
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from recipes.run_folder import CONFIG_FILE, read_config, saved_transitions
from torchrl_herdt.goals import MOVED_DISTANCE, episode_progress


def episode_table(
    run_dir: Path, *, episode_len: int = 50, warmup_steps: int | None = None, episodes_per_cycle: int | None = None
):
    """One row per block of episodes (0: warm-up, c: training cycle c) of a run's saved buffer.

    ``warmup_steps`` and ``episodes_per_cycle`` default to the run's ``config.yaml``.
    """
    run_dir = Path(run_dir)
    td = saved_transitions(run_dir)
    if warmup_steps is None or episodes_per_cycle is None:
        if not (run_dir / CONFIG_FILE).is_file():
            raise FileNotFoundError(f"{run_dir} has no {CONFIG_FILE}: pass warmup_steps and episodes_per_cycle.")
        config = read_config(run_dir)
        warmup_steps = config.warmup_steps if warmup_steps is None else warmup_steps
        episodes_per_cycle = config.episodes_per_cycle if episodes_per_cycle is None else episodes_per_cycle
    written = td.shape[0]
    n_ep = written // episode_len
    ag = td["achieved_goal"][: n_ep * episode_len].reshape(n_ep, episode_len, -1)
    ag_next = td["next", "achieved_goal"][: n_ep * episode_len].reshape(n_ep, episode_len, -1)
    goal = td["desired_goal"][: n_ep * episode_len].reshape(n_ep, episode_len, -1)[:, 0]
    success = td["next", "is_success"][: n_ep * episode_len].reshape(n_ep, episode_len)[:, -1]
    start, end = ag[:, 0], ag_next[:, -1]
    moved, towards_goal = episode_progress(start, end, goal)
    # the third coordinate is height for the Fetch tasks (and the point env's third axis)
    lifted = (ag_next[..., 2].amax(dim=1) - start[:, 2]) > MOVED_DISTANCE if ag.shape[-1] == 3 else None
    # block 0 = warm-up episodes, block c = training cycle c
    warm_eps = warmup_steps // episode_len
    block = torch.where(torch.arange(n_ep) < warm_eps, 0, (torch.arange(n_ep) - warm_eps) // episodes_per_cycle + 1)
    rows = []
    for b in block.unique().tolist():
        m = block == b
        rows.append(
            {
                "cycle": b,
                "episodes": int(m.sum()),
                "moved_1cm": float((moved[m] > 0.01).float().mean()),
                "moved_5cm": float((moved[m] > MOVED_DISTANCE).float().mean()),
                "dy_mean_cm": float(100 * (end[m, 1] - start[m, 1]).mean()),
                "towards_goal_cm": float(100 * towards_goal[m].mean()),
                "goal_from_object_cm": float(100 * (goal[m] - start[m]).norm(dim=-1).mean()),
                "goal_reached": float(success[m].float().mean()),
            }
        )
        if lifted is not None:
            rows[-1]["lifted_5cm"] = float(lifted[m].float().mean())
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args(argv)
    for run in args.runs:
        rows = episode_table(run)
        print(f"\n## {run}\n")
        keys = list(rows[0])
        print("| " + " | ".join(keys) + " |")
        print("|" + "---|" * len(keys))
        for r in rows:
            print("| " + " | ".join(f"{r[k]:.2f}" if isinstance(r[k], float) else str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()
