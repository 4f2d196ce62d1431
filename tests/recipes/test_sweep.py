"""The multi-seed runner: plans a grid, runs it resumably, aggregates figures and a table."""
from __future__ import annotations

import csv
import json

import pytest

from recipes import sweep
from tests.recipes.tiny_config import TINY

pytestmark = pytest.mark.slow  # sweeps of training runs


def _cycles(out_dir):
    with open(out_dir / "metrics.csv") as f:
        return [int(r["cycle"]) for r in csv.DictReader(f)]


def test_sweep_runs_resumes_and_aggregates(tmp_path, capsys):
    root = tmp_path / "sweep"
    common = ["--root", str(root), "--tasks", "Point2D", "--seeds", "0", "--jobs", "2", "--"]
    tiny = [a for a in TINY if not a.startswith("cycles=")] + ["goal_distribution=interval"]
    sweep.main([*common, *tiny, "cycles=1"])
    runs = json.loads((root / "sweep.json").read_text())["runs"]
    assert sorted(r["label"] for r in runs) == ["her", "herdt"]
    for label in ("her", "herdt"):
        assert _cycles(root / f"Point2D-{label}-seed0") == [1]
    # the same command with a larger budget continues each run from its checkpoint
    sweep.main([*common, *tiny, "cycles=2"])
    for label in ("her", "herdt"):
        out = root / f"Point2D-{label}-seed0"
        assert _cycles(out) == [1, 2]
        assert "resume=true" in (out / "stdout.log").read_text()
    capsys.readouterr()
    sweep.main(["--root", str(root), "--aggregate"])
    table = capsys.readouterr().out
    assert (root / "success.png").stat().st_size > 0
    rows = [line for line in table.splitlines() if line.startswith("| Point2D")]
    assert [row.split(" | ")[1] for row in rows] == ["her", "herdt"]
    assert all(row.startswith("| Point2D (interval) |") for row in rows)  # the goal distribution is named
    assert all(row.split(" | ")[3] == "2" for row in rows)  # cycles run
    assert (root / "table.md").read_text() == table.rstrip("\n") + "\n"


def test_sweep_rejects_a_bad_override_before_running(tmp_path):
    with pytest.raises(ValueError):
        sweep.main(["--root", str(tmp_path / "s"), "--tasks", "Point2D", "--seeds", "0", "--", "cycels=3"])
    assert not (tmp_path / "s" / "sweep.json").exists()


def _register(root, label):
    for s in range(30):  # one at a time: many read-modify-writes to interleave with the other processes'
        sweep.register_runs(root, [{"task": "T", "label": label, "seed": s, "out_dir": f"{root}/T-{label}-seed{s}", "args": []}])


