"""The recipe's settings: options, their checks and their agreement with the library."""

from __future__ import annotations

import pytest

from recipes.config import Config, HERDTConfig, help_text, parse_config


def _choices(cls, name):
    import dataclasses

    return next(f.metadata["choices"] for f in dataclasses.fields(cls) if f.name == name)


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
        ("her_strategy=past", "her_strategy must be one of 'future', 'final', 'episode'; got 'past'"),
        ("herdt.handover=near", "herdt.handover must be one of 'cell', 'distance'"),
        ("init=he", "init must be one of 'torch', 'xavier'"),
    ],
)
def test_an_unknown_option_names_the_valid_ones(override, message):
    with pytest.raises(ValueError, match=message):
        parse_config([override])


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


def test_task_presets_run_the_papers_protocol_with_the_authors_settings():
    from omegaconf import OmegaConf

    from recipes import sweep
    from recipes.config import AUTHORS_SETTINGS

    switches = ("replay_priority", "normalizer_feed", "init", "clip_placement")
    assert sorted(AUTHORS_SETTINGS) == sorted(switches)
    for task in ("FetchReach", "FetchPush", "FetchSlide", "FetchPickAndPlace"):
        preset = parse_config([f"preset={task}"])
        assert (preset.task, preset.num_envs) == (task, 1)
        assert tuple(getattr(preset, k) for k in switches) == ("energy", "buffer", "xavier", "bootstrap")
    assert (parse_config(["preset=FetchPush"]).goal_distribution, parse_config(["preset=FetchPush"]).cycles) == (
        "interval",
        80,
    )
    # the workers protocol's presets carry them too
    workers = parse_config(["preset=FetchPush-workers"])
    assert workers.num_envs == 8 and all(getattr(workers, k) == AUTHORS_SETTINGS[k] for k in switches)
    # without a preset a goal env gets Config's plain defaults, each of them the other choice
    plain = parse_config(["task=FetchPush"])
    assert all(getattr(plain, k) == getattr(Config, k) != AUTHORS_SETTINGS[k] for k in switches)
    settings = OmegaConf.structured(parse_config(["preset=FetchPush", "algo=her"]))
    assert sweep.run_name(settings) == "FetchPush-interval-her-single-bufferfeed-xavier-bootclip-energy-seed0"
    # the command line still has the last word: the plain settings under the paper's protocol
    from tests.recipes.tiny_config import PLAIN

    plain_protocol = parse_config(["preset=FetchPush", *PLAIN])
    assert sweep.run_name(OmegaConf.structured(plain_protocol)) == "FetchPush-interval-her-single-seed0"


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
