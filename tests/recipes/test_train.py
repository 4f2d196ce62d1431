"""End-to-end runs of the training recipe: tiny budgets, real components."""

from __future__ import annotations

import json
import math
import shutil

import pytest
import torch

from recipes.config import parse_config
from tests.recipes.tiny_config import TINY, read_rows, register_wide_point, run_tiny
from torchrl_herdt.checkpoint import CheckpointError


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["her", "herdt"])
def test_point_run_writes_outputs(finished_run, algo):
    out = finished_run("task=Point2D", "goal_distribution=interval", f"algo={algo}")
    rows = read_rows(out)
    assert [int(r["cycle"]) for r in rows] == [1, 2]
    # 100 warm-up steps round up to 2 episodes of 50, then 2 episodes per cycle
    assert [int(r["env_steps"]) for r in rows] == [200, 300]
    # a share of whole test episodes (TINY plays 2): 0, 0.5 or 1, not a mean over steps
    assert all(float(r["success_rate"]) in (0.0, 0.5, 1.0) for r in rows)
    assert (out / "curves.png").stat().st_size > 0
    assert (out / "checkpoint.pt").is_file()
    if algo == "herdt":
        for name in ("tree.png", "tree.txt", "curriculum.png", "warmup_convergence.png", "trees.pt"):
            assert (out / name).stat().st_size > 0, name
        import json

        summary = json.loads((out / "warmup_summary.json").read_text())
        assert summary["trees"] == 4 and 0.0 <= summary["reach_rate"] <= 1.0 and summary["seconds"] >= 0
        text = (out / "tree.txt").read_text()
        # the tree, what its thresholds mean (grid cells, with the cell size), and a final newline
        assert "if " in text and "thresholds count grid cells of" in text and text.endswith("\n")
        assert len(list(out.glob("curriculum-*.pt"))) == 2


def _state_equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["her", "herdt"])
def test_resume_restores_everything(tmp_path, algo):
    common = ("task=Point2D", "goal_distribution=interval", f"algo={algo}")
    first, out = run_tiny(tmp_path, *common, "cycles=2")
    # a resume with nothing left to do rebuilds the run from its checkpoint alone
    again, _ = run_tiny(tmp_path, *common, "cycles=2", "resume=true")
    assert _state_equal(first["actor"].state_dict(), again["actor"].state_dict())
    assert _state_equal(first["loss"].state_dict(), again["loss"].state_dict())  # target nets too
    for opt_a, opt_b in zip(first["optimizers"], again["optimizers"]):
        sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
        assert sa.keys() == sb.keys() and all(_state_equal(sa[k], sb[k]) for k in sa)
    assert len(first["replay_buffer"]) == len(again["replay_buffer"]) == 300
    torch.manual_seed(1)
    sample_a = first["replay_buffer"].sample()
    torch.manual_seed(1)
    sample_b = again["replay_buffer"].sample()
    assert (sample_a == sample_b).all()
    if algo == "herdt":
        assert _state_equal(first["curriculum"].state_dict(), again["curriculum"].state_dict())
    assert again["history"] == first["history"]


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["her", "herdt"])
def test_resumed_run_continues_and_is_reproducible(tmp_path, algo):
    common = ("task=Point2D", "goal_distribution=interval", f"algo={algo}")
    run_tiny(tmp_path, *common, "cycles=1", name="a")
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    for name in ("a", "b"):  # the budget may grow on resume
        run_tiny(tmp_path, *common, "cycles=3", "resume=true", name=name)
    rows_a, rows_b = read_rows(tmp_path / "a"), read_rows(tmp_path / "b")
    assert [int(r["cycle"]) for r in rows_a] == [1, 2, 3]
    assert [int(r["env_steps"]) for r in rows_a] == [200, 300, 400]
    keys = ("cycle", "env_steps", "success_rate", "loss_actor", "loss_value")
    assert [[r[k] for k in keys] for r in rows_a] == [[r[k] for k in keys] for r in rows_b]


@pytest.mark.slow
def test_a_resumed_herdt_run_hands_out_goals_from_its_restored_curriculum_only(tmp_path):
    # the resumed run's collector resets its env while it is built, before the checkpoint
    # restores the curriculum: no goal may come from the curriculum's state before the restore
    common = ("task=Point2D", "goal_distribution=interval", "algo=herdt")
    run_tiny(tmp_path, *common, "cycles=1")
    _, out = run_tiny(tmp_path, *common, "cycles=2", "resume=true")
    first, second = (torch.load(out / f"curriculum-{c:05d}.pt", weights_only=False) for c in (1, 2))
    assert second["episode"].tolist() == list(
        range(first["episode"].max().item() + 1, first["episode"].max().item() + 3)
    )


