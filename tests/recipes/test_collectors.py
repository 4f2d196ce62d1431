"""Collection spread over worker processes (``collector=multiprocess|distributed|ray``): the rounds
the learner receives are the single-process collector's; ``collection=async`` overlaps them with
the updates."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from recipes.config import parse_config
from recipes.collectors import make_collector, next_round
from recipes.train import train
from recipes.utils import episode_seed, make_base_env
from tests.recipes.tiny_config import TINY, read_rows, register_wide_point
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration

pytestmark = pytest.mark.slow

TRAIN = Path(__file__).resolve().parents[2] / "recipes" / "train.py"

EPISODE = 50


def _rounds(collector_kind, actor, normalizer, num_envs=4, launcher="mp", collection="sync"):
    """Two rounds of FetchReach episodes by a noiseless policy; between them the actor's
    weights and the normaliser's statistics change, as after a round's updates."""
    cfg = parse_config(
        [
            "task=FetchReach",
            f"num_envs={num_envs}",
            "episodes_per_cycle=48",
            f"collector={collector_kind}",
            "collector_workers=2",
            f"collector_launcher={launcher}",
            f"collection={collection}",
        ]
    )
    seed = episode_seed(cfg, 0, 0)
    env = None
    if collector_kind == "single" and collection == "sync":
        env = make_base_env(cfg.task, cfg.goal_distribution, num_envs=num_envs)
        env.set_seed(seed)
    policy = HERExploration(actor, random_action_prob=0.0, noise_std=0.0)
    collector = make_collector(
        cfg, env, policy, frames_per_batch=num_envs * EPISODE, init_random_frames=0, seed=seed, device="cpu"
    )
    try:
        collected = iter(collector)
        first = next_round(collected, collector, cfg, EPISODE)
        torch.manual_seed(1)
        with torch.no_grad():
            for p in actor.parameters():
                p.add_(0.1 * torch.randn_like(p))
        normalizer.update(first.reshape(-1))
        second = next_round(collected, collector, cfg, EPISODE)
    finally:
        collector.shutdown()
    return first, second


@pytest.fixture
def networks():
    def build():
        torch.manual_seed(0)
        return make_ddpg_actor_critic(10, 3, 4, hidden_sizes=(32, 32))

    return build


@pytest.mark.fetch
@pytest.mark.parametrize(
    "kind, launcher", [("multiprocess", "mp"), ("distributed", "mp"), ("distributed", "submitit"), ("ray", "mp")]
)
def test_worker_rounds_are_the_single_collectors_rounds(networks, kind, launcher, tmp_path, monkeypatch):
    # submitit starts the nodes as SLURM jobs where there is SLURM, as local processes here;
    # TorchRL has it keep their logs in ./log_test. Its jobs, as Ray's actors, are new
    # interpreters that import the env factory from `recipes`, the package's install, from this
    # temporary folder. Ray starts a local instance here (its start-up takes most of the test's time)
    if kind == "ray":
        pytest.importorskip("ray")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("PYTHONPATH", raising=False)
    actor, _, normalizer = networks()
    expected = _rounds("single", actor, normalizer)
    actor, _, normalizer = networks()
    got = _rounds(kind, actor, normalizer, launcher=launcher)
    for want, have in zip(expected, got):
        assert have.batch_size == want.batch_size == torch.Size([4, EPISODE])
        # the worker collectors' trajectory ids (TorchRL's, numbered per worker) are theirs alone:
        # the single collector keeps none (recipes.collectors.EpisodeCollector)
        have = have.exclude("collector")
        assert set(have.keys(True, True)) == set(want.keys(True, True))
        # worker i's envs carry the seeds of the batched env's copies i*2, i*2+1, and every
        # worker plays the second round with the changed weights and normaliser statistics
        for key in want.keys(True, True):
            torch.testing.assert_close(have[key], want[key], msg=lambda m: f"{key}: {m}")


@pytest.mark.parametrize("collection", [["collector=multiprocess"], ["collection=async"]])
def test_a_run_with_worker_processes_trains_checkpoints_and_resumes(tmp_path, collection):
    out = tmp_path / "run"
    common = ["task=Point2D", "algo=her", "num_envs=2", *collection, *TINY, f"out_dir={out}"]
    first = train(parse_config([*common, "cycles=1"]))
    # 100 warm-up steps = one round of 2 episodes, then 2 episodes per cycle: the single path's count
    assert [row["env_steps"] for row in first["history"]] == [200]
    resumed = train(parse_config([*common, "cycles=2", "resume=true"]))
    assert [row["cycle"] for row in resumed["history"]] == [1, 2]
    assert resumed["history"][0] == first["history"][0]
    assert resumed["history"][1]["env_steps"] == 300


@pytest.mark.parametrize("collection", [["collector=multiprocess"], ["collection=async", "evaluation=async"]])
def test_a_task_registered_in_the_learner_only_runs_in_worker_processes(tmp_path, collection):
    # a user's script registers its task, then trains with worker processes: they are new
    # interpreters whose registry lacks it, so the task travels with its env factory
    register_wide_point()
    cfg = parse_config(["task=WidePoint", "num_envs=2", *collection, *TINY, f"out_dir={tmp_path / 'run'}"])
    assert [row["env_steps"] for row in train(cfg)["history"]] == [200, 300]


def test_a_run_on_ray_actors_trains_checkpoints_and_resumes(tmp_path):
    # each session is its own `python recipes/train.py`, as a user runs it: a second
    # RayCollector in the process that shut the first one down hangs (TorchRL 0.14.1, Ray 2.61)
    pytest.importorskip("ray")
    out = tmp_path / "run"
    tiny = [a for a in TINY if not a.startswith("cycles=")]
    common = ["task=Point2D", "algo=her", "num_envs=2", "collector=ray", *tiny, f"out_dir={out}"]
    for cycles in ("cycles=1", "cycles=2"):
        proc = subprocess.run(
            [sys.executable, str(TRAIN), *common, cycles, "resume=auto"],
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )
        assert proc.returncode == 0, proc.stderr[-3000:]
        if cycles == "cycles=1":
            first = read_rows(out)
    rows = read_rows(out)
    assert [(r["cycle"], r["env_steps"]) for r in rows] == [("1", "200"), ("2", "300")]
    assert rows[0] == first[0]  # the first session's cycle is kept, not replayed


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["algo=herdt", "collector=multiprocess", "num_envs=2"], "algo=her only"),
        (["collector=distributed", "num_envs=2", "collector_workers=3"], "multiple of it"),
        (["collection=async", "collector=multiprocess", "num_envs=2"], "needs collector=single"),
        (["collection=async", "algo=herdt"], "algo=her only"),
    ],
)
def test_worker_collectors_refuse_what_they_cannot_run(overrides, message):
    with pytest.raises(ValueError, match=message):
        parse_config(overrides)


@pytest.mark.fetch
def test_async_collection_plays_the_first_round_as_sync_and_keeps_the_layout(networks):
    actor, _, normalizer = networks()
    expected = _rounds("single", actor, normalizer)
    actor, _, normalizer = networks()
    got = _rounds("single", actor, normalizer, collection="async")
    # the first round precedes any update; the second was (partly) played while the weights
    # changed, so only its layout is the sync round's
    assert set(got[0].keys(True, True)) == set(expected[0].keys(True, True))
    for key in expected[0].keys(True, True):
        torch.testing.assert_close(got[0][key], expected[0][key], msg=lambda m: f"{key}: {m}")
    assert got[1].batch_size == expected[1].batch_size and set(got[1].keys(True, True)) == set(
        expected[1].keys(True, True)
    )
