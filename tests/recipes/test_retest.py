"""Kept policies and their retest on more episodes (``keep_policies=true``, ``recipes/retest.py``)."""

from __future__ import annotations

import math

import pytest
import torch
import yaml

from recipes import retest, run_folder, sweep
from recipes.config import parse_config
from recipes.utils import RETEST_STREAM, TEST_BATCH, TEST_STREAM, TRAIN_STREAM, episode_seed
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.evaluation import success_rate
from tests.recipes.tiny_config import read_rows, register_wide_point, run_tiny


@pytest.mark.slow
def test_a_run_keeps_the_policies_it_tested_and_the_retest_plays_them_again(tmp_path, capsys):
    register_wide_point()
    # two cycles without kept policies, then resumed with them: the setting does not define the run
    run_tiny(tmp_path, "task=WidePoint", "test_rollouts=4")
    result, run = run_tiny(
        tmp_path, "task=WidePoint", "test_rollouts=4", "cycles=3", "resume=true", "keep_policies=true"
    )
    assert sorted(p.name for p in (run / run_folder.POLICIES_DIR).iterdir()) == ["cycle-00003.pt"]
    kept = load_checkpoint(run_folder.policy_path(run, 3))
    assert kept["env_steps"] == int(read_rows(run)[-1]["env_steps"])
    # the kept weights are the ones the cycle's test played: the run's final actor
    final = result["actor"].state_dict()
    assert kept["weights"].keys() == final.keys()
    assert all(torch.equal(kept["weights"][k], final[k]) for k in final)

    rows = retest.retest(run, rollouts=16, level=0.0)
    assert list(rows) == [3] and rows[3]["rollouts"] == 16 and 0.0 <= rows[3]["success_rate"] <= 1.0
    assert rows[3]["seed"] == episode_seed(parse_config(["task=WidePoint", "seed=0"]), 2, RETEST_STREAM)
    assert run_folder.read_retest(run) == rows
    capsys.readouterr()
    # a second call has nothing left to play; more episodes play the cycle again
    assert retest.retest(run, rollouts=16, level=0.0) == rows
    assert capsys.readouterr().out == ""
    # the same kept policy and episodes give the same rate (the retest's own random stream)
    copy = tmp_path / "copy"
    copy.mkdir()
    for name in ("config.yaml", "metrics.csv"):
        (copy / name).write_text((run / name).read_text())
    (copy / run_folder.POLICIES_DIR).mkdir()
    (copy / run_folder.POLICIES_DIR / "cycle-00003.pt").write_bytes(run_folder.policy_path(run, 3).read_bytes())
    assert retest.retest(copy, rollouts=16, level=0.0) == rows
    # a row of a file that predates the seed column was played on other episodes: played again
    run_folder.write_retest(copy, {3: {**rows[3], "success_rate": 2.0, "seed": None}})
    assert run_folder.read_retest(copy)[3]["seed"] is None
    assert retest.retest(copy, rollouts=16, level=0.0) == rows
    # the sweep reads it beside metrics.csv: the retest where run, the training's test elsewhere
    metrics = run_folder.read_metrics(run)
    assert metrics[-1][run_folder.RETEST_COLUMN] == rows[3]["success_rate"]
    assert metrics[0][run_folder.RETEST_COLUMN] == metrics[0]["success_rate"]


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["td3", "sac"])
def test_the_retest_plays_the_kept_policies_of_a_twin_critic_run(tmp_path, monkeypatch, loss):
    # a TD3 run keeps DDPG's actor, a SAC run its stochastic one: the retest builds the run's own
    register_wide_point()
    result, run = run_tiny(tmp_path, "task=WidePoint", "test_rollouts=4", f"loss={loss}", "keep_policies=true")
    played = {}

    def recording_success_rate(env, policy, *args, **kwargs):
        played[kwargs["seed"]] = (type(policy), {k: v.clone() for k, v in policy.state_dict().items()})
        return success_rate(env, policy, *args, **kwargs)

    monkeypatch.setattr(retest, "success_rate", recording_success_rate)
    rows = retest.retest(run, rollouts=16, level=0.0)
    assert sorted(rows) == [1, 2] and all(row["rollouts"] == 16 for row in rows.values())
    # the last kept policy is the run's final actor (its class and weights), played
    # deterministically on the retest's episodes
    kind, weights = played[rows[2]["seed"]]
    final = result["actor"].state_dict()
    assert kind is type(result["actor"]) and weights.keys() == final.keys()
    assert all(torch.equal(weights[k], final[k]) for k in final)
    task = get_task("WidePoint")
    env = task.make(run_folder.read_config(run).goal_distribution, num_envs=16)
    seed = episode_seed(run_folder.read_config(run), 1, RETEST_STREAM)
    assert rows[2]["seed"] == seed
    assert rows[2]["success_rate"] == round(success_rate(env, result["actor"], 16, task.episode_length, seed=seed), 4)
    env.close()


