"""Train DDPG + HER or HERDT on a goal task: the whole loop, top to bottom.

Usage::

    python recipes/train.py preset=demo                      # short HERDT run on FetchReach
    python recipes/train.py task=FetchPush goal_distribution=interval algo=herdt seed=1
    python recipes/train.py out_dir=runs/my-run resume=true   # continue a killed run

One cycle (the paper's "epoch", DESIGN 4.10) is ``episodes_per_cycle`` training episodes,
``updates_per_episode`` DDPG updates after each, then ``test_rollouts`` deterministic test
episodes on the task's own goals. The first ``warmup_steps`` steps fill the replay buffer
with random actions before any update. ``algo=herdt`` adds the warm-up stage (decision
trees evolved for ``herdt.num_tracks`` start/target pairs of the task) and the curriculum
transform; everything else is identical, so HER and HERDT compare fairly.

The run folder holds ``metrics.csv`` (and tensorboard files with ``logger=tensorboard``), ``checkpoint.pt`` (written after
every cycle; ``resume=true`` continues from it exactly), the replay buffer, the trees and
the figures; with ``keep_policies=true`` each tested cycle's policy under ``policies/``, for
``recipes/retest.py`` to test again on more episodes.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

if __package__ in (None, ""):  # `python recipes/train.py` as well as `python -m recipes.train`
    _ROOT = str(Path(__file__).resolve().parent.parent)
    sys.path.insert(0, _ROOT)
    # a launcher's job (submitit locally or on SLURM) unpickles the run in a new interpreter,
    # which inherits the environment: let it import `recipes` as this one does
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in (_ROOT, os.environ.get("PYTHONPATH")) if p)
if __name__ == "__main__":
    # the command line is checked first: a bad setting is named before seconds of imports
    from recipes.config import cli_config

    cli_config(sys.argv[1:])

import contextlib
import copy
import dataclasses
import functools
import json
import logging
import random
import shutil
import signal
import socket
import textwrap
import threading
import time

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.record.loggers import get_logger


from recipes.config import Config, config_differences, config_hash, default_out_dir, envs_in_learner, exit_with_error
from recipes import plots
from recipes.curriculum_history import read_curriculum
from recipes.retest import policy_path
from torchrl_herdt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_herdt.envs.tasks import GoalTask, UnknownTaskError, get_task
from torchrl_herdt.evaluation import ProcessEvaluator, success_rate
from torchrl_herdt.goals import MOVED_DISTANCE, SparseGoalReward, episode_progress
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration
from torchrl_herdt.objectives import ForeachSoftUpdate, HERDDPGLoss
from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.transforms.her import HERRelabelTransform

TEST_BATCH = 25  # test episodes played side by side (100 = 4 batched rollouts)


# --------------------------------------------------------------------------- environments
def make_base_env(task: str, goal_distribution: str, num_envs: int = 1) -> EnvBase:
    """The task's environment from the task registry; with ``num_envs > 1`` one batched env
    of that many copies."""
    return get_task(task).make(goal_distribution, num_envs=num_envs)


def make_worker_env(task: GoalTask, goal_distribution: str, num_envs: int, seed: int) -> EnvBase:
    """A collector worker's envs, built in the worker's process and seeded there, with the
    worker's torch generator (its exploration's random actions and noise). The task object
    travels to the worker with its env factory, so a task registered in the learner's process
    only (``register_task`` in a user's script) runs there too.

    Seeding here rather than through the collector's ``set_seed``: TorchRL 0.14's
    ``DistributedCollector.set_seed`` fails on its workers (it parses the seed from a list).
    """
    torch.manual_seed(seed)
    env = task.make(goal_distribution, num_envs=num_envs)
    env.set_seed(seed)
    return env


def make_networks(cfg: Config, env: EnvBase, device=None):
    """The run's actor, critic and their shared normaliser, sized by ``env``'s specs: what a
    checkpoint's or a kept policy's weights load into."""
    return make_ddpg_actor_critic(
        env.observation_spec["observation"].shape[-1], env.observation_spec["desired_goal"].shape[-1],
        env.action_spec.shape[-1], hidden_sizes=(cfg.hidden_size,) * 3, init=cfg.init, clip=cfg.normalizer_clip,
        device=device,
    )


def make_collector(
    cfg: Config, train_env: EnvBase | None, policy, *, frames_per_batch: int, init_random_frames: int, seed: int, device
):
    """TorchRL's collector for ``cfg.collector``, yielding one round: ``num_envs`` whole episodes.

    ``single`` steps ``train_env`` in this process. ``multiprocess`` (``MultiSyncCollector``),
    ``distributed`` (``DistributedCollector``, torch.distributed over TCP; its nodes are
    processes here or SLURM jobs) and ``ray`` (``RayCollector``: :func:`make_ray_collector`)
    each give ``collector_workers`` workers ``num_envs / collector_workers`` envs; worker
    ``i``'s envs get the seeds a single batched env's copies ``i * n ...`` would get, so the
    first episodes are the single collector's. Each waits for every worker before yielding
    (``sync``), and the learner sends the weights before the next round (:func:`next_round`),
    so each round is played by the policy of the last updates.
    ``collection="async"`` plays all ``num_envs`` envs in one ``AsyncCollector`` process that
    starts the next round while the learner trains (a policy lag of at most one round).
    """
    common = dict(frames_per_batch=frames_per_batch, init_random_frames=init_random_frames)
    if cfg.collection == "async":
        from torchrl.collectors import AsyncCollector

        # the worker starts the next round as soon as it has handed over the last one; the
        # learner's weight updates reach it through shared memory while it plays
        env = functools.partial(make_worker_env, get_task(cfg.task), cfg.goal_distribution, cfg.num_envs, seed)
        return AsyncCollector(
            env, policy, total_frames=-1, device="cpu", auto_register_policy_transforms=False,
            num_threads=cfg.threads, **common,
        )
    if cfg.collector == "single":
        return Collector(
            train_env,
            policy,
            total_frames=-1,
            auto_register_policy_transforms=False,
            # naming every device lets the collector skip casting the step's tensordict to the
            # env's device (a no-op copy on CPU; 0.13 ms per step with GymGoalEnv:
            # benchmarks/bench_collector_step.py in benchmarks/RESULTS.md)
            env_device=train_env.device,
            policy_device=device,
            storing_device=train_env.device,
            **common,
        )
    per_worker = cfg.num_envs // cfg.collector_workers
    envs = [
        functools.partial(make_worker_env, get_task(cfg.task), cfg.goal_distribution, per_worker, seed + i * per_worker)
        for i in range(cfg.collector_workers)
    ]
    if cfg.collector == "multiprocess":
        from torchrl.collectors import MultiSyncCollector

        return MultiSyncCollector(
            envs, policy, total_frames=-1, cat_results="stack", device="cpu", auto_register_policy_transforms=False,
            # the learner keeps its threads (TorchRL would give it those the workers leave)
            num_threads=cfg.threads, **common,
        )
    if cfg.collector == "ray":
        return make_ray_collector(cfg, envs, policy, **common)
    from torchrl.collectors.distributed import DistributedCollector

    return DistributedCollector(
        envs,
        policy,
        # TorchRL 0.14's DistributedCollector reads total_frames=-1 as "no frames" (it stops at once)
        total_frames=frames_per_batch * 10**12,
        sync=True,
        launcher=cfg.collector_launcher,
        collector_class="single",
        collector_kwargs={"auto_register_policy_transforms": False},
        # a port of its own: two runs on one machine (a local multirun) must not meet on the default
        tcp_port=free_tcp_port(),
        # one core per node: a node's envs step as one batched env in one process (TorchRL's
        # defaults ask for 32 cores and 10 minutes)
        slurm_kwargs={
            "slurm_partition": cfg.collector_slurm_partition,
            "timeout_min": cfg.collector_slurm_timeout_min,
            "slurm_cpus_per_task": 1,
            "slurm_gpus_per_node": 0,
        },
        device="cpu",
        **common,
    )


def make_ray_collector(cfg: Config, envs: list, policy, **common):
    """TorchRL's ``RayCollector``: one Ray actor per worker factory (one CPU each), on the
    cluster at ``cfg.collector_ray_address`` or on a local Ray instance it starts.

    The weights travel through Ray's object store (TorchRL's ``RayWeightUpdater``): TorchRL
    0.14's default for Ray, ``RayWeightSyncScheme``, opens a torch.distributed rendezvous at
    the first ``update_policy_weights_()`` that its actors never join, and fails after its
    60 s timeout (tried here with Ray 2.61 and TorchRL 0.14.1). That updater needs the actors,
    so a placeholder is handed to the constructor (which would otherwise pick the scheme) and
    the real one is bound to the actors once they exist.
    """
    from tensordict import TensorDict
    from torchrl.collectors.distributed import RayCollector
    from torchrl.collectors.weight_update import RayWeightUpdater

    if cfg.collector_ray_address is not None:
        ray_init = {"address": cfg.collector_ray_address}
    else:
        # a local instance: its actors import the env factory from `recipes`, as this process does
        repo = str(Path(__file__).resolve().parents[1])
        ray_init = {"num_cpus": cfg.collector_workers, "include_dashboard": False,
                    "runtime_env": {"env_vars": {"PYTHONPATH": repo}}}
    collector = RayCollector(
        envs,
        policy,
        # as the distributed collector, TorchRL 0.14's RayCollector reads total_frames=-1 as "no frames"
        total_frames=common["frames_per_batch"] * 10**12,
        sync=True,
        ray_init_config=ray_init,
        remote_configs={"num_cpus": 1},
        collector_class="single",
        collector_kwargs={"auto_register_policy_transforms": False},
        weight_updater=RayWeightUpdater(TensorDict(), [None] * len(envs)),
        device="cpu",
        **common,
    )
    collector.weight_updater = RayWeightUpdater(collector.policy_weights, collector.remote_collectors)
    return collector


def free_tcp_port() -> int:
    """A TCP port no process listens on now (the distributed collector's rendezvous)."""
    with socket.socket() as s:
        s.bind(("", 0))
        return s.getsockname()[1]


def next_round(collected, collector, cfg: Config, episode_length: int) -> TensorDictBase:
    """The next round's episodes, ``[num_envs, T]`` whichever the collector (the workers'
    batches stacked); worker processes first get the live weights, normaliser statistics
    included, so that they play the round with the policy of the last updates."""
    if envs_in_learner(cfg):
        return next(collected)  # the collector holds the live policy itself
    # TorchRL 0.14 already shares CPU weights with its worker processes and has the distributed
    # collector send them after every batch; the explicit call is the collectors' documented
    # contract, and covers what is not shared (a policy on a GPU)
    collector.update_policy_weights_()
    return next(collected).reshape(cfg.num_envs, episode_length)


# --------------------------------------------------------------------------- the update
def make_update(loss_module, actor_opt, critic_opt, *, compile: bool, backend: str = "inductor"):
    """One DDPG update on a sampled batch (both losses, one backward, both Adam steps); returns
    the detached losses. ``compile``: the loss (its forward and, through AOT autograd, its
    backward) goes through ``torch.compile`` after one eager call (TorchRL's
    ``compile_with_warmup``); ``HERDDPGLoss`` traces as one graph, its NaN checks then read by
    ``raise_if_nonfinite``. Compiling the optimiser steps too was slower here
    (benchmarks/RESULTS.md, "torch.compile and bf16"). ``backend`` is ``torch.compile``'s."""
    loss_fn = loss_module
    if compile:
        from torchrl._utils import compile_with_warmup

        loss_fn = compile_with_warmup(loss_module, warmup=1, backend=backend)

    def update(sample: TensorDictBase) -> TensorDictBase:
        loss = loss_fn(sample)
        actor_opt.zero_grad(set_to_none=True)
        critic_opt.zero_grad(set_to_none=True)
        (loss["loss_actor"] + loss["loss_value"]).backward()
        actor_opt.step()
        critic_opt.step()
        return loss.select("loss_actor", "loss_value").detach()

    return update


# --------------------------------------------------------------------------- logging
def make_logger(cfg: Config, out_dir: Path, run_hash: str):
    """TorchRL's logger for ``cfg.logger`` (``None`` for csv: metrics.csv is always written)."""
    if cfg.logger == "tensorboard":
        return get_logger("tensorboard", logger_name=str(out_dir), experiment_name="logs")
    if cfg.logger == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        # one W&B run per run folder and configuration: a resume appends to it
        logger = WandbLogger(exp_name=out_dir.name, save_dir=str(out_dir), project=cfg.wandb_project,
                             id=f"{out_dir.name}-{run_hash}", resume="allow", log_env_packages=False)
        logger.log_hparams(dataclasses.asdict(cfg))
        return logger
    return None


# --------------------------------------------------------------------------- warm-up (HERDT)
def run_warmup(cfg: Config, out_dir: Path):
    """Samples the tracks' start/target pairs from the task and evolves one tree per track."""
    from torchrl_herdt.trees import EvolutionConfig
    from torchrl_herdt.trees.goal_grid import GoalGrid
    from torchrl_herdt.trees.warmup import grid_for_pairs, sample_start_target_pairs, warm_up

    h = cfg.herdt
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution)
    env.set_seed(cfg.seed + 50_000)
    starts, targets = sample_start_target_pairs(env, h.num_tracks)  # full goal space [K, G]
    env.close()
    dims = task.grid_dims
    grid_kind = h.grid or task.grid
    if grid_kind == "authors":
        grid = GoalGrid.authors_preset(dims, cells=h.grid_cells)
    else:
        grid = grid_for_pairs(starts[:, :dims], targets[:, :dims], cells=h.grid_cells, pad=h.grid_padding)
    evo_cfg = EvolutionConfig(
        population_size=h.population, generations=h.generations,  # None: EvolutionConfig's 40 (2-D) / 50 (3-D)
        episodes=h.episodes_per_evaluation, reward=h.grid_reward, bracket_share=h.bracket_share, early_stop=h.early_stop,
        cells=grid.cells,  # both kinds of tree walk the grid the curriculum maps goals with
    )
    t0 = time.perf_counter()
    if h.tree == "goal_conditioned":
        # one tree over cells relative to the target, evolved on all tracks' pairs at once
        from torchrl_herdt.trees.goal_conditioned import evolve_goal_conditioned_tree

        result = evolve_goal_conditioned_tree(grid.to_cell(starts[:, :dims]), grid.to_cell(targets[:, :dims]),
                                              config=evo_cfg, seed=cfg.seed)
        trees = result.tree
    else:
        result = warm_up(starts[:, :dims], targets[:, :dims], grid, config=evo_cfg, seed=cfg.seed)
        trees = result.trees
    # the curriculum is only as good as its trees: say how many reach their targets, how directly
    reached = result.reached
    manhattan = (grid.to_cell(targets[:, :dims]) - grid.to_cell(starts[:, :dims])).abs().sum(-1).clamp_min(1)
    summary = {
        "trees": int(reached.numel()),
        "reach_rate": round(float(reached.float().mean()), 4),
        "path_over_manhattan": round(float((result.path_length[reached] / manhattan[reached]).mean()), 3) if reached.any() else None,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    (out_dir / "warmup_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"warm-up: {summary['trees']} trees, {summary['reach_rate']:.0%} reach their targets, {summary['seconds']} s")
    torch.save(
        {"starts": starts, "targets": targets, "grid_low": grid.low, "grid_cell_size": grid.cell_size, "grid_cells": grid.cells,
         "grid_rounding": grid.rounding,
         "history": result.history, "reached": result.reached},
        out_dir / "warmup.pt",
    )
    trees.save(out_dir / "trees.pt")
    return grid, trees, starts, targets, result


def make_curriculum(cfg: Config, grid, trees, starts, targets, actor, critic):
    from torchrl_herdt.modules.tree_policy import TreePolicy
    from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform

    h = cfg.herdt
    task = get_task(cfg.task)
    return CurriculumGoalTransform(
        TreePolicy(trees, grid, target_key="target" if h.tree == "goal_conditioned" else None),
        starts,
        targets,
        actor=actor,
        critic=critic,
        step=h.step if h.step is not None else task.curriculum_step,
        c=h.c,
        q_scale=h.q_scale,
        gamma=cfg.gamma,
        n_recursive=h.n_recursive,
        feedback=h.feedback,
        threshold=task.threshold,
        handover=h.handover,
        anchor=h.anchor,
    )


# --------------------------------------------------------------------------- evaluation
def record_tests(history: list[dict], rates: dict[int, float], logger) -> None:
    """Writes test success rates that arrived after their cycle (evaluation=async, or saved
    tests replayed on resume) into those cycles' rows, and logs them at those cycles."""
    rows = {row["cycle"]: row for row in history}
    for cycle, rate in rates.items():
        rows[cycle]["success_rate"] = round(rate, 4)
        if logger is not None:
            logger.log_scalar("success_rate", rate, step=cycle)


def saved_weights_success(test_env: EnvBase, actor, test: dict, cfg: Config, task) -> float:
    """The test a checkpoint saved unplayed (``{"seed", "weights"}``), played here on a copy
    of the actor with those weights."""
    snapshot = copy.deepcopy(actor)
    snapshot.load_state_dict(test["weights"])
    return success_rate(test_env, snapshot, cfg.test_rollouts, task.episode_length, seed=test["seed"])


#: The random streams of a cycle's episodes (:func:`episode_seed`). A batched env seeds its
#: copy ``i`` with ``seed + i``, so a stream's episodes start from the seeds ``[seed, seed +
#: copies)``: the streams sit apart by more than any batch (the retest's 25 copies must not
#: replay the test's 20 episodes, as a retest stream of 2 did for 19 of them).
TRAIN_STREAM, TEST_STREAM, RETEST_STREAM = 0, 1, 3_000


def episode_seed(cfg: Config, cycle: int, stream: int) -> int:
    # Test episodes of a cycle, and the training episodes after a resume, are drawn from
    # (seed, cycle): a resumed run is reproducible. (It is not bit-identical to a run that
    # never stopped: the simulator's state at the kill is not part of the checkpoint.) Each
    # cycle owns 7,919 consecutive seeds; with num_envs > 1 the training's copies (seed + 0 ..
    # num_envs - 1) and the test's (seed + 1 ..) share num_envs - 1 first placements after a
    # (re)start, kept so that the committed runs' tests replay as they were.
    return cfg.seed * 1_000_003 + cycle * 7_919 + stream


# --------------------------------------------------------------------------- checkpoints
def rng_state() -> dict:
    np_state = np.random.get_state()
    return {
        "torch": torch.get_rng_state(),
        "numpy_keys": torch.from_numpy(np_state[1].astype(np.int64)),
        "numpy_pos": int(np_state[2]),
        "python": list(random.getstate()[1]),
    }


def set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(("MT19937", state["numpy_keys"].numpy().astype(np.uint32), state["numpy_pos"], 0, 0.0))
    random.setstate((3, tuple(state["python"]), None))


def save_run(out_dir: Path, cfg: Config, state: dict, rb) -> None:
    """Writes the replay buffer under a per-cycle name, then the checkpoint that points to it."""
    rb_dir = f"replay_buffer-{state['cycle']:05d}"
    if cfg.checkpoint_buffer:
        tmp = out_dir / (rb_dir + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        rb.dumps(tmp)
        shutil.rmtree(out_dir / rb_dir, ignore_errors=True)
        tmp.rename(out_dir / rb_dir)
    save_checkpoint(out_dir / "checkpoint.pt", {**state, "replay_buffer_dir": rb_dir if cfg.checkpoint_buffer else ""})
    for old in out_dir.glob("replay_buffer-*"):  # only the buffer the checkpoint names stays
        if old.name != rb_dir:
            shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def interrupts_deferred():
    """Holds back Ctrl-C (SIGINT) inside the block and raises it after: a checkpoint is never
    left half-written. Outside the main thread (signals go to it alone) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda *_: received.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


def write_metrics(out_dir: Path, history: list[dict]) -> None:
    if not history:
        return
    # every column any row has (a run resumed by a newer recipe may log more than its first rows)
    keys = list(dict.fromkeys(k for row in history for k in row))
    lines = [",".join(keys)] + [",".join(str(row.get(k, "")) for k in keys) for row in history]
    tmp = out_dir / "metrics.csv.tmp"
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(out_dir / "metrics.csv")


# --------------------------------------------------------------------------- training
def train(cfg: Config) -> dict:
    """Runs (or resumes) one training run; returns its history and the trained components."""
    # keep the output to what a user needs: not torchrl's INFO lines (storage initialised, ...);
    # here rather than at import, so that a launcher's job process is quiet as well
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(cfg.threads)
    task = get_task(cfg.task)  # an unknown task or goal distribution fails before anything is built
    task.check_goal_distribution(cfg.goal_distribution)
    out_dir = Path(cfg.out_dir or default_out_dir(cfg))
    out_dir.mkdir(parents=True, exist_ok=True)
    run_hash = config_hash(cfg)
    # resume=auto continues a run that has a checkpoint and starts one that has none (a
    # resubmitted sweep); resume=true insists on the checkpoint
    has_checkpoint = (out_dir / "checkpoint.pt").exists()
    resuming = cfg.resume is True or (cfg.resume == "auto" and has_checkpoint)
    ckpt = load_checkpoint(out_dir / "checkpoint.pt") if resuming else None
    if ckpt is not None:
        if not isinstance(ckpt.get("config"), dict):
            raise CheckpointError(f"checkpoint {out_dir / 'checkpoint.pt'} holds no run configuration; it is not this recipe's.")
        diffs = config_differences(ckpt["config"], cfg)
        if diffs:
            raise CheckpointError(
                f"checkpoint {out_dir / 'checkpoint.pt'} was written by another configuration: " + "; ".join(diffs)
            )
    if not resuming and has_checkpoint:
        raise FileExistsError(f"{out_dir} already holds a run; pass resume=true to continue it or pick another out_dir.")
    (out_dir / "config.yaml").write_text(_yaml(cfg))
    device = torch.device(cfg.device)
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    random.seed(cfg.seed)

    # networks, loss, optimisers
    probe = make_base_env(cfg.task, cfg.goal_distribution)
    goal_dim = probe.observation_spec["desired_goal"].shape[-1]
    actor, critic, normalizer = make_networks(cfg, probe, device=device)
    probe.close()
    loss_module = HERDDPGLoss(actor, critic, action_l2=cfg.action_l2, clip_placement=cfg.clip_placement)
    loss_module.make_value_estimator(gamma=cfg.gamma)
    target_updater = ForeachSoftUpdate(loss_module, eps=cfg.polyak)  # TorchRL's eps is the polyak coefficient
    # the fused kernel does the same Adam step as the default per-tensor loop on CPU, at a
    # third of its cost (0.9 vs 2.9 ms for both nets: benchmarks/RESULTS.md, DDPG section)
    actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr_actor, fused=True)
    critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.lr_critic, fused=True)
    update = make_update(loss_module, actor_opt, critic_opt, compile=cfg.compile, backend=cfg.compile_backend)

    # replay buffer with HER relabelling on sampling
    her = HERRelabelTransform(SparseGoalReward(task.threshold), strategy=cfg.her_strategy, her_ratio=cfg.her_ratio)
    # goals with a height (Fetch) count potential energy too
    energy = EpisodeEnergyTransform(height_dim=2 if goal_dim >= 3 else None) if cfg.replay_priority == "energy" else None
    rb = make_her_replay_buffer(her, capacity=cfg.buffer_size, batch_size=cfg.batch_size, device=device, energy=energy)

    # environments: the curriculum (HERDT) sits on the training env only. With num_envs > 1
    # the copies step in this process as one batched env (the workers-equivalent protocol:
    # num_envs episodes side by side per round, then the round's updates)
    train_seed = episode_seed(cfg, ckpt["cycle"] if ckpt else 0, TRAIN_STREAM)
    train_env = None  # collector=multiprocess|distributed|ray, collection=async: the workers build their own
    if envs_in_learner(cfg):
        train_env = make_base_env(cfg.task, cfg.goal_distribution, num_envs=cfg.num_envs)
        train_env.set_seed(train_seed)
    # one batched env for the test episodes: a policy call and a TorchRL step per time step
    # serve TEST_BATCH episodes at once; evaluation=async builds it in the evaluator's process
    # (the task object travels with it: a task registered in this process only is built there too)
    make_test_env = functools.partial(task.make, cfg.goal_distribution, num_envs=min(cfg.test_rollouts, TEST_BATCH))
    with torch.random.fork_rng(devices=[]):
        # building an env may draw from torch's RNG: where the test env is built (here, or in
        # the evaluator's process) must not change the training's random streams
        test_env = make_test_env() if cfg.evaluation == "sync" else None
    curriculum = None
    if cfg.algo == "herdt":
        if ckpt is None:
            grid, trees, starts, targets, _ = run_warmup(cfg, out_dir)
        else:
            grid, trees, starts, targets = _load_warmup(out_dir)
        curriculum = make_curriculum(cfg, grid, trees, starts, targets, actor, critic)
        # in place on a TransformedEnv, a new TransformedEnv around any other env
        train_env = train_env.append_transform(curriculum)

    env_steps = ckpt["env_steps"] if ckpt else 0
    # the run's cumulative wall time (warm-up included), carried across resumes
    wall_start = time.perf_counter() - (ckpt.get("wall_s", 0.0) if ckpt else 0.0)
    warmup_left = max(0, cfg.warmup_steps - env_steps)
    frames_per_batch = cfg.num_envs * task.episode_length
    if curriculum is not None and (warmup_left or ckpt is not None):
        # random-action warm-up episodes run on the env's own goals: the curriculum starts
        # with the first training episode, not with a critic that has never been trained. A
        # resumed run's collector resets its env while it is built, before the checkpoint
        # restores the curriculum: that episode gets the env's goal too, as the first training
        # episode of a fresh run does (its reset came at the warm-up's end)
        curriculum.freeze()
    exploration = HERExploration(actor, random_action_prob=cfg.random_action_prob, noise_std=cfg.noise_std)
    collector = make_collector(
        cfg, train_env, exploration, frames_per_batch=frames_per_batch, init_random_frames=warmup_left,
        seed=train_seed, device=device,
    )
    collected = iter(collector)

    # metrics.csv is the run's record; tensorboard or W&B, when asked for, get the same rows
    logger = make_logger(cfg, out_dir, run_hash)
    # everything whose state a checkpoint saves and a resume restores, by checkpoint key
    stateful = {"actor": actor, "critic": critic, "loss": loss_module, "actor_opt": actor_opt, "critic_opt": critic_opt}
    if curriculum is not None:
        stateful["curriculum"] = curriculum
    history: list[dict] = []
    start_cycle = 0
    if ckpt is not None:  # restore after everything is built, so construction-time RNG use doesn't matter
        for key, component in stateful.items():
            component.load_state_dict(ckpt[key])
        if ckpt["replay_buffer_dir"]:
            rb_dir = out_dir / ckpt["replay_buffer_dir"]
            if not (rb_dir / "storage").is_dir():
                raise CheckpointError(
                    f"{out_dir / 'checkpoint.pt'} names the replay buffer {rb_dir}, which is missing or incomplete: "
                    "restore that folder, or start a new run in another out_dir (a resume without its buffer "
                    "would not continue the same run)."
                )
            rb.loads(rb_dir)
        history = list(ckpt["history"])
        start_cycle = ckpt["cycle"]
        set_rng_state(ckpt["rng"])
    elif warmup_left:
        while env_steps < cfg.warmup_steps:
            batch = next_round(collected, collector, cfg, task.episode_length)
            env_steps += batch.numel()
            store(batch, rb, normalizer, cfg.normalizer_feed)
    if curriculum is not None:
        curriculum.unfreeze()
    # evaluation=async: the tests are played in a process of their own from a copy of the
    # cycle's weights; a checkpoint keeps the copies of the tests not reported yet
    evaluator = None
    if cfg.evaluation == "async":
        evaluator = ProcessEvaluator(
            make_test_env, actor, num_rollouts=cfg.test_rollouts, episode_length=task.episode_length, num_threads=cfg.threads
        )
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
        losses, train_success, moved, towards, clipped = [], [], [], [], []
        for _ in range(cfg.episodes_per_cycle // cfg.num_envs):
            batch = next_round(collected, collector, cfg, task.episode_length)
            env_steps += batch.numel()
            # success at the episode's last step, on the goal it was trained for (the
            # curriculum goal under HERDT), and the leading indicators of a run that does not
            # succeed yet: did the episode move the object (the achieved goal), which way
            train_success.append(batch["next", "is_success"][..., -1].float().reshape(-1))
            episode_moved, episode_towards = episode_progress(
                batch["achieved_goal"][..., 0, :], batch["next", "achieved_goal"][..., -1, :], batch["desired_goal"][..., 0, :]
            )
            moved.append(episode_moved.reshape(-1))
            towards.append(episode_towards.reshape(-1))
            # what the actor saw while playing the round: inputs the normaliser's clip flattened
            clipped.append(normalizer.clipped_share(batch["observation"], batch["desired_goal"]))
            store(batch, rb, normalizer, cfg.normalizer_feed)
            for _ in range(cfg.updates_per_episode):
                losses.append(update(rb.sample().to(device)))
            target_updater.step()
        # on an accelerator and in a compiled update the loss's NaN checks are deferred (no
        # host sync per update): the cycle's last ones are read here, before its metrics and
        # its checkpoint
        loss_module.raise_if_nonfinite()
        train_time = time.perf_counter() - t0
        # test rollouts after every test_every-th cycle and the last (a test costs 100 episodes)
        success = float("nan")
        if (cycle + 1) % cfg.test_every == 0 or cycle + 1 == cfg.cycles:
            if evaluator is None:
                success = success_rate(test_env, actor, cfg.test_rollouts, task.episode_length, seed=episode_seed(cfg, cycle, TEST_STREAM))
            else:  # the row's success_rate is filled in when the evaluator reports it
                evaluator.submit(cycle + 1, seed=episode_seed(cfg, cycle, TEST_STREAM))
            if cfg.keep_policies:  # the tested weights, for a retest on more episodes (recipes/retest.py)
                save_checkpoint(policy_path(out_dir, cycle + 1), {"env_steps": env_steps, "weights": actor.state_dict()})
        row = {
            "cycle": cycle + 1,
            "env_steps": env_steps,
            "success_rate": round(success, 4),
            "train_success_rate": round(float(torch.cat(train_success).mean()), 4),
            "moved_5cm": round(float((torch.cat(moved) > MOVED_DISTANCE).float().mean()), 4),
            "towards_goal_cm": round(100 * float(torch.cat(towards).mean()), 3),
            "clipped_share": round(float(torch.stack(clipped).mean()), 4),
            "loss_actor": float(torch.stack([l["loss_actor"] for l in losses]).mean()) if losses else float("nan"),
            "loss_value": float(torch.stack([l["loss_value"] for l in losses]).mean()) if losses else float("nan"),
            "train_time_s": round(train_time, 2),
            "cycle_time_s": round(time.perf_counter() - t0, 2),
            "wall_s": round(time.perf_counter() - wall_start, 1),
        }
        if curriculum is not None:
            goals = curriculum.pop_issued_goals()
            row["curriculum_done"] = int(curriculum.track_done.sum())
            row["curriculum_q"] = round(float(goals["q"].nanmean()), 4) if goals.numel() else float("nan")
            torch.save(goals.to_dict(), out_dir / f"curriculum-{cycle + 1:05d}.pt")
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
            "config": dataclasses.asdict(cfg),
            "cycle": cycle + 1,
            "env_steps": env_steps,
            "wall_s": row["wall_s"],
            **{key: component.state_dict() for key, component in stateful.items()},
            "history": history,
            "rng": rng_state(),
            "pending_tests": dict(evaluator.pending) if evaluator is not None else {},
        }
        with interrupts_deferred():  # Ctrl-C here waits until the cycle's files are all written
            save_run(out_dir, cfg, state, rb)
            write_metrics(out_dir, history)
        if cfg.progress:
            cycles.set_postfix(success=f"{success:.2f}", steps=env_steps)

    collector.shutdown()
    if evaluator is not None:
        evaluator.close()
    if test_env is not None:
        test_env.close()
    if start_cycle >= cfg.cycles:
        # a resume with nothing left to do: the figures are the finished run's already
        print(f"{out_dir} is already complete ({start_cycle} of {cfg.cycles} cycles); pass a larger cycles= to continue it.")
    else:
        write_figures(cfg, out_dir, history)
    return {
        "history": history,
        "out_dir": str(out_dir),
        "actor": actor,
        "critic": critic,
        "loss": loss_module,
        "optimizers": (actor_opt, critic_opt),
        "replay_buffer": rb,
        "curriculum": curriculum,
    }


def write_figures(cfg: Config, out_dir: Path, history: list[dict]) -> None:
    """The run's figures: curves; with HERDT the curriculum, the tree of track 0, the warm-up."""
    plots.plot_training_curves(history, out_dir / "curves.png", title=f"{cfg.task} {cfg.algo} seed {cfg.seed}")
    if cfg.algo == "herdt":
        curriculum = read_curriculum(out_dir)
        if curriculum is not None:
            plots.plot_curriculum(curriculum, out_dir / "curriculum.png", title=f"{cfg.task} curriculum goals, seed {cfg.seed}")
        grid, trees = _load_warmup(out_dir)[:2]
        cells = f"thresholds are grid cells: {grid.describe_cells()}"
        if cfg.herdt.tree == "goal_conditioned":  # one tree for every track, over relative cells
            cells = f"the goal-conditioned tree of every track; it reads cell - target cell + {grid.cells - 1}, {cells}"
        (out_dir / "tree.txt").write_text(f"# the evolved tree of track 0; {cells}\n{trees.to_text(track=0)}\n")
        trees.plot(out_dir / "tree.png", track=0, title=textwrap.fill(f"track 0; {cells}", 48))
        plots.plot_warmup_convergence(out_dir / "warmup.pt", out_dir / "warmup_convergence.png")


def store(batch: TensorDictBase, rb, normalizer, feed: str) -> None:
    """Adds a collector batch of whole episodes to the buffer, then feeds the normaliser.

    ``feed="episode"``: every transition of the new episodes (observation, desired and
    achieved goal). ``feed="buffer"``: one HER-relabelled sample from the buffer, as the
    authors' code does after each episode: the observations and next observations, each
    with its relabelled goal, so the goal statistics see the goals the networks train on.
    """
    batch = batch.reshape(-1)
    rb.extend(batch)
    if feed == "episode":
        normalizer.update(batch)
        return
    sample = rb.sample()
    goal = sample["desired_goal"]
    normalizer.update_tensors(
        torch.cat([sample["observation"], sample["next", "observation"]]), torch.cat([goal, goal])
    )


def _load_warmup(out_dir: Path):
    """The warm-up's products, as :func:`run_warmup` saved them (resume skips the evolution)."""
    from torchrl_herdt.trees.goal_grid import GoalGrid
    from torchrl_herdt.trees.tree import DecisionTree

    try:
        trees = DecisionTree.load(out_dir / "trees.pt")
    except (OSError, ValueError) as err:
        raise CheckpointError(f"the run's evolved trees cannot be read ({err}); restore trees.pt or start a new run.") from err
    saved = load_checkpoint(out_dir / "warmup.pt")  # a clear CheckpointError if it is missing or corrupt
    grid = GoalGrid(saved["grid_low"], saved["grid_cell_size"], saved["grid_cells"], rounding=saved["grid_rounding"])
    return grid, trees, saved["starts"], saved["targets"]


def _yaml(cfg: Config) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def _caused_by_interrupt(err: BaseException | None) -> bool:
    """Ctrl-C, or an error raised while handling it (library context managers may turn a
    KeyboardInterrupt into another exception on their way out)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def report_interrupt(cfg: Config, argv: list[str]) -> None:
    """What Ctrl-C left: the last completed cycle's checkpoint and how to resume from it."""
    out_dir = Path(cfg.out_dir or default_out_dir(cfg))
    if not (out_dir / "checkpoint.pt").is_file():
        print(f"\ninterrupted before the first cycle completed: {out_dir} has nothing to resume yet.", file=sys.stderr)
        return
    cycle = load_checkpoint(out_dir / "checkpoint.pt")["cycle"]
    args = [a for a in argv if not a.startswith(("resume=", "out_dir="))] + [f"out_dir={out_dir}", "resume=true"]
    print(
        f"\ninterrupted: the unfinished cycle is discarded, {out_dir} keeps the checkpoint of cycle {cycle}. "
        f"Resume with:\n  python recipes/train.py {' '.join(args)}",
        file=sys.stderr,
    )


def run_cli(cfg: Config) -> None:
    """One run as the command line asked for it: a bad run folder or task is one line and exit
    status 2, Ctrl-C says how to resume."""
    try:
        train(cfg)
    except (CheckpointError, FileExistsError, UnknownTaskError) as err:  # a task or run folder that cannot be used as asked
        exit_with_error(err)
    except BaseException as err:
        if not _caused_by_interrupt(err):
            raise
        report_interrupt(cfg, sys.argv[1:])
        raise SystemExit(130) from None


if __name__ == "__main__":
    import hydra
    from hydra.core.hydra_config import HydraConfig

    from recipes.config import HYDRA_CONFIG_NAME, config_from_hydra, register_hydra_configs

    register_hydra_configs()

    @hydra.main(version_base=None, config_path=None, config_name=HYDRA_CONFIG_NAME)
    def main(composed) -> None:
        # a multirun job's values are checked here, when the job starts
        try:
            cfg = config_from_hydra(composed)
        except ValueError as err:
            exit_with_error(err)
        # hydra's folder for this run: out_dir, the default, or the multirun job's sub-folder
        run_cli(dataclasses.replace(cfg, out_dir=HydraConfig.get().runtime.output_dir))

    main()
