"""The training recipe's builders (``make_*``, as in TorchRL's sota-implementations) and the
pieces of one cycle that ``recipes/train.py`` calls by name: the random streams of a run's
episodes, storing a round in the buffer, a cycle's metrics. The goals HERDT and HGG set are
:mod:`recipes.goal_setting`'s."""

from __future__ import annotations

import copy
import random
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase
from torchrl.record.loggers import get_logger

from recipes.config import Config, config_dict
from torchrl_herdt.envs.tasks import GoalTask, get_task
from torchrl_herdt.evaluation import ProcessEvaluator, success_rate
from torchrl_herdt.goals import MOVED_DISTANCE, SparseGoalReward, episode_progress
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic, make_q_heads, make_sac_actor
from torchrl_herdt.modules.exploration import HERExploration
from torchrl_herdt.objectives import ForeachSoftUpdate, HERDDPGLoss, HERSACLoss, HERTD3Loss

TEST_BATCH = 25  # test episodes played side by side (100 = 4 batched rollouts)


# --------------------------------------------------------------------------- random streams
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


def seed_everything(seed: int) -> None:
    torch.manual_seed(seed)
    np.random.seed(seed)
    random.seed(seed)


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


# --------------------------------------------------------------------------- environments
def make_base_env(task: str, goal_distribution: str, num_envs: int = 1) -> EnvBase:
    """The task's environment from the task registry; with ``num_envs > 1`` one batched env
    of that many copies."""
    return get_task(task).make(goal_distribution, num_envs=num_envs)


def make_train_env(cfg: Config, seed: int) -> EnvBase:
    """The training env the learner's process steps (``num_envs`` copies batched in one env:
    the workers-equivalent protocol plays them side by side per round)."""
    env = make_base_env(cfg.task, cfg.goal_distribution, num_envs=cfg.num_envs)
    env.set_seed(seed)
    return env


# --------------------------------------------------------------------------- networks, loss, optimisers
#: The losses ``loss=`` names: what :func:`make_loss` builds.
LOSSES = ("ddpg", "td3", "sac")
#: Q heads of the twin-critic losses (TD3's and SAC's two).
NUM_Q_HEADS = 2


def make_networks(cfg: Config, env: EnvBase, device=None):
    """The run's actor, critic and their shared normaliser, sized by ``env``'s specs: what a
    checkpoint's or a kept policy's weights load into.

    ``loss=ddpg``: DDPG's deterministic actor and its critic. ``loss=td3``: the same actor and
    :data:`NUM_Q_HEADS` Q heads (an ``nn.ModuleList``; the loss trains copies of them, see
    :class:`~torchrl_herdt.objectives.HERTD3Loss`). ``loss=sac``: SAC's ``TanhNormal`` actor
    over the same normaliser, and the Q heads."""
    actor, critic, normalizer = make_ddpg_actor_critic(
        env.observation_spec["observation"].shape[-1],
        env.observation_spec["desired_goal"].shape[-1],
        env.action_spec.shape[-1],
        hidden_sizes=(cfg.hidden_size,) * 3,
        init=cfg.init,
        clip=cfg.normalizer_clip,
        device=device,
    )
    if cfg.loss == "ddpg":
        return actor, critic, normalizer
    heads = torch.nn.ModuleList(make_q_heads(critic, NUM_Q_HEADS, init=cfg.init))
    if cfg.loss == "sac":
        actor = make_sac_actor(
            normalizer, env.action_spec.shape[-1], hidden_sizes=(cfg.hidden_size,) * 3, init=cfg.init, device=device
        )
    return actor, heads, normalizer


def make_loss(cfg: Config, actor, critic):
    """The ``cfg.loss`` learner and its target networks' soft update (``polyak``, once per round).

    ``ddpg``: :class:`~torchrl_herdt.objectives.HERDDPGLoss` (target clipping, action L2).
    ``td3``: :class:`~torchrl_herdt.objectives.HERTD3Loss` over the Q heads (TorchRL's target
    policy smoothing, the clipped target, action L2, the actor updated every second update).
    ``sac``: :class:`~torchrl_herdt.objectives.HERSACLoss` (TorchRL's learned temperature and
    its ``-dim(A)`` target entropy, the clipped target). All use ``clip_placement`` and the
    TD(0) estimator at ``gamma``; TD3 and SAC keep TorchRL's smooth-L1 Q loss."""
    if cfg.loss == "ddpg":
        loss_module = HERDDPGLoss(actor, critic, action_l2=cfg.action_l2, clip_placement=cfg.clip_placement)
    elif cfg.loss == "td3":
        loss_module = HERTD3Loss(actor, list(critic), action_l2=cfg.action_l2, clip_placement=cfg.clip_placement)
    elif cfg.loss == "sac":
        loss_module = HERSACLoss(actor, list(critic), clip_placement=cfg.clip_placement)
    else:
        raise ValueError(f"loss must be one of {LOSSES}, got {cfg.loss!r}.")
    loss_module.make_value_estimator(gamma=cfg.gamma)
    return loss_module, ForeachSoftUpdate(loss_module, eps=cfg.polyak)  # TorchRL's eps is the polyak coefficient


