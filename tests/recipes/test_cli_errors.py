"""``python recipes/train.py`` on bad input: one line, exit status 2, before the heavy imports,
and no run folder left behind (hydra makes the folder when the job starts, so every check that
must leave none runs in ``recipes.command_line.cli_config`` first)."""

from __future__ import annotations

import importlib.util
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest

from recipes.task_facts import BUILTIN_TASKS, TaskFacts
from recipes.config import Config, config_dict, config_differences, parse_config

TRAIN = Path(__file__).resolve().parents[2] / "recipes" / "train.py"

# Measured on a 2-core machine with two training runs beside the tests (load average 5-7): these
# refusals took 0.2-0.9 s of CPU and 0.4-2.7 s of wall; the same commands failing after the
# recipe's imports, as they did before the checks, 6.0-6.5 s of CPU and 10-17 s of wall. Only the
# CPU is bounded: the imports cost CPU wherever they run, while the wall clock of a niced test on
# a loaded machine says more about the load than about the command.
MAX_CPU_S = 2.0


def _train(cwd: Path, *args: str) -> tuple[subprocess.CompletedProcess, float, float]:
    """Runs the recipe's command line in ``cwd``: the process, its wall and its CPU seconds."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, str(TRAIN), *args], cwd=cwd, capture_output=True, text=True, timeout=120)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    return proc, wall, cpu


def test_help_is_hydras_page_with_the_config_groups_and_every_setting(tmp_path):
    proc, _, cpu = _train(tmp_path, "--help")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "preset: FetchPickAndPlace, FetchPickAndPlace-workers" in out and "protocol: single, workers" in out
    assert "settings: authors, plain, recommended" in out
    assert "herdt.n_recursive" in out and "{her|herdt|hgg}" in out and "discount" in out
    assert cpu < MAX_CPU_S and not list(tmp_path.iterdir())  # before the recipe's imports; nothing made


def _listing(folder: Path) -> dict[str, int]:
    """Every path under ``folder`` with its modification time: what a refused command must not touch."""
    return {str(p.relative_to(folder)): p.stat().st_mtime_ns for p in folder.rglob("*")}


def _assert_refused(cwd: Path, *args: str, says: str) -> str:
    """The command is refused in one line that contains ``says``, fast, leaving ``cwd`` as it was."""
    files = _listing(cwd)
    proc, wall, cpu = _train(cwd, *args)
    lines = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), proc.stderr
    assert says in lines[0], lines[0]
    assert _listing(cwd) == files, "a refused command made or changed files"
    assert cpu < MAX_CPU_S, f"refused after {cpu:.2f} s of CPU ({wall:.2f} s of wall)"
    return lines[0]


needs_gymnasium = pytest.mark.skipif(importlib.util.find_spec("gymnasium") is None, reason="needs gymnasium")


@pytest.mark.parametrize(
    "args, says",
    [
        pytest.param(
            ("task=CartPole-v1",),
            "task=CartPole-v1 is not a goal env: it observes a Box of shape (4,)",
            marks=needs_gymnasium,
        ),
        (("task=FetchPsh",), "unknown task 'FetchPsh' (did you mean 'FetchPush'"),
        (
            ("task=PointMaze_UMaze-v3", "goal_distribution=interval"),
            "offers the goal distributions ['standard'], not 'interval'",
        ),
        (("seed=abc",), "error: seed=abc: seed takes an integer (got 'abc'); see python recipes/train.py --help"),
        (("herdt.step=far",), "herdt.step=far: herdt.step takes a number or null (got 'far')"),
    ],
)
def test_a_bad_task_or_value_is_one_line_and_makes_no_run_folder(tmp_path, args, says):
    # no out_dir: the default folder, runs/<task>-..., would be made under the working directory
    _assert_refused(tmp_path, *args, says=says)


def test_an_unknown_setting_names_the_likely_ones_not_every_setting(tmp_path):
    line = _assert_refused(
        tmp_path,
        "learning_rate=0.01",
        says="unknown setting 'learning_rate' (did you mean 'lr_actor' or 'lr_critic'?); python recipes/train.py --help",
    )
    assert len(line) < 150


def test_an_unusable_out_dir_is_refused_without_making_it(tmp_path):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("not a run folder")
    _assert_refused(tmp_path, f"out_dir={a_file}", says=f"out_dir {a_file} is a file, not a folder")
    _assert_refused(
        tmp_path, f"out_dir={a_file / 'run'}", says=f"out_dir {a_file / 'run'} cannot be made: {a_file} is a file"
    )
    # hydra's own run folder setting is checked as out_dir is
    _assert_refused(tmp_path, f"hydra.run.dir={a_file}", says=f"out_dir {a_file} is a file")
    if sys.platform == "linux":  # no folder can be made in /proc, not even by root (whom os.access lets through)
        _assert_refused(
            tmp_path,
            "out_dir=/proc/forbidden",
            says="out_dir /proc/forbidden cannot be made: no folder can be made in /proc",
        )
        assert not os.path.exists("/proc/forbidden")


def test_resume_true_without_a_checkpoint_points_to_resume_auto(tmp_path):
    run = tmp_path / "run"
    _assert_refused(
        tmp_path,
        f"out_dir={run}",
        "resume=true",
        says=f"resume=true: {run} holds no checkpoint to continue; use resume=auto",
    )
    run.mkdir()  # a folder without a checkpoint is refused alike, and left empty
    _assert_refused(tmp_path, f"out_dir={run}", "resume=true", says="use resume=auto to start the run there")


def _demo_run(folder: Path) -> Config:
    """A run folder as ``preset=demo`` leaves it after a cycle, as far as a resume reads it
    before training: its ``config.yaml`` (OmegaConf's YAML of the structured config, as the
    recipe writes it) and a checkpoint."""
    from omegaconf import OmegaConf

    from torchrl_herdt.checkpoint import save_checkpoint

    cfg = parse_config(["preset=demo", f"out_dir={folder}"])
    folder.mkdir()
    (folder / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
    save_checkpoint(folder / "checkpoint.pt", {"config": config_dict(cfg), "cycle": 1, "history": [{"cycle": 1}] * 20})
    return cfg


def test_a_resume_without_its_preset_names_the_differences_and_the_preset(tmp_path):
    run = tmp_path / "demo"
    _demo_run(run)
    line = _assert_refused(
        tmp_path, f"out_dir={run}", "resume=true", "cycles=6", says=f"{run} holds a run made with other settings: "
    )
    assert "algo (the run has 'herdt', this command 'her')" in line and "warmup_steps (the run has 1000" in line
    assert line.endswith("the run was made with preset=demo; add preset=demo to resume it.")
    assert (
        "no longer a setting" not in line and "herdt." not in line
    )  # the curriculum settings of a HER command are no difference
    # under another preset the list is cut short, and the preset to use named
    line = _assert_refused(tmp_path, f"out_dir={run}", "resume=true", "preset=FetchReach-workers", says=" and 3 more; ")
    assert line.endswith("the run was made with preset=demo; use it instead of preset=FetchReach-workers to resume it.")
    # a setting the preset does not explain is named alone, with no preset to suggest
    line = _assert_refused(
        tmp_path, f"out_dir={run}", "resume=true", "preset=demo", "seed=3", says="seed (the run has 0, this command 3)"
    )
    assert line.endswith(f"use the settings of {run / 'config.yaml'} to resume it, or pick another out_dir.")


def test_a_truncated_checkpoint_says_to_restore_it_or_start_over(tmp_path):
    run = tmp_path / "demo"
    _demo_run(run)
    checkpoint = run / "checkpoint.pt"
    checkpoint.write_bytes(checkpoint.read_bytes()[:1000])  # head -c 1000
    advice = "no earlier checkpoint is kept to resume from: restore this file from a copy, or start the run over in another out_dir"
    for resume in ("resume=true", "resume=auto"):
        _assert_refused(
            tmp_path,
            f"out_dir={run}",
            resume,
            "preset=demo",
            says=f"checkpoint {checkpoint} is corrupt: truncated to 1000 bytes (the end of its archive is missing); {advice}.",
        )
    # a program's resume (recipes/train.py's train) reads it through load_checkpoint: the same advice
    from torchrl_herdt.checkpoint import CheckpointError, load_checkpoint

    with pytest.raises(CheckpointError, match=f"is corrupt: truncated to 1000 bytes .*; {advice}"):
        load_checkpoint(checkpoint)


def test_the_checks_let_a_good_command_through_and_make_nothing(tmp_path):
    from recipes.command_line import cli_config

    run = tmp_path / "demo"
    _demo_run(run)
    assert cli_config([f"out_dir={run}", "resume=true", "preset=demo", "cycles=6"]).cycles == 6
    new = tmp_path / "a" / "new-run"
    assert cli_config([f"out_dir={new}", "task=Point2D", "goal_distribution=interval"]).out_dir == str(new)
    assert cli_config([f"out_dir={new}", "task=Point3D", "resume=auto"]).resume == "auto"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo"] and not (tmp_path / "a").exists()


@pytest.mark.fetch
def test_gymnasium_ids_of_goal_envs_pass_the_task_check():
    pytest.importorskip("gymnasium_robotics")
    from recipes.command_line import check_task

    check_task("FetchPush-v4", "interval")  # a registered task's id: nothing is made
    check_task("FetchPushDense-v4", "standard")  # any other goal env: made once, to read its observations
    with pytest.raises(
        ValueError, match=r"FetchPushDense-v4 offers the goal distributions \['standard'\], not 'interval'"
    ):
        check_task("FetchPushDense-v4", "interval")


def test_config_differences_skip_curriculum_settings_a_her_command_does_not_use():
    demo = config_dict(parse_config(["preset=demo"]))
    her = parse_config(["preset=demo", "algo=her"])
    assert config_differences(demo, her) == ["algo: checkpoint has 'herdt', this run has 'her'"]
    assert config_differences(config_dict(her), parse_config(["preset=demo"])) == [
        "algo: checkpoint has 'her', this run has 'herdt'"
    ]
    # a stored key that is no setting any more is still named
    demo["herdt"]["retired"] = 1
    assert config_differences(demo, parse_config(["preset=demo"])) == [
        "herdt.retired (no longer a setting; checkpoint has 1)"
    ]


def test_builtin_tasks_are_the_registrys():
    # the config cannot import the registry (it imports torch): its copy is checked here, against
    # the registry as tasks.py builds it (loaded afresh: other tests register tasks of their own)
    import torchrl_herdt.envs.tasks as tasks

    spec = importlib.util.spec_from_file_location("_registry_as_built", tasks.__file__)
    fresh = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = fresh  # its dataclasses look their module up while they are made
    try:
        spec.loader.exec_module(fresh)
    finally:
        del sys.modules[spec.name]
    registry = {
        name: TaskFacts(task.gym_id, task.goal_distributions, task.height_dim)
        for name, task in fresh.GOAL_TASKS.items()
    }
    assert registry == BUILTIN_TASKS


def _record_run(run, cfg):
    """A run folder holding ``cfg``'s record and a checkpoint, as a run leaves them."""
    import torch
    from omegaconf import OmegaConf

    run.mkdir()
    (run / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.structured(cfg)))
    torch.save({"config": config_dict(cfg)}, run / "checkpoint.pt")


