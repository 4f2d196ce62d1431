"""The training loop's collection: TorchRL's collectors for each ``collector=`` back-end
(``single``, ``multiprocess``, ``distributed``, ``ray``) and ``collection=async``, the
workers' envs, and one round of whole episodes from whichever collector."""

from __future__ import annotations

import functools
import socket

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from recipes.config import Config, envs_in_learner
from torchrl_herdt.envs.tasks import GoalTask, get_task


class EpisodeCollector(Collector):
    """TorchRL's single-process :class:`~torchrl.collectors.Collector` without trajectory ids.

    Every round the recipe asks for holds whole episodes (``num_envs`` of them, each ending at
    its last step), and the HER and energy transforms find the episodes of a batch from its
    done flags where it has no ``("collector", "traj_ids")``. Keeping the ids is the collector's
    per-step bookkeeping the recipe never reads: with them a one-env round makes 1,501 function
    calls per step against 1,252 and takes ~7% more CPU time
    (``benchmarks/bench_collection_floor.py --traj-ids``). The rounds are otherwise the
    same to the last bit. A buffer written with the ids (a checkpoint from before) takes rounds
    without them: its sampling reads neither.

    The class (rather than ``functools.partial``) is what ``collection=async`` hands TorchRL as
    its worker's ``collector_class``: TorchRL sets class attributes on it.

    Examples:
        >>> from torchrl_herdt import PointGoalEnv
        >>> from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
        >>> actor, _, _ = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
        >>> env = PointGoalEnv(2, batch_size=(2,))
        >>> collector = EpisodeCollector(
        ...     env, actor, frames_per_batch=100, total_frames=-1, auto_register_policy_transforms=False
        ... )
        >>> batch = next(iter(collector))
        >>> batch.batch_size, "collector" in batch.keys()
        (torch.Size([2, 50]), False)
        >>> collector.shutdown()
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, track_traj_ids=False, **kwargs)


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
    ``single`` and ``collection="async"`` collect with :class:`EpisodeCollector` (no trajectory
    ids); ``multiprocess`` keeps TorchRL's, which stitch its workers' batches together.
    """
    common = dict(frames_per_batch=frames_per_batch, init_random_frames=init_random_frames)
    if cfg.collection == "async":
        from torchrl.collectors import AsyncCollector

        # the worker starts the next round as soon as it has handed over the last one; the
        # learner's weight updates reach it through shared memory while it plays
        env = functools.partial(make_worker_env, get_task(cfg.task), cfg.goal_distribution, cfg.num_envs, seed)
        return AsyncCollector(
            env,
            policy,
            total_frames=-1,
            device="cpu",
            auto_register_policy_transforms=False,
            num_threads=cfg.threads,
            collector_class=EpisodeCollector,
            **common,
        )
    if cfg.collector == "single":
        return EpisodeCollector(
            train_env,
            policy,
            total_frames=-1,
            auto_register_policy_transforms=False,
            # naming every device lets the collector skip casting the step's tensordict to the
            # env's device (a no-op copy on CPU; 0.13 ms per step with GymGoalEnv:
            # benchmarks/bench_collector_step.py in benchmarks/studies/performance.md)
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
            envs,
            policy,
            total_frames=-1,
            cat_results="stack",
            device="cpu",
            auto_register_policy_transforms=False,
            # the learner keeps its threads (TorchRL would give it those the workers leave)
            num_threads=cfg.threads,
            **common,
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
        # a local instance: its actors run this environment's interpreter, whose install of the
        # package (pyproject.toml) lets them import the env factory from `recipes`
        ray_init = {"num_cpus": cfg.collector_workers, "include_dashboard": False}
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