def make_optimizers(cfg: Config, loss_module) -> dict[str, torch.optim.Adam]:
    """Adam for each parameter group the loss trains, by checkpoint key: ``actor_opt`` and
    ``critic_opt`` (TorchRL's losses hold the parameters as ``<network>_params``; for DDPG they
    are the networks' own tensors, in the networks' order, so checkpoints of either
    construction load into the other; for TD3 and SAC the critic's are the Q heads' stacked
    copies), and for SAC ``alpha_opt`` over the log-temperature (at ``lr_actor``).

    The fused kernel does the same Adam step as the default per-tensor loop on CPU, at a third
    of its cost (0.85 vs 2.78 ms for both nets: benchmarks/studies/performance.md, the DDPG update)."""
    critic_params = (
        loss_module.value_network_params if isinstance(loss_module, HERDDPGLoss) else loss_module.qvalue_network_params
    )
    optimizers = {
        "actor_opt": torch.optim.Adam(loss_module.actor_network_params.parameters(), lr=cfg.lr_actor, fused=True),
        "critic_opt": torch.optim.Adam(critic_params.parameters(), lr=cfg.lr_critic, fused=True),
    }
    if isinstance(loss_module, HERSACLoss) and not loss_module.fixed_alpha:
        optimizers["alpha_opt"] = torch.optim.Adam([loss_module.log_alpha], lr=cfg.lr_actor, fused=True)
    return optimizers


def make_exploration(cfg: Config, actor):
    """The training policy: DDPG's and TD3's actor with HER's exploration (uniform actions with
    ``random_action_prob``, else Gaussian noise); SAC's stochastic actor as it is (it samples
    under the collector's ``ExplorationType.RANDOM``, and plays its deterministic action in
    the tests)."""
    if cfg.loss == "sac":
        return actor
    return HERExploration(actor, random_action_prob=cfg.random_action_prob, noise_std=cfg.noise_std)


def make_update(
    loss_module,
    actor_opt,
    critic_opt,
    alpha_opt=None,
    *,
    compile: bool,
    backend: str = "inductor",
    parallel_branches: bool = False,
):
    """One update on a sampled batch (the losses, one backward, the Adam steps); returns the
    detached ``loss_actor`` and ``loss_value`` (TD3's and SAC's ``loss_qvalue``). ``compile``:
    the loss (its forward and, through AOT autograd, its backward) goes through
    ``torch.compile`` after one eager call (TorchRL's ``compile_with_warmup``);
    ``HERDDPGLoss`` traces as one graph, its NaN checks then read by ``raise_if_nonfinite``
    (TD3 and SAC have not been compiled here). Compiling the optimiser steps too was slower
    here (benchmarks/studies/performance.md, "torch.compile and bf16"). ``backend`` is
    ``torch.compile``'s.

    A loss with a ``policy_delay`` (:class:`~torchrl_herdt.objectives.HERTD3Loss`) moves the
    actor on every ``policy_delay``-th call only (the count restarts with the update function:
    a resumed run's delay phase is a fresh run's when a cycle's updates are a multiple of it).
    ``alpha_opt``: SAC's temperature optimiser, stepped on ``loss_alpha``.

    ``parallel_branches`` (``HERDDPGLoss``, eager): the actor's loss and backward run in a
    thread of their own beside the critic's (:meth:`~torchrl_herdt.objectives.HERDDPGLoss.compute_gradients`),
    the same gradients bit for bit; the thread lives as long as the update function."""
    loss_fn = loss_module
    if compile:
        from torchrl._utils import compile_with_warmup

        loss_fn = compile_with_warmup(loss_module, warmup=1, backend=backend)
    if isinstance(loss_module, HERDDPGLoss):
        if parallel_branches and not compile:
            # the executor's thread ends when the update function is dropped
            executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="actor-branch")

            def gradients(sample: TensorDictBase) -> TensorDictBase:
                return loss_module.compute_gradients(sample, executor=executor)

        else:

            def gradients(sample: TensorDictBase) -> TensorDictBase:
                loss = loss_fn(sample)
                (loss["loss_actor"] + loss["loss_value"]).backward()
                return loss

        def update(sample: TensorDictBase) -> TensorDictBase:
            actor_opt.zero_grad(set_to_none=True)
            critic_opt.zero_grad(set_to_none=True)
            loss = gradients(sample)
            actor_opt.step()
            critic_opt.step()
            return loss.select("loss_actor", "loss_value").detach()

        return update

    policy_delay = getattr(loss_module, "policy_delay", 1)
    calls = 0

    def update(sample: TensorDictBase) -> TensorDictBase:
        nonlocal calls
        calls += 1
        move_actor = calls % policy_delay == 0
        loss = loss_fn(sample)
        optimizers = [critic_opt] + ([actor_opt] if move_actor else []) + ([alpha_opt] if alpha_opt is not None else [])
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        total = loss["loss_qvalue"]
        if move_actor:
            total = total + loss["loss_actor"]
        if alpha_opt is not None:
            total = total + loss["loss_alpha"]
        total.backward()
        for opt in optimizers:
            opt.step()
        return TensorDict(loss_actor=loss["loss_actor"], loss_value=loss["loss_qvalue"]).detach()

    return update


