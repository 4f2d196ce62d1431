"""Where the observation normaliser's clip binds: a run's object-position scale and clipped share.

Rebuilds, from a run's saved replay buffer (``replay_buffer-NNNNN``, written with
``checkpoint_buffer=true``), what the observation normaliser of ``normalizer_feed=episode``
held at the start of chosen cycles (a :class:`~torchrl_herdt.modules.normalizer.RunningNormalizer`
fed every observation stored so far, as the recipe's is, with its floor on the scale), and the
share of the next cycle's transitions whose object position (observation entries 3-5 of a
Fetch task) lies more than ``--clip`` such standard deviations from the mean, i.e. reads as the
clip's bound. benchmarks/studies/interval-push-levers.md uses it to show that
the clip binds on interval goals (a fixed object start: the scale stays at its floor) and not
on standard goals (a random start: the scale is ~0.10 m from the warm-up on).

Usage::

    python benchmarks/normalizer_clip_share.py RUN_DIR [RUN_DIR ...] [--clip 5] [--cycles 0 10 40 90 150 210]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omegaconf import OmegaConf


from recipes.run_folder import saved_transitions
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.modules.normalizer import RunningNormalizer

OBJECT_POSITION = slice(3, 6)  # Fetch observation: gripper position, then object position


def clip_report(run_dir: Path, clip: float, cycles: list[int]) -> list[dict]:
    config = OmegaConf.load(run_dir / "config.yaml")
    if config.get("normalizer_feed", "episode") != "episode":
        raise ValueError(f"{run_dir}: normalizer_feed={config.normalizer_feed}; only the episode feed is rebuilt.")
    x = saved_transitions(run_dir)["observation"][:, OBJECT_POSITION]
    normalizer = RunningNormalizer(x.shape[-1], clip=clip)
    per_cycle = config.episodes_per_cycle * get_task(config.task).episode_length
    rows, fed = [], 0
    for cycle in sorted(cycles):
        seen = config.warmup_steps + cycle * per_cycle  # what the normaliser had at the start of cycle + 1
        upcoming = x[seen : seen + per_cycle]
        if len(upcoming) == 0:
            break
        normalizer.update(x[fed:seen])
        fed = seen
        beyond = normalizer.beyond_clip(upcoming)
        rows.append(
            {
                "cycle": cycle,
                "scale_cm": (100 * normalizer.scale).tolist(),
                "clipped_y": beyond[:, 1].float().mean().item(),
                "clipped_any": beyond.any(-1).float().mean().item(),
            }
        )
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--clip", type=float, default=5.0)
    parser.add_argument("--cycles", nargs="+", type=int, default=[0, 10, 40, 90, 150, 210])
    args = parser.parse_args(argv)
    for run in args.runs:
        print(
            f"{run.name}\n| after cycle | object scale x / y / z (cm) | next cycle: y beyond clip | any beyond |\n|---|---|---|---|"
        )
        for r in clip_report(run, args.clip, args.cycles):
            x, y, z = r["scale_cm"]
            print(f"| {r['cycle']} | {x:.1f} / {y:.1f} / {z:.1f} | {r['clipped_y']:.3f} | {r['clipped_any']:.3f} |")


if __name__ == "__main__":
    main()