@pytest.mark.slow
def test_compiled_update_trains_as_the_eager_one(tmp_path):
    # compile=true runs the update through torch.compile: the same batches, so the same
    # losses up to float reassociation. aot_eager traces forward and backward as inductor
    # does (a graph break fails as there) without inductor's minutes of C++ builds;
    # inductor itself is benchmarks/bench_compile_update.py's
    common = ("task=Point2D", "goal_distribution=interval", "cycles=2")
    run_tiny(tmp_path, *common, name="eager")
    run_tiny(tmp_path, *common, "compile=true", "compile_backend=aot_eager", name="compiled")
    eager, compiled = read_rows(tmp_path / "eager"), read_rows(tmp_path / "compiled")
    for key in ("loss_actor", "loss_value"):
        torch.testing.assert_close(
            torch.tensor([float(r[key]) for r in compiled]),
            torch.tensor([float(r[key]) for r in eager]),
            rtol=1e-3,
            atol=1e-4,
        )


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["her", "herdt"])
def test_parallel_update_trains_bit_for_bit_as_the_sequential_one(tmp_path, algo):
    # parallel_update=true runs each update's actor branch in a thread of its own: the same
    # operations on the same tensors, so the same metrics and weights to the last digit (a
    # resume may switch it on or off)
    common = ("task=Point2D", "goal_distribution=interval", f"algo={algo}", "cycles=2")
    sequential, _ = run_tiny(tmp_path, *common, name="sequential")
    parallel, _ = run_tiny(tmp_path, *common, "parallel_update=true", name="parallel")
    keys = ("cycle", "env_steps", "success_rate", "loss_actor", "loss_value")
    rows_s, rows_p = read_rows(tmp_path / "sequential"), read_rows(tmp_path / "parallel")
    assert [[r[k] for k in keys] for r in rows_p] == [[r[k] for k in keys] for r in rows_s]
    assert _state_equal(parallel["loss"].state_dict(), sequential["loss"].state_dict())


@pytest.mark.slow
def test_energy_prioritised_run_resumes_with_its_priorities(tmp_path):
    common = ("task=Point2D", "goal_distribution=interval", "replay_priority=energy")
    first, _ = run_tiny(tmp_path, *common, "cycles=1", name="a")
    sampler = first["replay_buffer"].sampler
    assert type(sampler).__name__ == "ProportionalSampler" and sampler.priority[:300].max() > 0
    shutil.copytree(tmp_path / "a", tmp_path / "b")
    again, _ = run_tiny(tmp_path, *common, "cycles=1", "resume=true", name="b")
    assert torch.equal(again["replay_buffer"].sampler.priority, sampler.priority)
    for name in ("a", "b"):
        run_tiny(tmp_path, *common, "cycles=2", "resume=true", name=name)
    keys = ("cycle", "env_steps", "success_rate", "loss_actor", "loss_value")
    rows_a, rows_b = read_rows(tmp_path / "a"), read_rows(tmp_path / "b")
    assert [int(r["cycle"]) for r in rows_a] == [1, 2]
    assert [[r[k] for k in keys] for r in rows_a] == [[r[k] for k in keys] for r in rows_b]


@pytest.mark.slow
def test_resume_refuses_other_config_and_corrupt_file(tmp_path, finished_run):
    finished_run("task=Point2D", "cycles=1")
    with pytest.raises(CheckpointError, match="another configuration"):
        run_tiny(tmp_path, "task=Point2D", "seed=3", "resume=true")
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointError, match="corrupt"):
        run_tiny(tmp_path, "task=Point2D", "resume=true")


@pytest.mark.slow
def test_fresh_run_refuses_existing_folder(tmp_path, finished_run):
    finished_run("task=Point2D", "cycles=1")
    with pytest.raises(FileExistsError, match="resume=true"):
        run_tiny(tmp_path, "task=Point2D", "cycles=1")


@pytest.mark.parametrize(
    "override, message",
    [
        ("algo=sac", "algo"),
        ("her_ratio=1.5", "her_ratio"),
        ("replay_priority=per", "replay_priority"),
        ("episodes_per_cycle=3", "multiple of num_envs"),
        ("nonsense=1", "nonsense"),
        ("cycles=abc", "cycles"),
        ("preset=nope", "unknown preset"),
    ],
)
def test_bad_config_is_rejected(override, message):
    with pytest.raises(ValueError, match=message):
        parse_config([override, "num_envs=2"] if "multiple" in message else [override])


