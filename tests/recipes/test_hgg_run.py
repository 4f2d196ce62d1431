"""``algo=hgg``: the training recipe with Hindsight Goal Generation's goals (tiny budgets, real components)."""

from __future__ import annotations

import functools
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from recipes.config import parse_config
from tests.recipes.tiny_config import TINY, read_rows, run_tiny

POINT = ("task=Point2D", "goal_distribution=interval", "algo=hgg")
TRAIN = Path(__file__).resolve().parents[2] / "recipes" / "train.py"


@pytest.mark.parametrize(
    "overrides",
    [["collector=multiprocess", "num_envs=2"], ["collector=ray", "num_envs=2"], ["collection=async"]],
)
def test_hgg_is_refused_where_the_envs_step_outside_the_learner(overrides):
    # the pool and the critic that scores its goals live in the learner, as HERDT's tracks do
    with pytest.raises(ValueError, match="HGG's goal generation steps with the env in this process"):
        parse_config(["algo=hgg", *overrides])


def test_the_command_line_refuses_hgg_with_worker_collectors_in_one_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, str(TRAIN), "algo=hgg", "collection=async", f"out_dir={tmp_path / 'run'}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: collection=async runs algo=her only"), proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_hgg_run_trains_records_its_goals_draws_them_and_checkpoints(tmp_path):
    from recipes.curriculum_history import read_hgg_goals

    result, out = run_tiny(tmp_path, *POINT)
    rows = read_rows(out)
    # 100 warm-up steps round up to 2 episodes of 50, then 2 episodes per cycle, as for HER
    assert [(int(r["cycle"]), int(r["env_steps"])) for r in rows] == [(1, 200), (2, 300)]
    # the warm-up's random-action episodes fill the pool, as the authors' first cycles do: the
    # first cycle already takes its goals from their trajectories; each cycle's 2 episodes join
    assert [float(r["hgg_from_pool"]) for r in rows] == [1.0, 1.0]
    hgg = result["curriculum"]
    assert [int(r["hgg_pool"]) for r in rows] == [4, 6] and len(hgg.pool) == 6
    for name in ("curves.png", "curriculum.png", "checkpoint.pt"):
        assert (out / name).stat().st_size > 0, name
    history = read_hgg_goals(out)
    assert history.cycle.tolist() == [1, 1, 2, 2]
    assert history.from_pool.tolist() == [True, True, True, True]
    # the checkpoint holds the pool and the plan: what a resume continues from
    saved = torch.load(out / "checkpoint.pt", weights_only=False)["curriculum"]
    assert torch.equal(saved["pool._achieved"][: len(hgg.pool)], hgg.pool.achieved_goals)
    assert torch.equal(saved["planned_goals"], torch.from_numpy(history.goal[2:]))
    # a HERDT run's readers see no curriculum of theirs in an HGG folder
    from recipes.curriculum_history import read_curriculum

    assert read_curriculum(out) is None


@pytest.mark.slow
def test_a_resumed_hgg_run_continues_exactly_as_an_uninterrupted_one(tmp_path):
    from recipes.curriculum_history import read_hgg_goals

    run_tiny(tmp_path, *POINT, "cycles=3", name="whole")
    run_tiny(tmp_path, *POINT, "cycles=1", name="resumed")
    shutil.copytree(tmp_path / "resumed", tmp_path / "resumed-twice")
    run_tiny(tmp_path, *POINT, "cycles=3", "resume=true", name="resumed")
    # stopped after each cycle
    run_tiny(tmp_path, *POINT, "cycles=2", "resume=true", name="resumed-twice")
    run_tiny(tmp_path, *POINT, "cycles=3", "resume=true", name="resumed-twice")
    keys = (
        "cycle",
        "env_steps",
        "success_rate",
        "train_success_rate",
        "loss_actor",
        "loss_value",
        "hgg_pool",
        "hgg_from_pool",
        "hgg_to_desired",
    )
    whole = [[r[k] for k in keys] for r in read_rows(tmp_path / "whole")]
    assert [row[0] for row in whole] == ["1", "2", "3"]
    assert whole[-1][keys.index("hgg_from_pool")] == "1.0"
    for name in ("resumed", "resumed-twice"):
        assert [[r[k] for k in keys] for r in read_rows(tmp_path / name)] == whole, name
        goals, expected = read_hgg_goals(tmp_path / name), read_hgg_goals(tmp_path / "whole")
        assert np.array_equal(goals.goal, expected.goal) and np.array_equal(goals.initial, expected.initial)


