"""The recipe's settings: options, their checks and their agreement with the library."""

from __future__ import annotations

import pytest

from recipes.config import Config, HERDTConfig, help_text, parse_config


def _choices(cls, name):
    from recipes.config import _choices_of

    return _choices_of(cls, name)


def test_option_choices_are_the_libraries():
    # the config cannot import the library (a command-line error must not wait for torch),
    # so its lists of options are checked against the library's here
    from torchrl_herdt.envs.fetch import GOAL_DISTRIBUTIONS
    from torchrl_herdt.modules.actor_critic import INITIALISATIONS
    from torchrl_herdt.modules.tree_curriculum import GOAL_ANCHORS, HANDOVER_RULES
    from torchrl_herdt.objectives.ddpg_her import CLIP_PLACEMENTS
    from torchrl_herdt.transforms.her import HER_STRATEGIES
    from torchrl_herdt.trees.evolution_config import EARLY_STOP_MODES, EvolutionConfig
    from torchrl_herdt.trees.grid_world import GRID_REWARDS

    assert set(_choices(Config, "goal_distribution")) == set(GOAL_DISTRIBUTIONS)
    assert set(_choices(Config, "init")) == set(INITIALISATIONS)
    assert set(_choices(Config, "clip_placement")) == set(CLIP_PLACEMENTS)
    assert set(_choices(Config, "her_strategy")) == set(HER_STRATEGIES)
    assert set(_choices(HERDTConfig, "grid_reward")) == set(GRID_REWARDS)
    assert set(_choices(HERDTConfig, "handover")) == set(HANDOVER_RULES)
    assert set(_choices(HERDTConfig, "anchor")) == set(GOAL_ANCHORS)
    assert set(_choices(HERDTConfig, "early_stop")) == set(EARLY_STOP_MODES)
    # and the recipe's evolution defaults are the library's
    library = EvolutionConfig()
    assert (HERDTConfig().bracket_share, HERDTConfig().early_stop) == (library.bracket_share, library.early_stop)


@pytest.mark.parametrize(
    "override, message",
    [
        (
            "her_strategy=past",
            "her_strategy=past: her_strategy takes one of 'future', 'final', 'episode' \\(got 'past'\\)",
        ),
        ("herdt.handover=near", "herdt.handover takes one of 'cell', 'distance' \\(got 'near'\\)"),
        ("init=he", "init takes one of 'torch', 'xavier'"),
        ("++algo=hdt", "algo=hdt: algo takes one of 'her', 'herdt', 'hgg' \\(got 'hdt'\\); did you mean 'herdt'\\?"),
        (
            "herdt.grid=author",
            "herdt.grid takes one of 'authors', 'fit' or null \\(got 'author'\\); did you mean 'authors'",
        ),
    ],
)
def test_an_unknown_option_names_the_valid_ones(override, message):
    with pytest.raises(ValueError, match=message):
        parse_config([override])


def test_an_option_is_its_string_wherever_the_recipe_uses_one():
    import json

    from recipes.config import config_dict

    cfg = parse_config(["algo=herdt", "herdt.grid=fit"])
    assert cfg.algo == "herdt" and f"{cfg.algo}-{cfg.herdt.grid}" == "herdt-fit" and {"herdt": 1}[cfg.algo] == 1
    stored = config_dict(cfg)  # what a checkpoint and a logger keep: plain strings
    assert type(stored["algo"]) is str and type(stored["herdt"]["grid"]) is str
    assert json.loads(json.dumps(stored)) == stored


def test_hydras_force_override_form_sets_a_setting_and_still_names_a_typo():
    cfg = parse_config(["algo=herdt", "++seed=3", "++herdt.n_recursive=2", "preset=FetchPush", "++cycles=5"])
    assert (cfg.seed, cfg.herdt.n_recursive, cfg.cycles, cfg.task) == (3, 2, 5, "FetchPush")
    with pytest.raises(ValueError, match="unknown setting 'sed' \\(did you mean 'seed'\\?\\)"):
        parse_config(["++sed=3"])


def test_optional_options_accept_none_and_every_choice():
    assert parse_config([]).herdt.grid is None
    for grid in _choices(HERDTConfig, "grid"):
        assert parse_config([f"herdt.grid={grid}"]).herdt.grid == grid


def test_help_lists_each_options_values():
    text = help_text()
    assert "{her|herdt|hgg}" in text and "{cell|distance}" in text and "{episode|buffer}" in text


def test_job_folder_names_fit_a_folder_and_stay_stable_and_distinct():
    from recipes.config import MAX_JOB_DIR_BYTES, job_dir_name

    assert job_dir_name("algo=her,seed=0") == "algo=her,seed=0"
    fixed = ",".join(f"herdt.setting_{i}=1" for i in range(20))
    names = [job_dir_name(f"{fixed},seed={seed}") for seed in (0, 1)]
    assert all(len(n.encode()) <= MAX_JOB_DIR_BYTES for n in names)
    assert names[0] != names[1]  # the seed is cut off, the digest keeps the jobs apart
    assert names[0] == job_dir_name(f"{fixed},seed=0")  # a resubmission finds the same folder


SWITCHES = ("replay_priority", "normalizer_feed", "init", "clip_placement")
AUTHORS = ("energy", "buffer", "xavier", "bootstrap")


def _switches(*overrides):
    return tuple(getattr(parse_config(list(overrides)), k) for k in SWITCHES)