@pytest.mark.slow
@pytest.mark.fetch
def test_fetch_reach_her_run(tmp_path):
    pytest.importorskip("gymnasium_robotics")
    _, out = run_tiny(tmp_path, "task=FetchReach", "cycles=1")
    assert int(read_rows(out)[0]["env_steps"]) == 200


@pytest.mark.slow
@pytest.mark.fetch
def test_fetch_push_herdt_run(tmp_path):
    pytest.importorskip("gymnasium_robotics")
    _, out = run_tiny(tmp_path, "task=FetchPush", "goal_distribution=interval", "algo=herdt", "cycles=1")
    rows = read_rows(out)
    assert int(rows[0]["env_steps"]) == 200
    goals = torch.load(out / "curriculum-00001.pt", weights_only=True)
    warm = torch.load(out / "warmup.pt", weights_only=True)
    # the warm-up episodes use the env's goals; the resets after each training episode hand
    # out tracks 0 and 1, with goals inside the track's start-target box
    assert goals["track"].tolist() == [0, 1]
    for track, goal in zip(goals["track"], goals["goal"]):
        low = torch.minimum(warm["starts"][track], warm["targets"][track])
        high = torch.maximum(warm["starts"][track], warm["targets"][track])
        assert bool(((goal >= low - 1e-6) & (goal <= high + 1e-6)).all())
    assert (out / "tree.png").stat().st_size > 0 and (out / "curriculum.png").stat().st_size > 0


@pytest.mark.slow
@pytest.mark.fetch
def test_fetch_push_obstacle_herdt_run_hands_out_no_goal_inside_the_box(tmp_path):
    pytest.importorskip("gymnasium_robotics")
    from torchrl_herdt.envs.tasks import get_task

    # every start lies behind the box: the tiny budget's 4 trees of a generation find no detour,
    # 16 do (the seeded detour trees)
    _, out = run_tiny(
        tmp_path,
        "task=FetchPush",
        "goal_distribution=obstacle",
        "algo=herdt",
        "cycles=1",
        "episodes_per_cycle=4",
        "herdt.population=16",
    )
    (box,) = get_task("FetchPush").obstacles_of("obstacle")
    goals = torch.load(out / "curriculum-00001.pt", weights_only=True)["goal"]
    assert goals.shape[0] == 4
    # the trees walk a grid whose box cells are blocked: no curriculum goal lies inside the box
    low, high = torch.tensor(box.low), torch.tensor(box.high)
    assert not ((goals >= low) & (goals <= high)).all(-1).any()
    summary = json.loads((out / "warmup_summary.json").read_text())
    assert summary["trees"] == 4 and summary["reach_rate"] > 0
    assert (out / "curriculum.png").stat().st_size > 0


def _assert_goals_in_track_boxes(out, goals):
    warm = torch.load(out / "warmup.pt", weights_only=True)
    for track, goal in zip(goals["track"], goals["goal"]):
        low = torch.minimum(warm["starts"][track], warm["targets"][track])
        high = torch.maximum(warm["starts"][track], warm["targets"][track])
        assert bool(((goal >= low - 1e-6) & (goal <= high + 1e-6)).all())


@pytest.mark.slow
def test_herdt_workers_protocol_serves_the_tracks_round_robin_per_episode(tmp_path):
    # 2 episodes side by side per round, 4 tracks: every episode takes the next track, so a
    # cycle of 4 episodes serves each track once (the single-worker order), and the rounds
    # take distinct tracks side by side
    _, out = run_tiny(
        tmp_path, "task=Point2D", "goal_distribution=interval", "algo=herdt", "num_envs=2", "episodes_per_cycle=4"
    )
    rows = read_rows(out)
    assert [int(r["env_steps"]) for r in rows] == [300, 500]
    for cycle in (1, 2):
        goals = torch.load(out / f"curriculum-{cycle:05d}.pt", weights_only=True)
        tracks = goals["track"].tolist()
        assert sorted(tracks) == [0, 1, 2, 3]
        assert all(a != b for a, b in zip(tracks[0::2], tracks[1::2]))
        _assert_goals_in_track_boxes(out, goals)