def test_a_run_made_without_a_preset_says_to_drop_the_one_given(tmp_path):
    from recipes.command_line import check_run_folder

    run = tmp_path / "seed-run"
    _record_run(run, parse_config(["task=FetchPush", "goal_distribution=interval"]))
    overrides = ["preset=FetchPush", "resume=true"]  # the preset's 80 cycles are no difference, its task is
    check_run_folder(parse_config(overrides), run, overrides)
    overrides = ["preset=FetchReach", "task=FetchPush", "goal_distribution=interval", "seed=0", "resume=true"]
    check_run_folder(parse_config(overrides), run, overrides)
    _record_run(tmp_path / "point", parse_config(["task=Point2D", "herdt.grid=fit", "algo=herdt"]))
    overrides = ["preset=demo", "task=Point2D", "algo=herdt", "herdt.grid=fit", "resume=true"]
    with pytest.raises(ValueError, match=r"the run was made without a preset; drop preset=demo to resume it\.$"):
        check_run_folder(parse_config(overrides), tmp_path / "point", overrides)


def test_a_plain_run_resumed_without_settings_plain_names_the_settings_and_the_switch(tmp_path):
    # a run made before the task's recommended settings became the default (or with settings=plain)
    # resumes only with them: the differences are named, and the one switch that restores them
    from recipes.command_line import check_run_folder

    run = tmp_path / "plain"
    _record_run(run, parse_config(["preset=FetchPush", "settings=plain"]))
    overrides = ["preset=FetchPush", "resume=true"]
    with pytest.raises(
        ValueError,
        match=r"replay_priority \(the run has 'uniform', this command 'energy'\).*"
        r"the run was made with settings=plain; add settings=plain to resume it\.$",
    ):
        check_run_folder(parse_config(overrides), run, overrides)
    check_run_folder(parse_config([*overrides, "settings=plain"]), run, [*overrides, "settings=plain"])
    overrides = ["resume=true"]
    with pytest.raises(
        ValueError, match=r"the run was made with preset=FetchPush settings=plain; add preset=FetchPush settings=plain"
    ):
        check_run_folder(parse_config(overrides), run, overrides)


def test_a_fetch_task_without_mujoco_names_the_extra_to_install(monkeypatch):
    from recipes import command_line

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "mujoco" else real(name, *a))
    with pytest.raises(
        ValueError, match=r"task=FetchPush needs gymnasium-robotics and MuJoCo: pip install -e '\.\[fetch\]'"
    ):
        command_line.check_task("FetchPush", "interval")
    command_line.check_task("Point2D", "interval")  # the point mass is pure torch


def test_hydra_flags_that_run_nothing_skip_the_run_folder_checks(tmp_path, capsys):
    from recipes.command_line import cli_config

    # --cfg job prints the composed config and exits: a missing checkpoint is no error there
    assert cli_config(["--cfg", "job", f"out_dir={tmp_path / 'none'}", "resume=true"]).resume is True
    with pytest.raises(SystemExit) as exit_:
        cli_config([f"out_dir={tmp_path / 'none'}", "resume=true"])
    assert exit_.value.code == 2 and "use resume=auto" in capsys.readouterr().err