def test_the_retest_plays_none_of_the_training_test_episodes():
    # a batched env seeds its copy i with seed + i: the retest's first TEST_BATCH episodes of a
    # cycle must not be the training's test episodes (a retest stream of 2 shared 19 of 20)
    cfg = parse_config(["task=FetchPush", "seed=2"])
    task = get_task("FetchPush")
    placements = {}
    for stream, copies in ((TEST_STREAM, 20), (RETEST_STREAM, TEST_BATCH)):
        env = task.make("interval", num_envs=copies)
        env.set_seed(episode_seed(cfg, 71, stream))
        td = env.reset()
        env.close()
        placements[stream] = {
            tuple(row) for row in torch.cat([td["achieved_goal"], td["desired_goal"]], -1).round(decimals=4).tolist()
        }
        assert len(placements[stream]) == copies  # the copies' episodes differ from each other
    assert not placements[TEST_STREAM] & placements[RETEST_STREAM]
    # and no retest seed [seed, seed + copies) is a training or test seed, over seeds and long
    # runs (training with up to 8 copies, test and retest with TEST_BATCH)
    cfgs = [parse_config(["task=FetchPush", f"seed={seed}"]) for seed in range(3)]

    def seeds(stream, copies):
        return {episode_seed(cfg, cycle, stream) + i for cfg in cfgs for cycle in range(120) for i in range(copies)}

    assert not seeds(RETEST_STREAM, TEST_BATCH) & (seeds(TRAIN_STREAM, 8) | seeds(TEST_STREAM, TEST_BATCH))


def test_a_run_that_kept_no_policies_is_named_with_the_setting_it_needs(tmp_path):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"task": "FetchPush", "seed": 0}))
    with pytest.raises(FileNotFoundError, match="keep_policies=true"):
        retest.retest(tmp_path)
    with pytest.raises(FileNotFoundError, match="not a training run"):
        retest.retest(tmp_path / "nothing")
    with pytest.raises(ValueError, match="rollouts must be positive"):
        retest.retest(tmp_path, rollouts=0)


def test_the_retest_plays_the_kept_cycles_that_reached_the_level_and_are_not_done():
    metrics = [{"cycle": c, "success_rate": s} for c, s in enumerate([0.0, 0.75, math.nan, 0.9, 0.95, 0.7], 1)]
    done = {4: {"rollouts": 100}, 5: {"rollouts": 50}}
    # cycle 3's test is still pending (nan), cycle 6 kept no policy
    assert retest.cycles_to_retest(metrics, {1, 2, 3, 4, 5}, done, level=0.7, rollouts=100) == [2, 5]
    assert retest.cycles_to_retest(metrics, {1, 2, 3, 4, 5}, done, level=0.0, rollouts=50) == [1, 2]


def _run_with_retest(root, name, curve, retested):
    out = root / name
    out.mkdir(parents=True)
    lines = ["cycle,env_steps,success_rate"] + [f"{c},{2500 * c},{s}" for c, s in enumerate(curve, 1)]
    (out / "metrics.csv").write_text("\n".join(lines) + "\n")
    config = {"task": "FetchPush", "algo": "her", "seed": int(name[-1]), "goal_distribution": "interval", "num_envs": 1}
    (out / "config.yaml").write_text(yaml.safe_dump(config))
    if retested is not None:
        run_folder.write_retest(
            out,
            {c: {"cycle": c, "env_steps": 2500 * c, "rollouts": 100, "success_rate": s} for c, s in retested.items()},
        )
    return out


def test_the_table_counts_cycles_to_success_on_the_retest_when_asked(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda *a, **kw: None)
    root = tmp_path / "runs"
    # 20-episode tests reach 0.9 at cycle 2 by chance; 100 episodes say 0.8 there, 0.92 at cycle 3
    run = _run_with_retest(root, "seed0", [0.1, 0.9, 0.95, 0.9], {2: 0.8, 3: 0.92, 4: 0.91})

    def cycles_to(success):
        table = sweep.aggregate(root, success=success)
        row = [r.split(" | ") for r in table.splitlines() if r.startswith("| FetchPush")][0]
        return row[6], table

    assert cycles_to("success_rate")[0] == "2"
    hit, table = cycles_to(run_folder.RETEST_COLUMN)
    assert hit == "3" and f"`{run_folder.RETEST_COLUMN}`" in table
    # publishing keeps the retest beside the metrics
    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    learning = tmp_path / "learning"
    (published,) = sweep.publish([run], learning)
    assert run_folder.read_retest(published) == run_folder.read_retest(run)
    # a run without a retest is named, with what to run
    _run_with_retest(root, "seed1", [0.1, 0.9, 0.95, 0.9], None)
    with pytest.raises(ValueError, match="retest.py"):
        sweep.aggregate(root, success=run_folder.RETEST_COLUMN)