@pytest.mark.slow
@pytest.mark.fetch
def test_fetch_push_herdt_workers_run(tmp_path):
    pytest.importorskip("gymnasium_robotics")
    _, out = run_tiny(tmp_path, "task=FetchPush", "goal_distribution=interval", "algo=herdt", "num_envs=2", "cycles=1")
    assert int(read_rows(out)[0]["env_steps"]) == 200
    goals = torch.load(out / "curriculum-00001.pt", weights_only=True)
    assert sorted(goals["track"].tolist()) == [0, 1]
    _assert_goals_in_track_boxes(out, goals)


def test_config_differences_accepts_settings_added_later_at_their_default():
    from recipes.config import config_differences, parse_config
    import dataclasses

    cfg = parse_config(["algo=herdt", "seed=1"])
    stored = dataclasses.asdict(cfg)
    del stored["herdt"]["anchor"]  # a checkpoint written before the setting existed
    assert config_differences(stored, cfg) == []
    changed = parse_config(["algo=herdt", "seed=1", "herdt.anchor=episode"])
    assert config_differences(stored, changed) == [
        "herdt.anchor: checkpoint predates it (default 'track'), this run has 'episode'"
    ]
    assert config_differences(stored, parse_config(["algo=herdt", "seed=2"])) == [
        "seed: checkpoint has 1, this run has 2"
    ]
    # budget and bookkeeping may change on resume; curriculum settings do not touch HER runs
    her = dataclasses.asdict(parse_config(["algo=her"]))
    assert config_differences(her, parse_config(["algo=her", "cycles=99", "herdt.n_recursive=3"])) == []


def test_metrics_keep_columns_added_after_the_first_rows(tmp_path):
    from recipes.run_folder import write_metrics

    write_metrics(
        tmp_path, [{"cycle": 1, "success_rate": 0.5}, {"cycle": 2, "success_rate": 0.7, "train_success_rate": 0.2}]
    )
    rows = read_rows(tmp_path)
    assert [r["train_success_rate"] for r in rows] == ["", "0.2"] and [r["success_rate"] for r in rows] == [
        "0.5",
        "0.7",
    ]
    from recipes.run_folder import read_metrics

    assert [r["success_rate"] for r in read_metrics(tmp_path)] == [0.5, 0.7]  # the sweep reads such a file


@pytest.mark.slow
def test_metrics_log_leading_indicators_and_cumulative_wall_time(tmp_path):
    common = ("task=Point2D", "goal_distribution=interval")
    run_tiny(tmp_path, *common, "cycles=1")
    run_tiny(tmp_path, *common, "cycles=2", "resume=true")
    rows = read_rows(tmp_path / "run")
    for row in rows:  # the point env has no object: no column speaks of one
        assert "moved_5cm" not in row and "towards_goal_cm" not in row
        assert 0.0 <= float(row["train_success_rate"]) <= 1.0
    # wall time is the run's, carried over the resume: it grows by at least the cycle's time
    walls = [float(r["wall_s"]) for r in rows]
    assert walls[0] > 0 and walls[1] >= walls[0] + float(rows[1]["cycle_time_s"]) - 0.1


def test_cycle_metrics_read_the_objects_progress_off_the_achieved_goals():
    import torch
    from tensordict import TensorDict

    from recipes.utils import CycleMetrics

    class Normalizer:
        def clipped_share(self, observation, goal):
            return torch.tensor(0.25)

    # two episodes of 3 steps: the first moves the object 10 cm straight at its goal, the second not at all
    start = torch.zeros(2, 3, 3)
    end = start.clone()
    end[0, -1, 0] = 0.1
    goal = torch.zeros(2, 3, 3)
    goal[..., 0] = 0.2
    batch = TensorDict(
        {
            "achieved_goal": start,
            "desired_goal": goal,
            "observation": torch.zeros(2, 3, 4),
            "next": {"achieved_goal": end, "is_success": torch.tensor([[0, 0, 1], [0, 1, 0]]).bool()},
        },
        [2, 3],
    )
    metrics = CycleMetrics(has_object=True)
    metrics.add_round(batch, Normalizer())
    metrics.add_update(TensorDict({"loss_actor": torch.tensor(1.0), "loss_value": torch.tensor(3.0)}))
    metrics.add_update(TensorDict({"loss_actor": torch.tensor(2.0), "loss_value": torch.tensor(5.0)}))
    row = metrics.row()
    assert row["moved_5cm"] == 0.5 and row["towards_goal_cm"] == pytest.approx(5.0)
    assert row["train_success_rate"] == 0.5  # success at the last step only
    assert row["clipped_share"] == 0.25 and row["loss_actor"] == 1.5 and row["loss_value"] == 4.0
    without = CycleMetrics(has_object=False)
    without.add_round(batch, Normalizer())
    assert list(without.row()) == ["train_success_rate", "clipped_share", "loss_actor", "loss_value"]
    assert math.isnan(without.row()["loss_actor"])  # no update yet (the warm-up's rounds)


