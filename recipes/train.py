"""Train DDPG + HER, HERDT or HGG on a goal task: the whole loop, top to bottom.

Usage::

    python recipes/train.py preset=demo                      # short HERDT run on FetchReach
    python recipes/train.py task=FetchPush goal_distribution=interval algo=herdt seed=1
    python recipes/train.py out_dir=runs/my-run resume=true   # continue a killed run

One cycle (the paper's "epoch", DESIGN 4.10) is ``episodes_per_cycle`` training episodes,
``updates_per_episode`` updates after each, then ``test_rollouts`` deterministic test episodes
on the task's own goals, after ``warmup_steps`` random-action steps fill the buffer. ``algo=herdt``
adds the warm-up's trees and the curriculum, ``algo=hgg`` HGG's goals
(:mod:`recipes.goal_setting`); everything else is identical, so the three compare fairly. The
run folder (:mod:`recipes.run_folder`) holds ``metrics.csv``, ``checkpoint.pt`` (after every
cycle; ``resume=true`` continues from it exactly), the replay buffer and the figures.
"""

from __future__ import annotations

import sys

if __name__ == "__main__":
    # the command line is checked first: a bad setting is named before seconds of imports
    from recipes.command_line import cli_config

    cli_config(sys.argv[1:])

import dataclasses
import functools
import logging
import time

import torch

from recipes import run_folder
from recipes.collectors import make_collector, next_round
from recipes.config import Config, config_dict, config_hash, envs_in_learner, exit_with_error
from recipes.goal_setting import make_goal_setting, plan_hgg_cycle, record_goal_setting, start_hgg_round
from recipes.interrupts import caused_by_interrupt, interrupts_deferred, report_interrupt
from recipes.utils import (
    TEST_BATCH,
    TEST_STREAM,
    TRAIN_STREAM,
    CycleMetrics,
    episode_seed,
    make_base_env,
    make_evaluator,
    make_exploration,
    make_logger,
    make_loss,
    make_networks,
    make_optimizers,
    make_replay_buffer,
    make_train_env,
    make_update,
    record_tests,
    rng_state,
    saved_weights_success,
    seed_everything,
    set_rng_state,
    store,
)
from torchrl_herdt.checkpoint import CheckpointError
from torchrl_herdt.envs.tasks import UnknownTaskError, get_task
from torchrl_herdt.evaluation import success_rate