# --------------------------------------------------------------------------- replay buffer
def make_replay_buffer(cfg: Config, task: GoalTask, device):
    """The replay buffer with HER relabelling on sampling; with ``replay_priority=energy``
    episodes drawn in proportion to their energy (the potential energy on the task's
    ``height_dim`` too, where it has one: Fetch's)."""
    from torchrl_herdt.data import make_her_replay_buffer
    from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
    from torchrl_herdt.transforms.her import HERRelabelTransform

    her = HERRelabelTransform(SparseGoalReward(task.threshold), strategy=cfg.her_strategy, her_ratio=cfg.her_ratio)
    energy = EpisodeEnergyTransform(height_dim=task.height_dim) if cfg.replay_priority == "energy" else None
    return make_her_replay_buffer(
        her, capacity=cfg.buffer_size, batch_size=cfg.batch_size, device=device, energy=energy
    )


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


# --------------------------------------------------------------------------- a cycle's metrics
class CycleMetrics:
    """What one cycle's rounds and updates say, gathered round by round into a metrics row.

    Success at an episode's last step is on the goal it was trained for (the curriculum goal
    under HERDT); ``moved_5cm`` and ``towards_goal_cm`` are the leading indicators of a run that
    does not succeed yet (did the episode move the object, which way), in the row only for a
    task with an object (``has_object``: Push, Slide, PickAndPlace, not Reach or a point);
    ``clipped_share`` is how much of what the actor saw the normaliser's clip flattened.
    """

    def __init__(self, *, has_object: bool) -> None:
        self.has_object = has_object
        self.losses, self.train_success, self.moved, self.towards, self.clipped = [], [], [], [], []

    def add_round(self, batch: TensorDictBase, normalizer) -> None:
        self.train_success.append(batch["next", "is_success"][..., -1].float().reshape(-1))
        if self.has_object:
            moved, towards = episode_progress(
                batch["achieved_goal"][..., 0, :],
                batch["next", "achieved_goal"][..., -1, :],
                batch["desired_goal"][..., 0, :],
            )
            self.moved.append(moved.reshape(-1))
            self.towards.append(towards.reshape(-1))
        self.clipped.append(normalizer.clipped_share(batch["observation"], batch["desired_goal"]))

    def add_update(self, losses: TensorDictBase) -> None:
        self.losses.append(losses)

    def row(self) -> dict:
        def mean_loss(key: str) -> float:
            return float(torch.stack([loss[key] for loss in self.losses]).mean()) if self.losses else float("nan")

        row = {"train_success_rate": round(float(torch.cat(self.train_success).mean()), 4)}
        if self.has_object:
            row["moved_5cm"] = round(float((torch.cat(self.moved) > MOVED_DISTANCE).float().mean()), 4)
            row["towards_goal_cm"] = round(100 * float(torch.cat(self.towards).mean()), 3)
        return {
            **row,
            "clipped_share": round(float(torch.stack(self.clipped).mean()), 4),
            "loss_actor": mean_loss("loss_actor"),
            "loss_value": mean_loss("loss_value"),
        }


# --------------------------------------------------------------------------- tests of a cycle's policy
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


# --------------------------------------------------------------------------- logging
def make_evaluator(cfg: Config, make_test_env, actor, episode_length: int) -> ProcessEvaluator:
    """``evaluation=async``'s evaluator: the tests played in a process of their own, from a copy
    of the cycle's weights, on the env ``make_test_env`` builds there."""
    return ProcessEvaluator(
        make_test_env, actor, num_rollouts=cfg.test_rollouts, episode_length=episode_length, num_threads=cfg.threads
    )


def make_logger(cfg: Config, out_dir: Path, run_hash: str):
    """TorchRL's logger for ``cfg.logger`` (``None`` for none: metrics.csv is always written)."""
    if cfg.logger in ("csv", "tensorboard"):
        return get_logger(cfg.logger, logger_name=str(out_dir), experiment_name="logs")
    if cfg.logger == "wandb":
        from torchrl.record.loggers.wandb import WandbLogger

        # one W&B run per run folder and configuration: a resume appends to it
        logger = WandbLogger(
            exp_name=out_dir.name,
            save_dir=str(out_dir),
            project=cfg.wandb_project,
            id=f"{out_dir.name}-{run_hash}",
            resume="allow",
            log_env_packages=False,
        )
        logger.log_hparams(config_dict(cfg))
        return logger
    return None