@pytest.mark.slow
def test_the_clipped_share_follows_the_normalisers_clip(tmp_path):
    # the indicator of inputs the clip flattens: nearly every transition at a clip of a hundredth
    # of a scale, none at a clip no input reaches
    common = ("task=Point2D", "goal_distribution=interval", "cycles=1")
    run_tiny(tmp_path, *common, "normalizer_clip=0.01", name="tight")
    run_tiny(tmp_path, *common, "normalizer_clip=1e6", name="wide")
    assert float(read_rows(tmp_path / "tight")[0]["clipped_share"]) > 0.9
    assert float(read_rows(tmp_path / "wide")[0]["clipped_share"]) == 0.0


@pytest.mark.slow
def test_workers_protocol_plays_episodes_side_by_side_in_one_batched_env(tmp_path):
    # 2 episodes per round, one target update and `updates_per_episode` updates per round
    result, out = run_tiny(tmp_path, "task=Point2D", "num_envs=2", "episodes_per_cycle=4")
    assert [int(r["env_steps"]) for r in read_rows(out)] == [300, 500]
    assert len(result["replay_buffer"]) == 500


def test_workers_presets_scale_the_batch_with_the_episodes_per_round():
    cfg = parse_config(["preset=FetchPush-workers"])
    assert (cfg.task, cfg.goal_distribution) == ("FetchPush", "interval")
    assert cfg.batch_size == cfg.num_envs * 256 and cfg.episodes_per_cycle % cfg.num_envs == 0
    # the paper's single-worker protocol stays the task's own preset
    assert parse_config(["preset=FetchPush"]).num_envs == 1


@pytest.mark.slow
@pytest.mark.parametrize("feed", ["episode", "buffer"])
def test_normalizer_feed(tmp_path, feed):
    result, _ = run_tiny(tmp_path, "task=Point2D", "cycles=1", f"normalizer_feed={feed}")
    normalizer = result["actor"].module.normalizer
    # 2 warm-up rounds + 2 training rounds of one 50-step episode each
    if feed == "episode":
        assert int(normalizer.observation.count) == 4 * 50
        assert int(normalizer.goal.count) == 2 * 4 * 50  # desired and achieved goals
    else:
        # one relabelled buffer sample (batch_size 32) per round: observations and next
        # observations, each with its goal
        assert int(normalizer.observation.count) == int(normalizer.goal.count) == 4 * 2 * 32


@pytest.mark.slow
def test_normalizer_clip_reaches_the_networks_inputs(tmp_path):
    result, _ = run_tiny(tmp_path, "task=Point2D", "cycles=1", "normalizer_clip=50")
    normalizer = result["actor"].module.normalizer
    assert normalizer.observation.clip == normalizer.goal.clip == 50.0
    far = normalizer.observation.loc + 20 * normalizer.observation.scale  # 20 scales out: kept, not clipped to 5
    assert torch.allclose(normalizer.observation(far), torch.full_like(far, 20.0), atol=1e-4)


@pytest.mark.parametrize(
    "override, message",
    [
        ("normalizer_feed=all", "normalizer_feed"),
        ("init=orthogonal", "init"),
        ("clip_placement=none", "clip_placement"),
        ("normalizer_clip=0", "normalizer_clip"),
    ],
)
def test_bad_reference_switch_is_rejected(override, message):
    with pytest.raises(ValueError, match=message):
        parse_config([override])


def _cli(*args, timeout=120):
    import subprocess
    import sys
    from pathlib import Path

    train_py = Path(__file__).resolve().parents[2] / "recipes" / "train.py"
    return subprocess.run([sys.executable, str(train_py), *args], capture_output=True, text=True, timeout=timeout)


def test_cli_help_lists_every_setting_with_its_default():
    from recipes.config import setting_names

    proc = _cli("--help")
    assert proc.returncode == 0
    lines = proc.stdout.splitlines()
    for name in setting_names():
        assert any(line.split()[:1] == [name] for line in lines), name
    assert any(line.split()[:2] == ["batch_size", "256"] for line in lines)
    assert "FetchPush-workers" in proc.stdout  # the presets are listed too