def test_sweeps_sharing_a_root_keep_each_others_runs(tmp_path):
    import multiprocessing

    ctx = multiprocessing.get_context("fork")  # the workers only touch files
    procs = [ctx.Process(target=_register, args=(tmp_path, f"v{i}")) for i in range(4)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(60)
    assert all(p.exitcode == 0 for p in procs)
    runs = json.loads((tmp_path / "sweep.json").read_text())["runs"]
    assert sorted({r["label"] for r in runs}) == ["v0", "v1", "v2", "v3"] and len(runs) == 120
    _register(tmp_path, "v0")  # registering again replaces, it does not duplicate
    assert len(json.loads((tmp_path / "sweep.json").read_text())["runs"]) == 120


def test_cycles_to_level_is_a_censored_median():
    reached = [{"cycle": c, "env_steps": 100 * c, "success_rate": s, "wall_s": 60.0 * c} for c, s in [(1, 0.2), (2, 0.6), (3, 0.95)]]
    never = [{"cycle": c, "env_steps": 100 * c, "success_rate": 0.0, "wall_s": 60.0 * c} for c in (1, 2, 3)]
    assert sweep.first_cycle_at(reached, 0.5) == (2, 200, 2.0)  # the third entry: wall minutes
    assert sweep.first_cycle_at(never, 0.5) is None
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, reached, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "3"  # two of three seeds got there
    assert sweep._median_or_miss(hits, 2, 3, digits=0) == "3"
    hits = [sweep.first_cycle_at(r, 0.9) for r in (reached, never, never)]
    assert sweep._median_or_miss(hits, 0, 3) == "not reached in 3"
    # runs without the wall_s column: no wall time, not a miss
    old_run = [{k: v for k, v in row.items() if k != "wall_s"} for row in reached]
    assert sweep._median_or_miss([sweep.first_cycle_at(old_run, 0.5)], 2, 3, digits=0) == "-"


def _fake_sweep(root, task, curves):
    """A sweep root whose runs (one seed per label) have the given success curves."""
    runs = []
    for label, curve in curves.items():
        out = root / f"{task}-{label}-seed0"
        out.mkdir(parents=True)
        lines = ["cycle,env_steps,success_rate"] + [f"{c},{2500 * c},{s}" for c, s in enumerate(curve, 1)]
        (out / "metrics.csv").write_text("\n".join(lines) + "\n")
        runs.append({"task": task, "label": label, "seed": 0, "out_dir": str(out), "args": []})
    (root / "sweep.json").write_text(json.dumps({"runs": runs}))


def test_aggregate_selects_variants_and_cuts_cycles(tmp_path):
    root = tmp_path / "abl"
    _fake_sweep(root, "FetchPush", {"herdt": [0.1, 0.6, 0.95], "n2": [0.0, 0.2, 0.5], "her": [0.0, 0.0, 0.0]})
    table = sweep.aggregate(root, labels=["n2", "herdt"], name="fig7", max_cycles=2)
    rows = [row.split(" | ") for row in table.splitlines() if row.startswith("| FetchPush")]
    assert [r[1] for r in rows] == ["n2", "herdt"]
    assert [r[3] for r in rows] == ["2", "2"]
    assert rows[1][5:7] == ["2", "not reached in 2"]  # herdt: 0.5 at cycle 2, 0.9 only at cycle 3 (cut)
    assert (root / "fig7.png").exists() and (root / "fig7.md").read_text() == table
    with pytest.raises(ValueError, match="no runs labelled"):
        sweep.aggregate(root, labels=["n3"])


def test_aggregate_keeps_only_the_requested_seeds(tmp_path):
    root = tmp_path / "abl"
    _fake_sweep(root, "FetchPush", {"herdt": [0.1, 0.6]})
    runs = json.loads((root / "sweep.json").read_text())["runs"]
    seed1 = dict(runs[0], seed=1, out_dir=str(root / "FetchPush-herdt-seed1"))
    (root / "FetchPush-herdt-seed1").mkdir()
    (root / "FetchPush-herdt-seed1" / "metrics.csv").write_text("cycle,env_steps,success_rate\n1,2500,1.0\n")
    (root / "sweep.json").write_text(json.dumps({"runs": runs + [seed1]}))
    seeds_and_final = lambda table: [r.split(" | ")[2:5] for r in table.splitlines() if r.startswith("| FetchPush")]
    assert seeds_and_final(sweep.aggregate(root)) == [["2", "1", "0.55"]]  # both seeds, cut to 1 cycle
    assert seeds_and_final(sweep.aggregate(root, seeds=[0])) == [["1", "2", "0.60"]]


def test_aggregate_keeps_only_the_requested_tasks(tmp_path, monkeypatch):
    root = tmp_path / "mixed"
    _fake_sweep(root, "FetchPush", {"her": [0.0, 0.1]})
    push = json.loads((root / "sweep.json").read_text())["runs"]
    _fake_sweep(root, "FetchSlide", {"her": [0.2, 0.3]})  # rewrites sweep.json with Slide alone
    slide = json.loads((root / "sweep.json").read_text())["runs"]
    (root / "sweep.json").write_text(json.dumps({"runs": push + slide}))
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves))
    tasks = lambda table: [r.split(" | ")[0] for r in table.splitlines() if r.startswith("| Fetch")]
    assert tasks(sweep.aggregate(root)) == ["| FetchPush", "| FetchSlide"]
    assert tasks(sweep.aggregate(root, tasks=["FetchSlide"])) == ["| FetchSlide"]
    assert list(drawn["curves"]) == ["FetchSlide"]  # one panel
    with pytest.raises(ValueError, match="no runs of \\['FetchReach'\\]"):
        sweep.aggregate(root, tasks=["FetchReach"])


def test_aggregate_plots_another_column_and_keeps_the_table_on_test_success(tmp_path, monkeypatch):
    root = tmp_path / "abl"
    _fake_sweep(root, "FetchPush", {"herdt": [0.1, 0.6, 0.95]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves, **kw))
    table = sweep.aggregate(root, metric="env_steps", name="steps")
    assert drawn["curves"] == {"FetchPush": {"herdt": [[2500.0, 5000.0, 7500.0]]}}
    assert drawn["ylim"] is None and drawn["ylabel"] == "env_steps"  # not a rate: the axis follows the data
    assert table.splitlines()[2].split(" | ")[4] == "0.95"  # final test success, whatever the figure shows
    sweep.aggregate(root, metric="success_rate")
    assert drawn["ylim"] == (-0.02, 1.02) and drawn["ylabel"] == "test success rate"
    with pytest.raises(ValueError, match="logs no 'curriculum_q'"):
        sweep.aggregate(root, metric="curriculum_q")