def train(cfg: Config) -> dict:
    """Runs (or resumes) one training run; returns its history and the trained components.

    ``critic`` is the critic module the networks were built with: the one the loss trains for
    ``loss=ddpg``. TD3's and SAC's losses train copies of their Q heads, so for them the trained
    Q is ``LossQValue(result["loss"])`` (:class:`~torchrl_herdt.objectives.LossQValue`)."""
    # keep the output to what a user needs: not torchrl's INFO lines (storage initialised, ...);
    # here rather than at import, so that a launcher's job process is quiet as well
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(cfg.threads)
    task = get_task(cfg.task)  # an unknown task or goal distribution fails before anything is built
    task.check_goal_distribution(cfg.goal_distribution)
    out_dir, ckpt = run_folder.open_run(cfg)
    device = torch.device(cfg.device)
    seed_everything(cfg.seed)

    # networks, loss, optimisers
    probe = make_base_env(cfg.task, cfg.goal_distribution)
    actor, critic, normalizer = make_networks(cfg, probe, device=device)
    probe.close()
    loss_module, target_updater = make_loss(cfg, actor, critic)
    optimizers = make_optimizers(cfg, loss_module)  # by checkpoint key: actor_opt, critic_opt (, alpha_opt)
    update = make_update(
        loss_module,
        *optimizers.values(),
        compile=cfg.compile,
        backend=cfg.compile_backend,
        parallel_branches=cfg.parallel_update,
    )
    rb = make_replay_buffer(cfg, task, device)

    # environments: the curriculum (HERDT) or the goal generation (HGG) sits on the training env
    # only; collector=multiprocess|distributed|ray and collection=async build the training envs
    # in their workers
    train_seed = episode_seed(cfg, ckpt["cycle"] if ckpt else 0, TRAIN_STREAM)
    train_env = make_train_env(cfg, train_seed) if envs_in_learner(cfg) else None
    # one batched env serves TEST_BATCH test episodes at once; evaluation=async builds it in the
    # evaluator's process (the task object travels along: a task registered here only works there)
    make_test_env = functools.partial(task.make, cfg.goal_distribution, num_envs=min(cfg.test_rollouts, TEST_BATCH))
    with torch.random.fork_rng(devices=[]):
        # building an env may draw from torch's RNG: where the test env is built (here, or in
        # the evaluator's process) must not change the training's random streams
        test_env = make_test_env() if cfg.evaluation == "sync" else None
    # HERDT's curriculum (after its warm-up) or HGG's goal generation, with HGG's planning env
    curriculum, planning_env = make_goal_setting(cfg, task, out_dir, ckpt, actor, critic, loss_module)
    if curriculum is not None:
        # in place on a TransformedEnv, a new TransformedEnv around any other env
        train_env = train_env.append_transform(curriculum)

    env_steps = ckpt["env_steps"] if ckpt else 0
    # the run's cumulative wall time (warm-up included), carried across resumes
    wall_start = time.perf_counter() - (ckpt.get("wall_s", 0.0) if ckpt else 0.0)
    warmup_left = max(0, cfg.warmup_steps - env_steps)
    if curriculum is not None and (warmup_left or ckpt is not None):
        # warm-up episodes play the env's own goals: the curriculum starts with the first training
        # episode, not with an untrained critic. A resumed run's collector resets its env before the
        # checkpoint restores the curriculum: that episode gets the env's goal, as a fresh run's does
        curriculum.freeze()
    exploration = make_exploration(cfg, actor)
    collector = make_collector(
        cfg,
        train_env,
        exploration,
        frames_per_batch=cfg.num_envs * task.episode_length,
        init_random_frames=warmup_left,
        seed=train_seed,
        device=device,
    )
    collected = iter(collector)
    run_hash = config_hash(cfg)
    # metrics.csv is the run's record; tensorboard or W&B, when asked for, get the same rows
    logger = make_logger(cfg, out_dir, run_hash)

    stateful = run_folder.checkpoint_components(  # what a checkpoint saves and a resume restores
        cfg, actor=actor, critic=critic, loss_module=loss_module, optimizers=optimizers, goal_setting=curriculum
    )
    history: list[dict] = []
    start_cycle = 0
    if ckpt is not None:  # restore after everything is built, so construction-time RNG use doesn't matter
        for key, component in stateful.items():
            component.load_state_dict(ckpt[key])
        run_folder.load_replay_buffer(out_dir, ckpt, rb)
        history, start_cycle = list(ckpt["history"]), ckpt["cycle"]
        set_rng_state(ckpt["rng"])
    else:  # a new run fills the buffer with random actions first
        while env_steps < cfg.warmup_steps:
            batch = next_round(collected, collector, cfg, task.episode_length)
            env_steps += batch.numel()
            store(batch, rb, normalizer, cfg.normalizer_feed)
            if cfg.algo == "hgg":  # as the authors' first, random-action cycles, they fill HGG's pool
                curriculum.add_episodes(batch)
    if curriculum is not None:
        curriculum.unfreeze()
    # evaluation=async: the tests are played in a process of their own from a copy of the
    # cycle's weights; a checkpoint keeps the copies of the tests not reported yet
    evaluator = make_evaluator(cfg, make_test_env, actor, task.episode_length) if cfg.evaluation == "async" else None
    for test_cycle, test in sorted((ckpt.get("pending_tests", {}) if ckpt else {}).items()):
        if evaluator is not None:
            evaluator.submit(test_cycle, seed=test["seed"], weights=test["weights"])
        else:  # a run resumed with evaluation=sync plays the saved weights' test here
            record_tests(history, {test_cycle: saved_weights_success(test_env, actor, test, cfg, task)}, logger)

    cycles = range(start_cycle, cfg.cycles)
    if cfg.progress:
        from tqdm import tqdm

        cycles = tqdm(cycles, desc=f"{cfg.task} {cfg.algo} seed {cfg.seed}", initial=start_cycle, total=cfg.cycles)
    for cycle in cycles:
        t0 = time.perf_counter()
        metrics = CycleMetrics(has_object=task.has_object)
        # HGG matches the pool to all of the cycle's episodes before the first; the pool takes
        # them in after the last
        hgg_plan = plan_hgg_cycle(cfg, curriculum, planning_env, cycle) if planning_env is not None else None
        played = []
        for round_index in range(cfg.episodes_per_cycle // cfg.num_envs):
            if hgg_plan is not None:
                start_hgg_round(cfg, curriculum, train_env, collector, cycle, round_index)
            batch = next_round(collected, collector, cfg, task.episode_length)
            if hgg_plan is not None:
                played.append(batch)
            env_steps += batch.numel()
            metrics.add_round(batch, normalizer)
            store(batch, rb, normalizer, cfg.normalizer_feed)
            for _ in range(cfg.updates_per_episode):
                metrics.add_update(update(rb.sample().to(device)))
            target_updater.step()
        # on an accelerator and in a compiled update the loss's NaN checks are deferred (no
        # host sync per update): the cycle's last ones are read here, before its metrics and
        # its checkpoint
        loss_module.raise_if_nonfinite()
        train_time = time.perf_counter() - t0
        # test rollouts after every test_every-th cycle and the last (a test costs 100 episodes)
        success = float("nan")
        if (cycle + 1) % cfg.test_every == 0 or cycle + 1 == cfg.cycles:
            test_seed = episode_seed(cfg, cycle, TEST_STREAM)
            if evaluator is None:
                success = success_rate(test_env, actor, cfg.test_rollouts, task.episode_length, seed=test_seed)
            else:  # the row's success_rate is filled in when the evaluator reports it
                evaluator.submit(cycle + 1, seed=test_seed)
            if cfg.keep_policies:
                run_folder.save_policy(out_dir, cycle + 1, env_steps, actor)
        row = {
            "cycle": cycle + 1,
            "env_steps": env_steps,
            "success_rate": round(success, 4),
            **metrics.row(),
            "train_time_s": round(train_time, 2),
            "cycle_time_s": round(time.perf_counter() - t0, 2),
            "wall_s": round(time.perf_counter() - wall_start, 1),
        }
        row.update(record_goal_setting(curriculum, out_dir, cycle + 1, hgg_plan, played))
        history.append(row)
        if logger is not None:
            test_pending = evaluator is not None and cycle + 1 in evaluator.pending  # logged when it arrives
            for key, value in row.items():
                if key != "cycle" and not (key == "success_rate" and test_pending):
                    logger.log_scalar(key, value, step=cycle + 1)
        if evaluator is not None:
            # the tests finished meanwhile; the last cycle waits for its own, so a finished
            # run's record is complete
            record_tests(history, evaluator.results(wait=cycle + 1 == cfg.cycles), logger)
        state = {
            "config_hash": run_hash,
            "config": config_dict(cfg),
            "cycle": cycle + 1,
            "env_steps": env_steps,
            "wall_s": row["wall_s"],
            **{key: component.state_dict() for key, component in stateful.items()},
            "history": history,
            "rng": rng_state(),
            "pending_tests": dict(evaluator.pending) if evaluator is not None else {},
        }
        with interrupts_deferred():  # Ctrl-C here waits until the cycle's files are all written
            run_folder.save_run(out_dir, cfg, state, rb)
            run_folder.write_metrics(out_dir, history)
        if cfg.progress:
            cycles.set_postfix(success=f"{success:.2f}", steps=env_steps)

    collector.shutdown()
    for process_or_env in (evaluator, test_env, planning_env):
        if process_or_env is not None:
            process_or_env.close()
    if start_cycle >= cfg.cycles:
        # a resume with nothing left to do: the figures are the finished run's already
        print(
            f"{out_dir} is already complete ({start_cycle} of {cfg.cycles} cycles); pass a larger cycles= to continue it."
        )
    else:
        run_folder.write_figures(cfg, out_dir, history)
    return {
        "history": history,
        "out_dir": str(out_dir),
        "actor": actor,
        "critic": critic,
        "loss": loss_module,
        "optimizers": tuple(optimizers.values()),
        "replay_buffer": rb,
        "curriculum": curriculum,
    }


def run_cli(cfg: Config) -> None:
    """One run as the command line asked for it: a bad run folder or task is one line and exit
    status 2, Ctrl-C says how to resume."""
    try:
        train(cfg)
    except (
        CheckpointError,
        FileExistsError,
        UnknownTaskError,
    ) as err:  # a task or run folder that cannot be used as asked
        exit_with_error(err)
    except BaseException as err:
        if not caused_by_interrupt(err):
            raise
        report_interrupt(cfg, sys.argv[1:])
        raise SystemExit(130) from None


if __name__ == "__main__":
    from hydra.core.hydra_config import HydraConfig

    from recipes.command_line import check_task
    from recipes.config import config_from_hydra, hydra_app

    @hydra_app
    def main(composed) -> None:
        # a multirun job's values are checked here, when the job starts
        try:
            cfg = config_from_hydra(composed)
            check_task(cfg.task, cfg.goal_distribution)  # a --multirun job meets its task here
        except ValueError as err:
            exit_with_error(err)
        # hydra's folder for this run: out_dir, the default, or the multirun job's sub-folder
        run_cli(dataclasses.replace(cfg, out_dir=HydraConfig.get().runtime.output_dir))

    main()