@pytest.mark.parametrize(
    "args, message",
    [
        (("cycels=3",), "did you mean 'cycles'"),
        (("cycles=-1", "cycles=1"), "cycles given more than once"),
        (("algo=sac",), "algo=sac: algo takes one of 'her', 'herdt', 'hgg'"),
        (("--verbose",), "key=value"),
    ],
)
def test_cli_bad_setting_is_one_line_and_exit_status_2(args, message):
    proc = _cli(*args, timeout=30)  # checked before the heavy imports: well within the timeout
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("error: ") and message in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.slow
def test_cli_refuses_an_existing_run_folder_in_one_line(tmp_path, finished_run):
    finished_run("task=Point2D", "cycles=1")
    proc = _cli("task=Point2D", f"out_dir={tmp_path / 'run'}", "progress=false")
    assert proc.returncode == 2 and "resume=true" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
@pytest.mark.fetch
@pytest.mark.parametrize("algo", ["her", "herdt"])
def test_point_maze_run_end_to_end(tmp_path, algo):
    pytest.importorskip("gymnasium_robotics")
    with pytest.warns(UserWarning, match="stored rewards differ"):  # the maze's own +1 / 0
        result, out = run_tiny(
            tmp_path,
            "task=PointMaze_UMaze-v3",
            f"algo={algo}",
            "cycles=1",
            "episodes_per_cycle=1",
            "test_rollouts=1",
            "warmup_steps=300",
        )
    rows = read_rows(out)
    assert [int(r["env_steps"]) for r in rows] == [600]  # 300-step episodes: 1 warm-up, 1 training
    rb = result["replay_buffer"]
    # the maze pays +1 / 0; the buffer holds one convention, SparseGoalReward(0.45)'s -1 / 0
    rewards = rb[: len(rb)]["next", "reward"].unique()
    assert set(rewards.tolist()) <= {-1.0, 0.0}
    if algo == "herdt":
        assert (out / "tree.txt").stat().st_size > 0
        assert torch.load(out / "warmup.pt", weights_only=True)["starts"].shape == (4, 2)


@pytest.mark.slow
def test_unknown_task_is_named_when_the_run_starts(tmp_path):
    from torchrl_herdt.envs.tasks import UnknownTaskError

    with pytest.raises(UnknownTaskError, match="unknown task 'FetchJump'.*register_task"):
        run_tiny(tmp_path, "task=FetchJump")
    with pytest.raises(UnknownTaskError, match="offers the goal distributions"):
        run_tiny(tmp_path, "task=PointMaze_UMaze-v3", "goal_distribution=interval")


