"""Test a run's kept policies again on more episodes: a 100-episode verdict where it matters.

A cycle's test in training plays ``test_rollouts`` episodes (20 in the long runs, to save
time). At 20 a policy that succeeds 80% of the time still tests 0.9 (18 of 20) once in five
cycles, so "the first cycle at 0.9" comes early by chance. A run started (or resumed) with
``keep_policies=true`` keeps each tested cycle's actor weights under ``policies/``; this
script loads them into the run's own actor (its ``loss``'s: DDPG's and TD3's deterministic one,
SAC's stochastic one, which plays its deterministic action as in the training's tests) and
plays them again on ``--rollouts`` fresh deterministic episodes on the task's own
goals (the training's batched test env; episodes of their own random stream, none of them
the training's test episodes, so the retest is independent of that test) and writes
``retest.csv`` beside ``metrics.csv``: ``cycle, env_steps, rollouts, success_rate, seed``
(the seed of the cycle's retest episodes).

Only the cycles whose training test reached ``--from`` (default 0.7) are played: a policy
whose success is 0.9 tests below 0.7 on 20 episodes with probability 0.0024, so the first
cycle at 0.9 of the retest is (almost surely) the first among all cycles. Cycles already
in ``retest.csv`` with as many rollouts on the same episodes are skipped: the script
resumes, and can follow a run under way. Rows played on other episodes (a file written
before the retest's stream moved clear of the test's has no ``seed``) are dropped, and
played again where selected. ``recipes/sweep.py`` reads the file (column
``success_rate_retest``: the retest's success where a cycle was retested, the training's
test elsewhere)::

    python recipes/retest.py benchmarks/runs/push/FetchPush-her-seed0 --rollouts 100
    python recipes/sweep.py --root benchmarks/runs/push --success success_rate_retest
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from recipes.run_folder import kept_cycles, policy_path, read_config, read_metrics, read_retest, write_retest
from recipes.utils import RETEST_STREAM, TEST_BATCH, episode_seed, make_networks
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.evaluation import success_rate


def cycles_to_retest(
    metrics: list[dict], kept: set[int], done: dict[int, dict], *, level: float, rollouts: int
) -> list[int]:
    """The kept cycles whose training test reached ``level`` and that ``done`` does not hold
    at ``rollouts`` episodes or more."""
    return [
        int(row["cycle"])
        for row in metrics
        if row["success_rate"] >= level
        and int(row["cycle"]) in kept
        and done.get(int(row["cycle"]), {}).get("rollouts", 0) < rollouts
    ]


def retest(out_dir: Path, *, rollouts: int = 100, level: float = 0.7, threads: int = 1) -> dict[int, dict]:
    """Plays the run's kept policies of the cycles :func:`cycles_to_retest` selects on
    ``rollouts`` episodes each, adding each result to ``retest.csv`` as it comes.

    Args:
        out_dir (path-like): a run folder trained (or resumed) with ``keep_policies=true``.

    Keyword Args:
        rollouts (int): test episodes per retested cycle. Defaults to 100.
        level (float): retest the cycles whose training test reached this success. Defaults to 0.7.
        threads (int): torch threads. Defaults to 1.

    Returns:
        the rows of ``retest.csv`` by cycle (``cycle``, ``env_steps``, ``rollouts``, ``success_rate``).
    """
    out_dir = Path(out_dir)
    if rollouts <= 0:
        raise ValueError(f"rollouts must be positive, got {rollouts}.")
    cfg = read_config(out_dir)
    kept = kept_cycles(out_dir)
    if not kept:
        raise FileNotFoundError(
            f"{out_dir} keeps no policies ({policy_path(out_dir, 1).parent} is empty or missing): "
            "run or resume it with keep_policies=true."
        )
    torch.set_num_threads(threads)
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution, num_envs=min(rollouts, TEST_BATCH))
    actor, _, _ = make_networks(cfg, env)
    rows = read_retest(out_dir)
    # rows played on other episodes than this retest's are stale: played again if selected, dropped otherwise
    stale = [c for c, row in rows.items() if row["seed"] != episode_seed(cfg, c - 1, RETEST_STREAM)]
    if stale:
        print(f"{out_dir}: dropped {len(stale)} retested cycles played on other episodes (an older retest stream)")
        rows = {c: row for c, row in rows.items() if c not in stale}
        write_retest(out_dir, rows)
    for cycle in cycles_to_retest(read_metrics(out_dir), kept, rows, level=level, rollouts=rollouts):
        kept_policy = load_checkpoint(policy_path(out_dir, cycle))
        actor.load_state_dict(kept_policy["weights"])
        seed = episode_seed(cfg, cycle - 1, RETEST_STREAM)
        rate = success_rate(env, actor, rollouts, task.episode_length, seed=seed)
        rows[cycle] = {
            "cycle": cycle,
            "env_steps": kept_policy["env_steps"],
            "rollouts": rollouts,
            "success_rate": round(rate, 4),
            "seed": seed,
        }
        write_retest(out_dir, rows)
        print(f"cycle {cycle}: {rate:.2f} on {rollouts} episodes")
    env.close()
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", type=Path, nargs="+", help="run folders trained with keep_policies=true")
    parser.add_argument("--rollouts", type=int, default=100, help="test episodes per retested cycle (default 100)")
    parser.add_argument(
        "--from",
        dest="level",
        type=float,
        default=0.7,
        help="retest the cycles whose training test reached this success (default 0.7)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = parser.parse_args(argv)
    for run in args.runs:
        retest(run, rollouts=args.rollouts, level=args.level, threads=args.threads)


if __name__ == "__main__":
    main()
