"""Sweeps through hydra's launchers, and the aggregation of the runs they leave."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from recipes import sweep
from recipes.config import MAX_JOB_DIR_BYTES, config_dict
from tests.recipes.tiny_config import PLAIN, TINY, read_rows

TRAIN = Path(__file__).resolve().parents[2] / "recipes" / "train.py"
# a Point2D run of a few seconds per job (the task's override as a sweep job sees it)
SWEEP_TINY = [a for a in TINY if not a.startswith(("cycles=", "herdt."))] + [
    "task=Point2D",
    "goal_distribution=interval",
]


def _cycles(out_dir):
    return [int(r["cycle"]) for r in read_rows(out_dir)]


def _rows(out_dir):
    return [{k: v for k, v in r.items() if not k.endswith(("time_s", "wall_s"))} for r in read_rows(out_dir)]


def _multirun(*args, cwd, timeout=600):
    proc = subprocess.run(
        [sys.executable, str(TRAIN), "--multirun", *SWEEP_TINY, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def _jobs(root):
    return sorted(p.parent for p in root.glob("*/config.yaml"))


@pytest.mark.slow
def test_joblib_multirun_resumes_a_killed_sweep_and_aggregates(tmp_path, capsys):
    root = tmp_path / "sweep"
    args = [
        "algo=her,herdt",
        "seed=0",
        "cycles=4",
        f"out_dir={root}",
        "resume=auto",
        "hydra/launcher=joblib",
        "hydra.launcher.n_jobs=2",
    ]
    # kill the whole sweep (launcher and both jobs) once a job has written its first checkpoint
    proc = subprocess.Popen(
        [sys.executable, str(TRAIN), "--multirun", *SWEEP_TINY, *args],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        start_new_session=True,
    )
    deadline = time.time() + 300
    while not list(root.glob("*/checkpoint.pt")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(30)
    before = {job.name: _rows(job) for job in _jobs(root) if (job / "metrics.csv").is_file()}
    assert before, "no job got to its first checkpoint"
    # resubmitting the same command continues every job from its checkpoint (a job that never
    # wrote one starts) into the same folders, named by the job's overrides
    _multirun(*args, cwd=tmp_path)
    jobs = _jobs(root)
    assert [j.name.split(",")[0] for j in jobs] == ["algo=her", "algo=herdt"]
    for job in jobs:
        assert _cycles(job) == [1, 2, 3, 4]
        if job.name in before:  # the cycles finished before the kill are kept, not replayed
            assert _rows(job)[: len(before[job.name])] == before[job.name]
    capsys.readouterr()
    sweep.main(["--root", str(root)])
    table = capsys.readouterr().out
    rows = [line.split(" | ") for line in table.splitlines() if line.startswith("| Point2D")]
    assert [r[0] for r in rows] == ["| Point2D (interval)"] * 2  # the goal distribution is named
    assert [r[1] for r in rows] == ["her-single", "herdt-single"] and [r[3] for r in rows] == ["4", "4"]
    assert (root / "success.png").stat().st_size > 0 and (root / "table.md").read_text() == table.rstrip("\n") + "\n"


@pytest.mark.slow
def test_submitit_local_multirun_runs_each_job_in_its_own_process_and_resubmits(tmp_path):
    root = tmp_path / "sweep"
    # with the herdt settings too, the jobs' override names are longer than a folder name may be
    herdt = [a for a in TINY if a.startswith("herdt.")]
    common = ["seed=0,1", f"out_dir={root}", "resume=auto", "hydra/launcher=submitit_local", *herdt]
    _multirun(*common, "cycles=1", cwd=tmp_path)
    first = {job.name: _rows(job) for job in _jobs(root)}
    assert len(first) == 2 and all(len(name.encode()) <= MAX_JOB_DIR_BYTES for name in first)
    seeds = sorted(yaml.safe_load((root / name / "config.yaml").read_text())["seed"] for name in first)
    assert seeds == [0, 1]
    _multirun(*common, "cycles=2", cwd=tmp_path)
    for job in _jobs(root):
        assert _cycles(job) == [1, 2] and _rows(job)[:1] == first[job.name]
    # the two seeds' runs differ: each job got its own overrides
    a, b = (_rows(job)[0] for job in _jobs(root))
    assert a["loss_value"] != b["loss_value"]


def test_multirun_checks_the_keys_before_launching_anything(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(TRAIN), "--multirun", "cycels=1,2"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "did you mean 'cycles'" in proc.stderr and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists()


def _fake_runs(root, task, curves, **settings):
    """Run folders (one seed per label) with the given success curves; each label is a run
    whose config has ``algo`` = the label, or, for ``nK``, HERDT with ``herdt.n_recursive`` K."""
    for label, curve in curves.items():
        algo, extra = (
            (label, {}) if label in ("her", "herdt") else ("herdt", {"herdt": {"n_recursive": int(label[1:])}})
        )
        out = root / f"{task}-{label}-seed0"
        out.mkdir(parents=True)
        lines = ["cycle,env_steps,success_rate"] + [f"{c},{2500 * c},{s}" for c, s in enumerate(curve, 1)]
        (out / "metrics.csv").write_text("\n".join(lines) + "\n")
        config = {
            "task": task,
            "algo": algo,
            "seed": 0,
            "goal_distribution": "interval",
            "num_envs": 1,
            "herdt": {"n_recursive": 1},
            **settings,
            **extra,
        }
        (out / "config.yaml").write_text(yaml.safe_dump(config))


def test_labels_are_the_protocol_and_the_settings_that_vary(tmp_path):
    _fake_runs(tmp_path, "FetchPush", {"her": [0.0], "herdt": [0.1], "n2": [0.2]})
    labels = sorted(r["label"] for r in sweep.discover_runs(tmp_path))
    # the HER run has no curriculum settings; the two HERDT runs differ in n_recursive
    assert labels == ["her-single", "herdt-single,herdt.n_recursive=1", "herdt-single,herdt.n_recursive=2"]


def test_labels_compare_the_runs_of_a_panel_across_roots(tmp_path):
    # the default HERDT run in one root, a variant in another: each label says which is which,
    # and a panel of another task (its own settings) does not add words to them
    _fake_runs(tmp_path / "a", "FetchPush", {"her": [0.0], "herdt": [0.1]})
    _fake_runs(tmp_path / "b", "FetchPush", {"n2": [0.2]})
    _fake_runs(tmp_path / "c", "FetchReach", {"n3": [0.3]})
    labels = {(r["task"], r["label"]) for r in sweep.discover_runs([tmp_path / "a", tmp_path / "b", tmp_path / "c"])}
    assert labels == {
        ("FetchPush", "her-single"),
        ("FetchPush", "herdt-single,herdt.n_recursive=1"),
        ("FetchPush", "herdt-single,herdt.n_recursive=2"),
        ("FetchReach", "herdt-single"),
    }


def test_runs_tested_at_another_cadence_are_seeds_of_one_arm(tmp_path):
    # seed 0 tested every 2nd cycle, seed 1 every 5th: the same arm, so one label (and one row)
    _fake_runs(tmp_path / "a", "FetchPush", {"her": [0.0]}, test_every=2)
    _fake_runs(tmp_path / "b", "FetchPush", {"her": [0.0]}, test_every=5, seed=1)
    runs = sweep.discover_runs([tmp_path / "a", tmp_path / "b"])
    assert sorted((r["label"], r["seed"]) for r in runs) == [("her-single", 0), ("her-single", 1)]


def test_cycles_to_level_is_a_censored_median():
    reached = [
        {"cycle": c, "env_steps": 100 * c, "success_rate": s, "wall_s": 60.0 * c}
        for c, s in [(1, 0.2), (2, 0.6), (3, 0.95)]
    ]
    never = [{"cycle": c, "env_steps": 100 * c, "success_rate": 0.0, "wall_s": 60.0 * c} for c in (1, 2, 3)]
    assert sweep.first_cycle_at(reached, 0.5) == (2, 200, 2.0)  # the third entry: wall minutes
    assert sweep.first_cycle_at(never, 0.5) is None
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, reached, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "3"  # two of three seeds got there
    assert sweep._median_or_miss(hits, 2, 3, digits=0) == "3"
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, never, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "not reached in 3"
    # half the seeds short of the level: the median rests on one of them (the paper table's "> x")
    hits = [sweep.first_cycle_at(r, 0.5) for r in (reached, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "not reached in 3"
    assert sweep._median_or_miss(hits * 2 + [hits[0]], 1, 3) == "200"
    # runs without the wall_s column: no wall time, not a miss
    old_run = [{k: v for k, v in row.items() if k != "wall_s"} for row in reached]
    assert sweep._median_or_miss([sweep.first_cycle_at(old_run, 0.5)], 2, 3, digits=0) == "-"


def test_aggregate_selects_variants_and_cuts_cycles(tmp_path):
    root = tmp_path / "abl"
    _fake_runs(root, "FetchPush", {"n1": [0.1, 0.6, 0.95], "n2": [0.0, 0.2, 0.5], "her": [0.0, 0.0, 0.0]})
    n1, n2 = "herdt-single,herdt.n_recursive=1", "herdt-single,herdt.n_recursive=2"
    table = sweep.aggregate(root, labels=[n2, n1], name="fig7", max_cycles=2)
    rows = [row.split(" | ") for row in table.splitlines() if row.startswith("| FetchPush")]
    assert [r[1] for r in rows] == [n2, n1]
    assert [r[3] for r in rows] == ["2", "2"]
    assert rows[1][5:7] == ["2", "not reached in 2"]  # n1: 0.5 at cycle 2, 0.9 only at cycle 3 (cut)
    assert (root / "fig7.png").exists() and (root / "fig7.md").read_text() == table
    with pytest.raises(ValueError, match="no runs labelled"):
        sweep.aggregate(root, labels=["n3"])


def test_table_gives_the_speed_up_over_her_of_the_same_protocol(tmp_path):
    root = tmp_path / "push"
    # HERDT: 0.5 at cycle 2 (5,000 env steps), 0.9 at cycle 3; HER: 0.5 at cycle 4, 0.9 never (4 cycles run)
    _fake_runs(root, "FetchPush", {"herdt": [0.1, 0.6, 0.95, 0.9], "her": [0.0, 0.1, 0.2, 0.5]})
    _fake_runs(tmp_path / "workers", "FetchPush", {"n2": [0.6, 0.9]}, num_envs=8)
    table = sweep.aggregate([root, tmp_path / "workers"], out=tmp_path)
    ratio = {r.split(" | ")[1]: r.split(" | ")[10] for r in table.splitlines() if r.startswith("| FetchPush")}
    # env steps HER / HERDT: 10,000 / 5,000 to 0.5; to 0.9 at least HER's budget over HERDT's 7,500
    # (n_recursive differs only between the two protocols, whose names tell the arms apart)
    assert ratio["herdt-single"] == "2.00 / > 1.33"
    assert ratio["her-single"] == "-"
    assert ratio["herdt-workers8"] == "-"  # no HER run of that protocol to compare with


def test_the_table_gives_the_range_over_seeds_beside_the_median(tmp_path):
    # seed 0: 0.5 at cycle 2, 0.9 at 3; seed 1: 0.5 at cycle 1, never 0.9; seed 2: never 0.5
    for seed, curve in enumerate([[0.0, 0.6, 0.9], [0.6, 0.6, 0.6], [0.0, 0.0, 0.0]]):
        _fake_runs(tmp_path / f"s{seed}", "FetchPush", {"her": curve}, seed=seed)
    table = sweep.aggregate([tmp_path / f"s{seed}" for seed in range(3)], out=tmp_path)
    row = [r.split(" | ") for r in table.splitlines() if r.startswith("| FetchPush")][0]
    assert row[2] == "3"
    assert row[5:9] == [
        "2 [1-not reached]",
        "not reached in 3 [3-not reached]",
        "5000 [2500-not reached]",
        "not reached in 3 [7500-not reached]",
    ]
    # one seed: the median alone
    one = sweep.aggregate(tmp_path / "s0", name="one")
    assert [r.split(" | ") for r in one.splitlines() if r.startswith("| FetchPush")][0][5:7] == ["2", "3"]


def test_the_table_reports_the_levels_it_is_asked_for(tmp_path):
    # HER passes 0.5 at cycle 2, 0.8 at 3, 0.9 at 5; HERDT 0.5 at 1, 0.8 at 2, 0.9 never
    _fake_runs(tmp_path, "FetchPush", {"her": [0.0, 0.5, 0.8, 0.85, 0.9], "herdt": [0.5, 0.8, 0.85, 0.85, 0.85]})
    table = sweep.aggregate(tmp_path, levels=[0.9, 0.5, 0.8])  # any order: the columns ascend
    header, _, *rows = table.splitlines()
    columns = header.split(" | ")
    assert columns[5:11] == [
        f"{what} to {level} (median [range])" for what in ("cycles", "env steps") for level in (0.5, 0.8, 0.9)
    ]
    assert columns[11:13] == ["wall min to 0.5 / 0.8 / 0.9 (median)", "HER / this, env steps to 0.5 / 0.8 / 0.9"]
    cells = {r.split(" | ")[1]: r.split(" | ") for r in rows}
    assert cells["her-single"][5:8] == ["2", "3", "5"]
    assert cells["herdt-single"][5:11] == ["1", "2", "not reached in 5", "2500", "5000", "not reached in 5"]
    assert cells["herdt-single"][12] == "2.00 / 1.50 / < 1.00"
    # the default stays 0.5 and 0.9, and a level that is not a success rate is an error
    assert "to 0.8" not in sweep.aggregate(tmp_path, name="default")
    for bad in ([], [0.5, 1.5], [0.0], [0.5, 0.5]):
        with pytest.raises(ValueError, match="levels must be distinct test-success rates"):
            sweep.aggregate(tmp_path, levels=bad)


def test_aggregate_keeps_only_the_requested_seeds(tmp_path):
    root = tmp_path / "abl"
    _fake_runs(root, "FetchPush", {"herdt": [0.1, 0.6]})
    seed1 = root / "FetchPush-herdt-seed1"
    seed1.mkdir()
    (seed1 / "metrics.csv").write_text("cycle,env_steps,success_rate\n1,2500,1.0\n")
    config = yaml.safe_load((root / "FetchPush-herdt-seed0" / "config.yaml").read_text())
    (seed1 / "config.yaml").write_text(yaml.safe_dump({**config, "seed": 1}))
    seeds_and_final = lambda table: [r.split(" | ")[2:5] for r in table.splitlines() if r.startswith("| FetchPush")]
    assert seeds_and_final(sweep.aggregate(root)) == [["2", "1", "0.55"]]  # both seeds, cut to 1 cycle
    assert seeds_and_final(sweep.aggregate(root, seeds=[0])) == [["1", "2", "0.60"]]


def test_aggregate_keeps_only_the_requested_tasks(tmp_path, monkeypatch):
    root = tmp_path / "mixed"
    _fake_runs(root, "FetchPush", {"her": [0.0, 0.1]})
    _fake_runs(root, "FetchSlide", {"her": [0.2, 0.3]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves))
    tasks = lambda table: [r.split(" | ")[0] for r in table.splitlines() if r.startswith("| Fetch")]
    assert tasks(sweep.aggregate(root)) == ["| FetchPush (interval)", "| FetchSlide (interval)"]
    assert tasks(sweep.aggregate(root, tasks=["FetchSlide"])) == ["| FetchSlide (interval)"]
    assert list(drawn["curves"]) == ["FetchSlide (interval)"]  # one panel
    with pytest.raises(ValueError, match="no runs of \\['FetchReach'\\]"):
        sweep.aggregate(root, tasks=["FetchReach"])


def test_aggregate_keeps_only_the_requested_goal_distributions(tmp_path, monkeypatch):
    # a figure of standard-goal runs from roots that also hold interval runs of the same task
    _fake_runs(tmp_path / "a", "FetchPush", {"her": [0.0, 0.1]}, goal_distribution="standard")
    _fake_runs(tmp_path / "b", "FetchPush", {"her": [0.2, 0.3], "herdt": [0.4, 0.5]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves))
    rows = lambda table: [r.split(" | ")[:2] for r in table.splitlines() if r.startswith("| Fetch")]
    roots = [tmp_path / "a", tmp_path / "b"]
    assert rows(sweep.aggregate(roots, out=tmp_path, goals=["standard"])) == [["| FetchPush (standard)", "her-single"]]
    assert list(drawn["curves"]) == ["FetchPush (standard)"]
    assert len(rows(sweep.aggregate(roots, out=tmp_path, goals=["interval"]))) == 2
    with pytest.raises(ValueError, match="no runs on goal distributions \\['maze'\\]"):
        sweep.aggregate(roots, out=tmp_path, goals=["maze"])


def test_aggregate_plots_another_column_and_keeps_the_table_on_test_success(tmp_path, monkeypatch):
    root = tmp_path / "abl"
    _fake_runs(root, "FetchPush", {"herdt": [0.1, 0.6, 0.95]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves, **kw))
    table = sweep.aggregate(root, metric="env_steps", name="steps")
    assert drawn["curves"] == {"FetchPush (interval)": {"herdt-single": [[2500.0, 5000.0, 7500.0]]}}
    assert drawn["ylim"] is None and drawn["ylabel"] == "env_steps"  # not a rate: the axis follows the data
    # the x-axis is env steps (protocols whose cycles differ in size compare on one axis)
    assert drawn["steps"] == {"FetchPush (interval)": {"herdt-single": [2500.0, 5000.0, 7500.0]}}
    assert table.splitlines()[2].split(" | ")[4] == "0.95"  # final test success, whatever the figure shows
    sweep.aggregate(root, metric="success_rate")
    assert drawn["ylim"] == (-0.02, 1.02) and drawn["ylabel"] == "test success rate"
    with pytest.raises(ValueError, match="logs no 'curriculum_q'"):
        sweep.aggregate(root, metric="curriculum_q")


def test_aggregate_joins_several_roots_into_one_figure(tmp_path, capsys):
    _fake_runs(tmp_path / "push", "FetchPush", {"her": [0.0, 0.1], "herdt": [0.2, 0.9]})
    _fake_runs(tmp_path / "reach", "FetchReach", {"her": [0.5, 1.0], "herdt": [0.9, 1.0]})
    out = tmp_path / "all"
    sweep.main(["--root", str(tmp_path / "push"), str(tmp_path / "reach"), "--out", str(out), "--name", "fig6"])
    rows = [r.split(" | ")[:2] for r in capsys.readouterr().out.splitlines() if r.startswith("| Fetch")]
    assert rows == [
        ["| FetchPush (interval)", "her-single"],
        ["| FetchPush (interval)", "herdt-single"],
        ["| FetchReach (interval)", "her-single"],
        ["| FetchReach (interval)", "herdt-single"],
    ]
    assert (out / "fig6.png").stat().st_size > 0 and (out / "fig6.md").is_file()
    assert not (tmp_path / "push" / "fig6.md").exists()  # nothing written into the sweeps themselves
    with pytest.raises(ValueError, match="needs `out`"):
        sweep.aggregate([tmp_path / "push", tmp_path / "reach"])
    with pytest.raises(FileNotFoundError, match="no run folders"):
        sweep.aggregate([tmp_path / "push", tmp_path], out=out)
    with pytest.raises(SystemExit):  # several roots need --out
        sweep.main(["--root", str(tmp_path / "push"), str(tmp_path / "reach")])


def test_panels_name_the_goal_distribution_and_the_protocol_names_the_replay():
    from omegaconf import OmegaConf

    assert sweep.panel_name("FetchPush", None) == "FetchPush"
    assert sweep.panel_name("FetchPush", OmegaConf.create({"goal_distribution": "interval"})) == "FetchPush (interval)"
    # energy replay is one of the levers a figure compares on the task's panel
    energy = OmegaConf.create({"goal_distribution": "interval", "replay_priority": "energy"})
    assert sweep.panel_name("FetchPush", energy) == "FetchPush (interval)"
    assert sweep.protocol_name(energy) == "single-energy"


def test_protocol_names_say_workers_and_every_non_default_lever():
    from omegaconf import OmegaConf

    from recipes.config import parse_config

    settings = lambda *overrides: OmegaConf.structured(parse_config(list(overrides)))
    assert sweep.protocol_name(settings("task=Point2D")) == "single"
    assert sweep.protocol_name(settings("task=FetchPush", "settings=plain")) == "single"
    assert sweep.protocol_name(settings("preset=FetchPush", *PLAIN)) == "single"
    assert sweep.protocol_name(settings("preset=FetchPush")) == "single-bufferfeed-xavier-bootclip-energy"
    assert sweep.protocol_name(settings("preset=FetchPush-workers", *PLAIN)) == "workers8"
    levers = settings(
        "preset=FetchPush-workers",
        "normalizer_feed=buffer",
        "init=xavier",
        "clip_placement=bootstrap",
        "replay_priority=energy",
        "seed=2",
        "goal_distribution=standard",
    )
    assert sweep.run_name(levers) == "FetchPush-standard-her-workers8-bufferfeed-xavier-bootclip-energy-seed2"
    assert sweep.run_name(settings("preset=FetchPush-workers", *PLAIN, "normalizer_clip=100")) == (
        "FetchPush-interval-her-workers8-clip100-seed0"
    )
    assert sweep.protocol_name(settings("preset=FetchPush-workers", *PLAIN, "normalizer_clip=5")) == "workers8"


def test_herdt_variants_are_published_under_folders_of_their_own():
    from recipes.config import parse_config

    def name(*overrides):
        cfg = OmegaConf.structured(
            parse_config(["preset=FetchPush-workers", *PLAIN, "goal_distribution=interval", *overrides])
        )
        return sweep.run_name(cfg)

    assert name("algo=herdt") == "FetchPush-interval-herdt-workers8-seed0"
    assert name("algo=herdt", "herdt.q_scale=10", "herdt.anchor=episode") == (
        "FetchPush-interval-herdt,q_scale=10.0,anchor=episode-workers8-seed0"
    )
    # a HER run's curriculum settings are not part of what it is
    assert name("algo=her", "herdt.q_scale=10") == "FetchPush-interval-her-workers8-seed0"


@pytest.mark.slow
def test_published_runs_aggregate_from_the_committed_files_alone(tmp_path, capsys):
    from recipes.config import parse_config
    from recipes.train import train

    run = tmp_path / "runs" / "Point2D-her-seed0"
    train(
        parse_config(
            [
                *TINY,
                "task=Point2D",
                "goal_distribution=interval",
                "num_envs=2",
                "episodes_per_cycle=2",
                f"out_dir={run}",
            ]
        )
    )
    learning = tmp_path / "learning"
    # a run outside any repository would commit a machine's path: refused, nothing written
    with pytest.raises(ValueError, match="lies in no git repository"):
        sweep.publish([run], learning)
    assert not learning.exists()
    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    sweep.main(["--root", str(learning), "--publish", str(run)])
    published = learning / "Point2D-interval-her-workers2-seed0"
    assert sorted(p.name for p in published.iterdir()) == ["config.yaml", "metrics.csv"]
    assert published.joinpath("metrics.csv").read_text() == (run / "metrics.csv").read_text()
    # the copy names its run folder relative to the repository, and says the rest as the run did
    assert OmegaConf.load(published / "config.yaml").out_dir == "runs/Point2D-her-seed0"
    assert (
        published.joinpath("config.yaml").read_text().replace("out_dir: runs/", f"out_dir: {tmp_path}/runs/")
        == (run / "config.yaml").read_text()
    )
    capsys.readouterr()
    table = sweep.aggregate(learning, out=tmp_path / "figures", name="point")
    rows = [r.split(" | ")[:3] for r in table.splitlines() if r.startswith("| Point2D")]
    assert rows == [["| Point2D (interval)", "her-workers2", "1"]]
    assert (tmp_path / "figures" / "point.png").stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="not a training run"):
        sweep.publish([tmp_path], learning)


def _indicator_run(root, num_envs, seed, steps_per_cycle, rows):
    """A run folder whose metrics.csv has the leading indicators: ``rows`` of
    (moved_5cm, towards_goal_cm, train_success_rate, success_rate) per cycle."""
    out = root / f"FetchPush-{num_envs}-seed{seed}"
    out.mkdir(parents=True)
    lines = ["cycle,env_steps,success_rate,train_success_rate,moved_5cm,towards_goal_cm"]
    lines += [
        f"{c},{steps_per_cycle * c},{test},{train},{moved},{towards}"
        for c, (moved, towards, train, test) in enumerate(rows, 1)
    ]
    (out / "metrics.csv").write_text("\n".join(lines) + "\n")
    config = {"task": "FetchPush", "algo": "her", "seed": seed, "goal_distribution": "standard", "num_envs": num_envs}
    (out / "config.yaml").write_text(yaml.safe_dump(config))


def test_the_indicator_table_compares_protocols_at_equal_env_steps(tmp_path, capsys):
    nan = float("nan")
    # the single worker's cycles are 2,500 env steps, the workers protocol's 2,400
    _indicator_run(tmp_path, 1, 0, 2500, [(0.1, -1.0, 0.0, 0.2), (0.3, 3.0, 0.2, nan), (0.5, 5.0, 0.4, 0.6)])
    _indicator_run(tmp_path, 8, 0, 2400, [(0.2, 1.0, 0.1, 0.0), (0.4, 2.0, 0.3, 0.4), (0.9, 9.0, 0.9, 1.0)])
    # a second workers seed that stopped after one cycle counts only where it ran that far
    _indicator_run(tmp_path, 8, 1, 2400, [(0.6, 5.0, 0.5, 0.8)])
    table = sweep.indicator_table(tmp_path, at=[7200, 2400], window=5000, name="ind")
    assert (tmp_path / "ind.md").read_text() == table
    rows = [r.split(" | ")[1:] for r in table.splitlines()[2:]]
    assert rows == [
        ["her-single", "2,400", "1", "-", "-", "-", "- |"],  # no cycle of it ended in (-2,600, 2,400]
        ["her-single", "7,200", "1", "0.20", "+1.0", "0.10", "0.20 |"],  # cycles 1-2; the untested one skipped
        ["her-workers8", "2,400", "2", "0.40", "+3.0", "0.30", "0.40 |"],  # both seeds' cycle 1
        ["her-workers8", "7,200", "1", "0.50", "+4.0", "0.43", "0.47 |"],  # seed 0's cycles 1-3 (2,400 to 7,200)
    ]
    # beyond every run's end: no seed, no numbers
    assert sweep.indicator_table(tmp_path, at=[10_000]).splitlines()[2].endswith("| 0 | - | - | - | - |")
    for bad in ([], [0], [5000, 5000]):
        with pytest.raises(ValueError, match="indicator steps must be distinct positive"):
            sweep.indicator_table(tmp_path, at=bad)
    # the command line writes and prints the same table
    sweep.main(["--root", str(tmp_path), "--indicators-at", "7200", "2400", "--window", "5000", "--name", "cli"])
    assert capsys.readouterr().out.strip() == table.strip()
    assert (tmp_path / "cli.md").read_text() == table


def test_aggregate_over_runs_that_test_every_kth_cycle(tmp_path, monkeypatch):
    nan = float("nan")
    root = tmp_path / "sparse"
    _fake_runs(root, "FetchPush", {"her": [nan, 0.2, nan, 0.6, nan]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves))
    row = [r.split(" | ") for r in sweep.aggregate(root).splitlines() if r.startswith("| FetchPush")][0]
    assert row[4] == "0.60"  # final: the last tested cycle
    assert row[5] == "4"  # 0.5 first reached at cycle 4
    # and the band figure draws the tested cycles only
    monkeypatch.undo()
    sweep.aggregate(root, name="drawn")
    assert (root / "drawn.png").stat().st_size > 0


def test_a_setting_a_config_predates_counts_at_its_default(tmp_path):
    # two HER runs written before normalizer_clip existed, one with it at 100: the new run is an
    # arm of its own (label and folder), not a third seed of the old ones
    _fake_runs(tmp_path / "old", "FetchPush", {"her": [0.0]})
    _fake_runs(tmp_path / "old1", "FetchPush", {"her": [0.0]}, seed=1)
    _fake_runs(tmp_path / "new", "FetchPush", {"her": [0.5]}, normalizer_clip=100.0)
    runs = sweep.discover_runs([tmp_path / "old", tmp_path / "old1", tmp_path / "new"])
    assert sorted((r["label"], r["seed"]) for r in runs) == [
        ("her-single", 0),
        ("her-single", 1),
        ("her-single-clip100", 0),
    ]
    # and the same run at the default clip is one of the old arm's
    _fake_runs(tmp_path / "default", "FetchPush", {"her": [0.0]}, normalizer_clip=5.0, seed=2)
    runs = sweep.discover_runs([tmp_path / "old", tmp_path / "default"])
    assert sorted((r["label"], r["seed"]) for r in runs) == [("her-single", 0), ("her-single", 2)]


@pytest.mark.parametrize("algo, exploration", [("ddpg", {"action_noise": 0.2}), ("sac", {"ent_coef": "auto"})])
def test_the_sb3_peers_runs_figure_beside_the_recipes(tmp_path, algo, exploration):
    # benchmarks/bench_sb3_learning.py writes its settings under the recipe's names: its run is
    # an arm of the recipe's panel, labelled by its algorithm, published under a folder of its own
    import importlib.util

    from recipes.config import parse_config

    spec = importlib.util.spec_from_file_location(
        "bench_sb3_learning", Path(__file__).parents[2] / "benchmarks" / "bench_sb3_learning.py"
    )
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    args = bench.parse_args(["--out", str(tmp_path / "sb3"), "--seed", "1", "--algo", algo])
    config = {
        "algo": f"sb3-{algo}-her",
        "tau": 0.05,
        "gamma": 0.98,
        "learning_rate": 1e-3,
        "net_arch": [256] * 3,
        "n_sampled_goal": 4,
        **exploration,
        "versions": {"torch": "2"},
    }
    # the run's own exploration setting is recorded, the other algorithm's is not
    assert bench.sweep_config(args, config)["sb3"].keys() & {"action_noise", "ent_coef"} == exploration.keys()
    for name, settings in {
        "sb3": bench.sweep_config(args, config),
        "her": config_dict(parse_config(["preset=FetchPush-workers", "settings=plain", "goal_distribution=standard"])),
    }.items():
        (tmp_path / name).mkdir(exist_ok=True)
        (tmp_path / name / "config.yaml").write_text(yaml.safe_dump(settings))
        (tmp_path / name / "metrics.csv").write_text("cycle,env_steps,success_rate\n1,12400,0.1\n")
    runs = sorted((r["label"], r["seed"]) for r in sweep.discover_runs(tmp_path))
    assert runs == [("her-workers8", 0), (f"sb3-{algo}-her-workers8", 1)]
    (tmp_path / ".git").mkdir()  # a repository root: publishing stores run folders relative to it
    (published,) = sweep.publish([tmp_path / "sb3"], tmp_path / "learning")
    assert published.name == f"FetchPush-standard-sb3-{algo}-her-workers8-seed1"


def _benchmark_figures():
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        "benchmark_figures", Path(__file__).parents[2] / "benchmarks" / "figures.py"
    )
    figures = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = figures  # its dataclass looks its module up there
    spec.loader.exec_module(figures)
    return figures


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_every_figure_of_the_results_redraws_from_the_committed_data(tmp_path, monkeypatch):
    # benchmarks/figures.py is what RESULTS.md's learning figures are drawn from: each entry still
    # finds its runs (a relabelled arm or a moved folder fails here) and gives the committed table
    figures = _benchmark_figures()
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: None)
    monkeypatch.setattr(sweep.plots, "plot_curriculum", lambda history, path, **kw: None)
    committed = figures.FIGURE_DIR
    for name, figure in figures.FIGURES.items():
        table = figure.draw(name, out=tmp_path)
        assert table == (committed / f"{name}.md").read_text(), f"{name}: rerun python benchmarks/figures.py {name}"
        assert all((committed / f"{name}{suffix}").is_file() for suffix in figure.files)
    # the report and its study pages (benchmarks/studies/*.md, which link ../figures/...) together
    pages = [committed.parent / "RESULTS.md", *sorted((committed.parent / "studies").glob("*.md"))]
    results = "\n".join(page.read_text() for page in pages)
    unshown = [name for name, figure in figures.FIGURES.items() if f"figures/{name}{figure.files[0]}" not in results]
    assert not unshown, f"neither RESULTS.md nor a study page shows {unshown}"


def test_benchmark_figures_rejects_an_unknown_name(capsys):
    with pytest.raises(SystemExit):
        _benchmark_figures().main(["push_nowhere"])
    assert "unknown figure 'push_nowhere'" in capsys.readouterr().err


def test_committed_runs_name_their_folders_relative_to_the_repository():
    learning = Path(__file__).resolve().parents[2] / "benchmarks" / "learning"
    configs = sorted(learning.glob("*/*/config.yaml"))
    absolute = [
        str(c.relative_to(learning)) for c in configs if Path(str(OmegaConf.load(c).get("out_dir") or "")).is_absolute()
    ]
    assert configs and not absolute, f"machine paths in {absolute}"