def _hgg_parts(tmp_path, *overrides):
    """The recipe's training env with HGG on it, its collector and planning env (2 copies side by side)."""
    from recipes.collectors import make_collector
    from recipes.goal_setting import make_hgg
    from recipes.utils import make_base_env, make_exploration, make_loss, make_networks, make_train_env
    from torchrl_herdt.envs.tasks import get_task

    cfg = parse_config([*TINY, *POINT, "num_envs=2", "episodes_per_cycle=4", f"out_dir={tmp_path}", *overrides])
    task = get_task(cfg.task)
    train_env = make_train_env(cfg, 0)
    actor, critic, _ = make_networks(cfg, train_env)
    loss_module, _ = make_loss(cfg, actor, critic)
    planning_env = make_base_env(cfg.task, cfg.goal_distribution, num_envs=cfg.num_envs)
    hgg = make_hgg(cfg, task, planning_env, loss_module)
    train_env = train_env.append_transform(hgg)
    collector = make_collector(
        cfg,
        train_env,
        make_exploration(cfg, actor),
        frames_per_batch=cfg.num_envs * task.episode_length,
        init_random_frames=0,
        seed=0,
        device=torch.device("cpu"),
    )
    return cfg, task, train_env, planning_env, hgg, collector


def _play_cycle(cfg, hgg, train_env, planning_env, collector, cycle):
    from recipes.goal_setting import plan_hgg_cycle, start_hgg_round

    plan = plan_hgg_cycle(cfg, hgg, planning_env, cycle)
    collected = iter(collector)
    rounds = []
    for r in range(cfg.episodes_per_cycle // cfg.num_envs):
        start_hgg_round(cfg, hgg, train_env, collector, cycle, r)
        rounds.append(next(collected))
    return plan, torch.cat(rounds)  # [episodes, T], in reset order


@pytest.mark.slow
def test_the_episodes_pursue_the_planned_goals_from_the_pool_once_it_holds_trajectories(tmp_path):
    cfg, task, train_env, planning_env, hgg, collector = _hgg_parts(tmp_path)
    plan, episodes = _play_cycle(cfg, hgg, train_env, planning_env, collector, 0)
    # every episode starts where the plan expected it (the rounds replay the planning resets)
    assert torch.equal(episodes["achieved_goal"][:, 0], plan["initial_achieved_goal"])
    assert torch.equal(episodes["env_desired_goal"][:, 0], plan["desired_goal"])
    # an empty pool: the env's goals with the threshold-sized noise, as the authors sample them
    offset = plan["goal"] - plan["desired_goal"]
    assert (plan["trajectory"] == -1).all() and offset.abs().gt(0).all() and offset.abs().max() < 5 * hgg.noise
    assert hgg.add_episodes(episodes) > 0  # the pool takes the cycle's episodes in

    hgg.noise = 0.0  # without the noise a goal is exactly a point of its pool trajectory
    plan, episodes = _play_cycle(cfg, hgg, train_env, planning_env, collector, 1)
    assert (plan["trajectory"] >= 0).all()
    pool = hgg.pool.achieved_goals
    for goal, trajectory in zip(plan["goal"], plan["trajectory"]):
        assert (pool[trajectory] == goal).all(-1).any()
    # each episode pursues its planned goal at every step and is rewarded against it
    assert torch.equal(episodes["achieved_goal"][:, 0], plan["initial_achieved_goal"])
    goals = plan["goal"].unsqueeze(1).expand_as(episodes["desired_goal"])
    assert torch.equal(episodes["desired_goal"], goals)
    assert torch.equal(episodes["next", "desired_goal"], goals)
    missed = torch.linalg.vector_norm(episodes["next", "achieved_goal"] - goals, dim=-1) > task.threshold
    assert torch.equal(episodes["next", "reward"].squeeze(-1), -missed.float())
    # the env's own goals ride along untouched
    assert not torch.equal(episodes["env_desired_goal"][:, 0], plan["goal"])
    collector.shutdown()
    planning_env.close()


@pytest.mark.slow
@pytest.mark.fetch
def test_fetch_push_rounds_start_from_the_resets_the_plan_was_made_for(tmp_path):
    # MuJoCo's object and goal draws, seeded per round, are the same in the planning env
    pytest.importorskip("gymnasium_robotics")
    cfg, task, train_env, planning_env, hgg, collector = _hgg_parts(tmp_path, "task=FetchPush")
    for cycle in (0, 1):
        plan, episodes = _play_cycle(cfg, hgg, train_env, planning_env, collector, cycle)
        assert torch.equal(episodes["achieved_goal"][:, 0], plan["initial_achieved_goal"])
        assert torch.equal(episodes["env_desired_goal"][:, 0], plan["desired_goal"])
        assert torch.equal(episodes["desired_goal"][:, 0], plan["goal"])
        hgg.add_episodes(episodes)
    # interval Push: the object starts 15 cm before the gripper, the goals 15 cm beyond it
    assert 0.2 < hgg.max_dis < 0.6
    collector.shutdown()
    planning_env.close()


def _make_hgg_measuring_fewer_resets(cfg, monkeypatch, resets=100):
    """make_hgg on a fresh env of ``cfg``'s task and goal distribution, its ``max_dis`` taken over
    ``resets`` resets (the authors' 1000 take seconds on Fetch): ``(hgg, env, measure)``, with
    ``measure`` the unpatched :func:`largest_reset_distance` over the same resets."""
    from recipes import goal_setting
    from recipes.utils import make_base_env, make_loss, make_networks
    from torchrl_herdt.envs.tasks import get_task

    measured = goal_setting.largest_reset_distance
    monkeypatch.setattr(goal_setting, "largest_reset_distance", functools.partial(measured, resets=resets))
    env = make_base_env(cfg.task, cfg.goal_distribution)
    actor, critic, _ = make_networks(cfg, env)
    loss_module, _ = make_loss(cfg, actor, critic)
    hgg = goal_setting.make_hgg(cfg, get_task(cfg.task), env, loss_module)
    seed = cfg.seed + goal_setting.MAX_DIS_SEED
    return hgg, env, functools.partial(measured, env, seed=seed, resets=resets)


@pytest.mark.fetch
def test_hgg_measures_around_the_box_in_the_obstacle_setting(tmp_path, monkeypatch):
    # the authors' obstacle setting: max_dis, the initial-state term and the 1 cm test go round the box
    pytest.importorskip("gymnasium_robotics")
    from torchrl_herdt.goals import detour_distance

    cfg = parse_config([*TINY, "task=FetchPush", "goal_distribution=obstacle", "algo=hgg", f"out_dir={tmp_path}"])
    hgg, env, measure = _make_hgg_measuring_fewer_resets(cfg, monkeypatch)
    assert hgg.distance is hgg.pool.distance is detour_distance
    assert hgg.max_dis == measure(distance=detour_distance)
    # the objects start before the box and the goals lie beyond it: the way round is longer
    # than the straight line through the box on the same resets
    assert measure() < 0.4 < 0.7 < hgg.max_dis
    env.close()


def test_hgg_stays_euclidean_outside_the_obstacle_setting(tmp_path, monkeypatch):
    cfg = parse_config([*TINY, *POINT, f"out_dir={tmp_path}"])
    hgg, env, measure = _make_hgg_measuring_fewer_resets(cfg, monkeypatch)
    assert hgg.distance is None and hgg.pool.distance is None
    assert hgg.max_dis == measure()
    env.close()


@pytest.mark.parametrize("loss", ["ddpg", "td3", "sac"])
def test_the_plan_reads_the_critic_the_loss_trains(tmp_path, loss):
    # TD3 and SAC train copies of their Q heads: V must follow those, not the module's initial weights
    from tensordict import TensorDict

    from recipes.goal_setting import make_hgg
    from recipes.utils import make_base_env, make_loss, make_networks, make_optimizers, make_update
    from torchrl_herdt.envs.tasks import get_task

    cfg = parse_config([*TINY, *POINT, f"loss={loss}", f"out_dir={tmp_path}"])
    env = make_base_env(cfg.task, cfg.goal_distribution)
    actor, critic, _ = make_networks(cfg, env)
    loss_module, _ = make_loss(cfg, actor, critic)
    hgg = make_hgg(cfg, get_task(cfg.task), env, loss_module)
    observation, goal = torch.randn(5, env.observation_spec["observation"].shape[-1]), torch.randn(5, 2)
    before = hgg.value_fn(observation, goal)
    assert before.shape == (5,)
    # one update of the run's kind, on random transitions
    update = make_update(loss_module, *make_optimizers(cfg, loss_module).values(), compile=False)
    n, obs_dim = 32, observation.shape[-1]
    step = {"observation": torch.randn(n, obs_dim), "desired_goal": torch.randn(n, 2)}
    update(
        TensorDict(
            **step,
            action=torch.rand(n, 2) * 2 - 1,
            next=TensorDict(
                **step,
                reward=-torch.ones(n, 1),
                done=torch.zeros(n, 1, dtype=torch.bool),
                terminated=torch.zeros(n, 1, dtype=torch.bool),
                batch_size=[n],
            ),
            batch_size=[n],
        )
    )
    assert not torch.allclose(hgg.value_fn(observation, goal), before)
    env.close()