def test_aggregate_joins_several_roots_into_one_figure(tmp_path, capsys):
    _fake_sweep(tmp_path / "push", "FetchPush", {"her": [0.0, 0.1], "herdt": [0.2, 0.9]})
    _fake_sweep(tmp_path / "reach", "FetchReach", {"her": [0.5, 1.0], "herdt": [0.9, 1.0]})
    out = tmp_path / "all"
    sweep.main(["--root", str(tmp_path / "push"), str(tmp_path / "reach"), "--aggregate", "--out", str(out), "--name", "fig6"])
    rows = [r.split(" | ")[:2] for r in capsys.readouterr().out.splitlines() if r.startswith("| Fetch")]
    assert rows == [["| FetchPush", "her"], ["| FetchPush", "herdt"], ["| FetchReach", "her"], ["| FetchReach", "herdt"]]
    assert (out / "fig6.png").stat().st_size > 0 and (out / "fig6.md").is_file()
    assert not (tmp_path / "push" / "fig6.md").exists()  # nothing written into the sweeps themselves
    with pytest.raises(ValueError, match="needs `out`"):
        sweep.aggregate([tmp_path / "push", tmp_path / "reach"])
    with pytest.raises(FileNotFoundError, match="no sweep.json and no run folders"):
        sweep.aggregate([tmp_path / "push", tmp_path], out=out)
    with pytest.raises(SystemExit):  # a sweep runs in one root
        sweep.main(["--root", str(tmp_path / "a"), str(tmp_path / "b"), "--tasks", "Point2D"])


def test_panels_name_the_goal_distribution_and_a_non_uniform_replay():
    from omegaconf import OmegaConf

    assert sweep.panel_name("FetchPush", None) == "FetchPush"
    assert sweep.panel_name("FetchPush", OmegaConf.create({"goal_distribution": "interval"})) == "FetchPush (interval)"
    energy = OmegaConf.create({"goal_distribution": "interval", "replay_priority": "energy"})
    assert sweep.panel_name("FetchPush", energy) == "FetchPush (interval, energy replay)"


def test_protocol_names_say_workers_and_every_non_default_lever():
    from omegaconf import OmegaConf

    from recipes.config import parse_config

    settings = lambda *overrides: OmegaConf.structured(parse_config(list(overrides)))
    assert sweep.protocol_name(settings("preset=FetchPush")) == "single"
    assert sweep.protocol_name(settings("preset=FetchPush-workers")) == "workers8"
    levers = settings("preset=FetchPush-workers", "normalizer_feed=buffer", "init=xavier", "clip_placement=bootstrap",
                      "replay_priority=energy", "seed=2", "goal_distribution=standard")
    assert sweep.run_name(levers) == "FetchPush-standard-her-workers8-bufferfeed-xavier-bootclip-energy-seed2"


def test_published_runs_aggregate_without_a_sweep_index(tmp_path, capsys):
    runs = tmp_path / "runs"
    common = ["--root", str(runs), "--tasks", "Point2D", "--seeds", "0", "--variant", "her", "algo=her", "--"]
    sweep.main([*common, *TINY, "goal_distribution=interval", "num_envs=2", "episodes_per_cycle=2"])
    learning = tmp_path / "learning"
    sweep.main(["--root", str(learning), "--publish", str(runs / "Point2D-her-seed0")])
    published = learning / "Point2D-interval-her-workers2-seed0"
    assert sorted(p.name for p in published.iterdir()) == ["config.yaml", "metrics.csv"]
    assert published.joinpath("metrics.csv").read_text() == (runs / "Point2D-her-seed0" / "metrics.csv").read_text()
    capsys.readouterr()
    table = sweep.aggregate(learning, out=tmp_path / "figures", name="point")
    rows = [r.split(" | ")[:3] for r in table.splitlines() if r.startswith("| Point2D")]
    assert rows == [["| Point2D (interval)", "her-workers2", "1"]]
    assert (tmp_path / "figures" / "point.png").stat().st_size > 0
    with pytest.raises(FileNotFoundError, match="not a training run"):
        sweep.publish([tmp_path], learning)


def test_aggregate_over_runs_that_test_every_kth_cycle(tmp_path, monkeypatch):
    nan = float("nan")
    root = tmp_path / "sparse"
    _fake_sweep(root, "FetchPush", {"her": [nan, 0.2, nan, 0.6, nan]})
    drawn = {}
    monkeypatch.setattr(sweep.plots, "plot_success_bands", lambda curves, path, **kw: drawn.update(curves=curves))
    row = [r.split(" | ") for r in sweep.aggregate(root).splitlines() if r.startswith("| FetchPush")][0]
    assert row[4] == "0.60"  # final: the last tested cycle
    assert row[5] == "4"  # 0.5 first reached at cycle 4
    # and the band figure draws the tested cycles only
    monkeypatch.undo()
    sweep.aggregate(root, name="drawn")
    assert (root / "drawn.png").stat().st_size > 0


def test_jobs_must_be_positive(tmp_path):
    with pytest.raises(SystemExit):
        sweep.main(["--root", str(tmp_path / "s"), "--jobs", "0", "--tasks", "Point2D"])
    assert not (tmp_path / "s").exists()