@pytest.mark.slow
def test_damaged_run_folders_name_the_file_and_what_to_do(tmp_path):
    common = ("task=Point2D", "goal_distribution=interval")
    run_tiny(tmp_path, *common, "algo=herdt", "cycles=1")
    run = tmp_path / "run"
    (run / "warmup.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="warmup.pt is empty"):
        run_tiny(tmp_path, *common, "algo=herdt", "cycles=2", "resume=true")
    run_tiny(tmp_path, *common, "cycles=1", name="her")
    for folder in (tmp_path / "her").glob("replay_buffer-*"):
        shutil.rmtree(folder)
    with pytest.raises(CheckpointError, match="replay buffer .*replay_buffer-00001, which is missing.*another out_dir"):
        run_tiny(tmp_path, *common, "cycles=2", "resume=true", name="her")


@pytest.mark.slow
def test_a_finished_run_says_so_instead_of_redrawing(tmp_path, finished_run, capsys):
    finished_run("task=Point2D", "cycles=1")
    curves = tmp_path / "run" / "curves.png"
    stamp = curves.stat().st_mtime_ns
    capsys.readouterr()
    run_tiny(tmp_path, "task=Point2D", "cycles=1", "resume=true")
    assert "already complete (1 of 1 cycles)" in capsys.readouterr().out
    assert curves.stat().st_mtime_ns == stamp


def _interrupt_when(tmp_path, ready, *args):
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    train_py = Path(__file__).resolve().parents[2] / "recipes" / "train.py"
    # the child starts with Ctrl-C's default action even when the test runner ignores it (a
    # background job of a non-interactive shell does, and Python then raises no KeyboardInterrupt)
    proc = subprocess.Popen(
        [sys.executable, str(train_py), *args],
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while not ready() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err


@pytest.mark.slow
def test_ctrl_c_keeps_the_last_checkpoint_and_says_how_to_resume(tmp_path):
    out = tmp_path / "run"
    args = ["task=Point2D", "cycles=10000", *[a for a in TINY if not a.startswith("cycles=")], f"out_dir={out}"]
    code, err = _interrupt_when(tmp_path, lambda: (out / "metrics.csv").is_file(), *args)
    assert code == 130 and "Traceback" not in err, err
    assert "keeps the checkpoint of cycle" in err and f"out_dir={out} resume=true" in err
    cycle = int(err.split("checkpoint of cycle ")[1].split(".")[0])
    assert len(read_rows(out)) == cycle  # the interrupted cycle left nothing half-written
    run_tiny(tmp_path, "task=Point2D", f"cycles={cycle + 1}", "resume=true")
    assert len(read_rows(out)) == cycle + 1
    # before the first checkpoint there is nothing to resume
    early = tmp_path / "early"
    args = [
        "task=Point2D",
        "warmup_steps=1000000",
        *[a for a in TINY if not a.startswith("warmup_steps=")],
        f"out_dir={early}",
    ]
    code, err = _interrupt_when(tmp_path, lambda: (early / "config.yaml").is_file(), *args)
    assert code == 130 and "nothing to resume yet" in err, err


@pytest.mark.parametrize("n", [1, 4, 40])
def test_training_curves_tick_whole_cycles(tmp_path, monkeypatch, n):
    from recipes import plots

    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    history = [{"cycle": c, "success_rate": 0.5, "loss_value": 0.1, "loss_actor": 0.2} for c in range(1, n + 1)]
    plots.plot_training_curves(history, tmp_path / "curves.png")
    for ax in figures[0].axes:
        ticks = [t for t in ax.get_xticks() if ax.get_xlim()[0] <= t <= ax.get_xlim()[1]]
        assert ticks and all(float(t).is_integer() for t in ticks)


@pytest.mark.slow
def test_test_every_tests_every_kth_cycle_and_the_last(tmp_path):
    from recipes import sweep

    _, out = run_tiny(tmp_path, "task=Point2D", "cycles=5", "test_every=2")
    rows = sweep.read_metrics(out)
    tested = [int(r["cycle"]) for r in rows if r["success_rate"] == r["success_rate"]]  # not nan
    assert tested == [2, 4, 5] and len(rows) == 5
    assert (out / "curves.png").stat().st_size > 0
    assert sweep._last_tested(rows) == rows[-1]["success_rate"]
    assert sweep._last_tested(rows[:3]) == rows[1]["success_rate"]


@pytest.mark.slow
def test_csv_logger_is_torchrls_and_gets_every_row_across_a_resume(tmp_path):
    run_tiny(tmp_path, "task=Point2D", "logger=csv", "cycles=1")
    run_tiny(tmp_path, "task=Point2D", "logger=csv", "cycles=2", "resume=true")
    scalars = tmp_path / "run" / "logs" / "scalars"
    steps = [line.split(",")[0] for line in (scalars / "loss_value.csv").read_text().splitlines()]
    assert steps == ["1", "2"]  # one row per cycle, the resumed run's appended
    assert {p.stem for p in scalars.iterdir()} >= {"success_rate", "train_success_rate", "wall_s"}
    # logger=none: metrics.csv alone
    run_tiny(tmp_path, "task=Point2D", "logger=none", "cycles=1", name="plain")
    assert not (tmp_path / "plain" / "logs").exists()


@pytest.mark.slow
def test_wandb_logger_gets_the_rows_and_the_config_and_a_resume_continues_its_run(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    from recipes.config import config_hash
    from recipes.utils import make_logger

    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    common = ("task=Point2D", "logger=wandb", "wandb_project=tests")
    run_tiny(tmp_path, *common, "cycles=1")
    run_tiny(tmp_path, *common, "cycles=2", "resume=true")
    assert [int(r["cycle"]) for r in read_rows(tmp_path / "run")] == [1, 2]
    cfg = parse_config([*TINY, *common, "cycles=2", f"out_dir={tmp_path / 'run'}"])
    run_id = f"run-{config_hash(cfg)}"
    # both sessions of the run wrote to the one W&B run of its folder and configuration
    sessions = sorted((tmp_path / "run" / "wandb").glob("offline-run-*"))
    assert sessions and all(s.name.endswith(run_id) for s in sessions)
    logger = make_logger(cfg, tmp_path / "run", config_hash(cfg))
    try:
        assert logger.experiment.id == run_id
        assert logger.experiment.config["seed"] == cfg.seed and logger.experiment.config["herdt"]["num_tracks"] == 4
    finally:
        logger.experiment.finish()


@pytest.mark.slow
def test_herdt_with_one_goal_conditioned_tree_for_every_track(tmp_path):
    result, out = run_tiny(
        tmp_path, "task=Point2D", "goal_distribution=interval", "algo=herdt", "herdt.tree=goal_conditioned"
    )
    from torchrl_herdt.trees.tree import DecisionTree

    assert DecisionTree.load(out / "trees.pt").num_tracks == 1
    goals = torch.load(out / "curriculum-00002.pt", weights_only=True)
    assert sorted(goals["track"].tolist()) == [2, 3] or len(goals["track"]) == 2
    _assert_goals_in_track_boxes(out, goals)
    assert "goal-conditioned" in (out / "tree.txt").read_text()


@pytest.mark.slow
def test_async_evaluation_reports_the_success_rates_of_sync_evaluation(tmp_path):
    # same weights, same seeds: only when each test's number is known differs
    register_wide_point()
    common = ("task=WidePoint", "cycles=4", "test_rollouts=8")
    sync, _ = run_tiny(tmp_path, *common, name="sync")
    asynchronous, out = run_tiny(tmp_path, *common, "evaluation=async", name="async")
    rates = [row["success_rate"] for row in sync["history"]]
    assert [row["success_rate"] for row in asynchronous["history"]] == rates
    # and the training is the same run: the test env's place does not touch its random streams
    untimed = lambda history: [{k: v for k, v in row.items() if not k.endswith("_s")} for row in history]
    assert untimed(asynchronous["history"]) == untimed(sync["history"])
    assert len(set(rates)) > 1  # the tests tell the cycles apart, so the comparison can fail
    assert [float(r["success_rate"]) for r in read_rows(out)] == rates
    assert torch.load(out / "checkpoint.pt", weights_only=False)["pending_tests"] == {}  # the last cycle waited


@pytest.mark.slow
@pytest.mark.parametrize("evaluation", ["sync", "async"])
def test_a_test_pending_at_the_checkpoint_is_played_on_resume(tmp_path, evaluation):
    # an evaluation=async run stopped while its last test was still being played: the checkpoint
    # keeps that test's weights and seed, and the resumed run fills in the row
    from recipes.utils import episode_seed
    from torchrl_herdt.checkpoint import load_checkpoint, save_checkpoint

    common = ("task=Point2D", "goal_distribution=standard", "test_rollouts=8")
    first, out = run_tiny(tmp_path, *common, "cycles=2", "evaluation=async")
    ckpt = load_checkpoint(out / "checkpoint.pt")
    rate = ckpt["history"][1]["success_rate"]
    ckpt["history"][1]["success_rate"] = float("nan")
    seed = episode_seed(parse_config([*common, "seed=0"]), 1, 1)
    ckpt["pending_tests"] = {2: {"seed": seed, "weights": first["actor"].state_dict()}}
    save_checkpoint(out / "checkpoint.pt", ckpt)
    resumed, _ = run_tiny(tmp_path, *common, "cycles=3", f"evaluation={evaluation}", "resume=true")
    assert resumed["history"][1]["success_rate"] == rate
    assert [int(r["cycle"]) for r in read_rows(out)] == [1, 2, 3]


@pytest.mark.slow
def test_async_evaluation_logs_each_success_rate_once_at_its_cycle(tmp_path, monkeypatch):
    # the logger gets a test's rate when it arrives, at the cycle it belongs to, never a
    # placeholder for a test still being played
    from recipes import train as recipe

    logged = []

    class Recorder:
        def log_scalar(self, key, value, step):
            logged.append((key, value, step))

    monkeypatch.setattr(recipe, "make_logger", lambda *args: Recorder())
    register_wide_point()
    result, _ = run_tiny(tmp_path, "task=WidePoint", "cycles=4", "test_rollouts=8", "evaluation=async")
    rates = sorted((step, value) for key, value, step in logged if key == "success_rate")
    assert rates == [(row["cycle"], pytest.approx(row["success_rate"], abs=1e-4)) for row in result["history"]]
    assert sorted(step for key, _, step in logged if key == "loss_value") == [1, 2, 3, 4]