def test_task_presets_run_the_papers_protocol():
    from recipes.config import AUTHORS_SETTINGS

    assert sorted(AUTHORS_SETTINGS) == sorted(SWITCHES) and tuple(AUTHORS_SETTINGS[k] for k in SWITCHES) == AUTHORS
    for task, distribution, cycles in (
        ("FetchReach", "standard", 15),
        ("FetchPush", "interval", 80),
        ("FetchSlide", "interval", 100),
        ("FetchPickAndPlace", "interval", 100),
    ):
        preset = parse_config([f"preset={task}"])
        assert (preset.task, preset.goal_distribution, preset.cycles, preset.num_envs) == (
            task,
            distribution,
            cycles,
            1,
        )
    # the workers presets are the task's preset under protocol=workers, over their own budget
    workers = parse_config(["preset=FetchPush-workers"])
    assert (workers.goal_distribution, workers.cycles, workers.num_envs, workers.batch_size) == (
        "interval",
        210,
        8,
        2048,
    )
    assert workers.episodes_per_cycle == 48
    assert parse_config(["preset=FetchPush-workers", "protocol=single"]).num_envs == 1  # the command line's choice wins
    assert parse_config(["preset=FetchPush", "protocol=workers"]).batch_size == 2048


def test_naming_a_task_gets_its_recommended_settings_and_plain_ones_are_one_switch_away():
    # the Fetch tasks' goals have a height axis: the authors' four settings, preset or not
    for task in ("FetchReach", "FetchPush", "FetchSlide", "FetchPickAndPlace"):
        assert _switches(f"task={task}") == _switches(f"preset={task}") == AUTHORS
    assert _switches() == AUTHORS  # the default task is FetchReach
    # a goal without a height (the point mass, the mazes): the plain settings, Config's field defaults
    plain = tuple(str(getattr(Config, k)) for k in SWITCHES)
    assert plain == ("uniform", "episode", "torch", "target")
    assert _switches("task=Point2D") == _switches("task=PointMaze_UMaze-v3") == plain
    # settings=plain and settings=authors whatever the task; the command line still has the last word
    assert _switches("preset=FetchPush", "settings=plain") == _switches("task=FetchPush", "settings=plain") == plain
    assert _switches("task=Point2D", "settings=authors") == AUTHORS
    assert _switches("preset=FetchPush", "init=torch") == ("energy", "buffer", "torch", "bootstrap")
    assert _switches("task=Point2D", "replay_priority=energy")[0] == "energy"
    # the recommendation follows the task wherever the task comes from: a preset, then a later task=
    assert _switches("preset=FetchPush", "task=Point2D") == plain


def test_run_names_say_the_settings_a_run_differs_in():
    from omegaconf import OmegaConf

    from recipes import sweep
    from tests.recipes.tiny_config import PLAIN

    settings = OmegaConf.structured(parse_config(["preset=FetchPush", "algo=her"]))
    assert sweep.run_name(settings) == "FetchPush-interval-her-single-bufferfeed-xavier-bootclip-energy-seed0"
    plain_protocol = parse_config(["preset=FetchPush", *PLAIN])
    assert sweep.run_name(OmegaConf.structured(plain_protocol)) == "FetchPush-interval-her-single-seed0"
    assert parse_config(["preset=FetchPush", *PLAIN]) == parse_config(["preset=FetchPush", "settings=plain"])


def _documented_train_commands():
    """Every ``python recipes/train.py ...`` a reader pastes: in the README, benchmarks/RESULTS.md,
    its study pages and the docs pages (code blocks and inline code, continuation lines joined),
    as its list of arguments."""
    import re
    import shlex
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    pages = [
        root / "README.md",
        root / "benchmarks" / "RESULTS.md",
        *sorted((root / "benchmarks" / "studies").glob("*.md")),
        *sorted(p for p in (root / "docs").rglob("*.md") if "_build" not in p.parts),
    ]
    for page in pages:
        doc = str(page.relative_to(root))
        text = page.read_text().replace("\\\n", " ")
        for line in text.splitlines():
            for command in re.findall(r"python recipes/train\.py ([^`#|\"]*)", line):
                yield doc, command.strip(), shlex.split(command)


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_every_documented_train_command_parses():
    # a renamed setting or a removed preset must not leave the commands a reader pastes broken
    import re

    from recipes.config import _check_keys

    commands = list(_documented_train_commands())
    assert len(commands) > 40
    broken = []
    for doc, command, args in commands:
        if args[:1] in (["-h"], ["--help"]):
            continue
        # $COMMON: settings a shell variable of the block holds; [...]: optional settings
        shared = any(a.startswith("$") for a in args)
        args = [a.strip("[]") for a in args if not a.startswith(("$", "hydra/", "hydra.", "-m", "--multirun"))]
        # a sweep (seed=0,1), a placeholder (collector=$c, seed=S, out_dir=...), shared settings or an
        # optional extra's logger (not installed here): the keys and presets are checked
        partial = (
            shared
            or "--multirun" in command
            or any(re.search(r"=(.*[,$<]|S$|\.\.\.$)|^logger=(?!csv|none)", a) for a in args)
        )
        try:
            _check_keys(args) if partial else parse_config(args)
        except Exception as error:  # noqa: BLE001 - reported with the command below
            broken.append(f"{doc}: `python recipes/train.py {command}`: {error}")
    assert not broken, "\n".join(broken)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["parallel_update=true", "loss=sac"], "needs loss=ddpg and compile=false, got loss=sac compile=false"),
        (["parallel_update=true", "compile=true"], "needs loss=ddpg and compile=false, got loss=ddpg compile=true"),
    ],
)
def test_parallel_update_is_refused_where_it_would_do_nothing(overrides, message):
    # the split runs the eager DDPG update only: a switch that would be ignored is an error
    with pytest.raises(ValueError, match=message):
        parse_config(overrides)
    assert parse_config(["parallel_update=true"]).parallel_update is True
