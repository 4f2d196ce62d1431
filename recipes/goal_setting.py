"""The goals a run's episodes pursue besides the task's own: HERDT's warm-up and curriculum
(``algo=herdt``) and Hindsight Goal Generation's matched goals (``algo=hgg``), built for
``recipes/train.py`` by :func:`make_goal_setting`, and what a cycle records of them
(:func:`record_goal_setting`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

import torch
from tensordict import TensorDict
from torchrl.envs import EnvBase

from recipes import run_folder
from recipes.config import Config
from recipes.curriculum_history import save_hgg_goals
from recipes.utils import episode_seed, make_base_env
from torchrl_herdt.goals import detour_distance, goal_distance
from torchrl_herdt.envs.tasks import GoalTask, get_task
from torchrl_herdt.objectives import LossQValue


def make_goal_setting(cfg: Config, task: GoalTask, out_dir: Path, ckpt, actor, critic, loss_module):
    """The transform that sets the training episodes' goals, ``(goal_setting, planning_env)``:
    ``(None, None)`` for ``algo=her``; HERDT's curriculum over the trees of the warm-up (evolved
    and written into the run folder by a new run, read back by a resumed one); HGG's goal
    generation with the env of the training env's kind whose seeded resets tell each cycle's plan
    where its episodes will start (the training env's rounds are reset with the same seeds)."""
    if cfg.algo == "herdt":
        if ckpt is None:
            *warmup, result, summary = run_warmup(cfg)
            run_folder.save_warmup(out_dir, summary, *warmup, result)
        else:
            warmup = run_folder.load_warmup(out_dir)
        return make_curriculum(cfg, *warmup, actor, critic, loss_module=loss_module), None
    if cfg.algo == "hgg":
        with torch.random.fork_rng(devices=[]):
            planning_env = make_base_env(cfg.task, cfg.goal_distribution, num_envs=cfg.num_envs)
        return make_hgg(cfg, task, planning_env, loss_module), planning_env
    return None, None


def record_goal_setting(goal_setting, out_dir: Path, cycle: int, hgg_plan, played) -> dict:
    """What cycle ``cycle`` (counted from 1) records of its goals: HGG's pool takes the cycle's
    ``played`` episodes in and its plan is saved; HERDT's issued goals are saved. Returns the
    metrics row's columns of the goal setting (none for ``algo=her``)."""
    if hgg_plan is not None:
        for batch in played:
            goal_setting.add_episodes(batch)
        save_hgg_goals(out_dir, cycle, hgg_plan)
        return hgg_metrics(goal_setting, hgg_plan)
    if goal_setting is None:
        return {}
    goals = goal_setting.pop_issued_goals()
    run_folder.save_curriculum_goals(out_dir, cycle, goals)
    return {
        "curriculum_done": int(goal_setting.track_done.sum()),
        "curriculum_q": round(float(goals["q"].nanmean()), 4) if goals.numel() else float("nan"),
    }


# --------------------------------------------------------------------------- warm-up and curriculum (HERDT)
def run_warmup(cfg: Config):
    """Samples the tracks' start/target pairs from the task and evolves one tree per track:
    ``(grid, trees, starts, targets, result, summary)``, what
    :func:`recipes.run_folder.save_warmup` writes into the run folder (``summary``: how many
    trees reach their targets, how directly, in how many seconds)."""
    from torchrl_herdt.trees import EvolutionConfig
    from torchrl_herdt.trees.goal_grid import GoalGrid
    from torchrl_herdt.trees.warmup import blocked_cells_for_pairs, grid_for_pairs, sample_start_target_pairs, warm_up

    h = cfg.herdt
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution)
    env.set_seed(cfg.seed + 50_000)
    starts, targets = sample_start_target_pairs(env, h.num_tracks)  # full goal space [K, G]
    env.close()
    dims = task.grid_dims
    obstacles = task.obstacles_of(cfg.goal_distribution)  # their cells are blocked: the trees walk around
    grid_kind = h.grid or task.grid
    if grid_kind == "authors":
        grid = GoalGrid.authors_preset(dims, cells=h.grid_cells)
    else:
        grid = grid_for_pairs(starts[:, :dims], targets[:, :dims], cells=h.grid_cells, pad=h.grid_padding)
    evo_cfg = EvolutionConfig(
        population_size=h.population,
        generations=h.generations,  # None: EvolutionConfig's 40 (2-D) / 50 (3-D)
        episodes=h.episodes_per_evaluation,
        reward=h.grid_reward,
        bracket_share=h.bracket_share,
        early_stop=h.early_stop,
        cells=grid.cells,  # both kinds of tree walk the grid the curriculum maps goals with
    )
    t0 = time.perf_counter()
    if h.tree == "goal_conditioned":
        # one tree over cells relative to the target, evolved on all tracks' pairs at once
        from torchrl_herdt.trees.goal_conditioned import evolve_goal_conditioned_tree

        blocked = blocked_cells_for_pairs(grid, obstacles, starts[:, :dims], targets[:, :dims]) if obstacles else None
        result = evolve_goal_conditioned_tree(
            grid.to_cell(starts[:, :dims]),
            grid.to_cell(targets[:, :dims]),
            config=evo_cfg,
            seed=cfg.seed,
            blocked=blocked,
        )
        trees = result.tree
    else:
        result = warm_up(starts[:, :dims], targets[:, :dims], grid, config=evo_cfg, seed=cfg.seed, obstacles=obstacles)
        trees = result.trees
    # the curriculum is only as good as its trees: say how many reach their targets, how directly
    reached = result.reached
    manhattan = (grid.to_cell(targets[:, :dims]) - grid.to_cell(starts[:, :dims])).abs().sum(-1).clamp_min(1)
    summary = {
        "trees": int(reached.numel()),
        "reach_rate": round(float(reached.float().mean()), 4),
        "path_over_manhattan": round(float((result.path_length[reached] / manhattan[reached]).mean()), 3)
        if reached.any()
        else None,
        "seconds": round(time.perf_counter() - t0, 2),
    }
    print(f"warm-up: {summary['trees']} trees, {summary['reach_rate']:.0%} reach their targets, {summary['seconds']} s")
    return grid, trees, starts, targets, result, summary


def make_curriculum(cfg: Config, grid, trees, starts, targets, actor, critic, *, loss_module=None):
    """HERDT's :class:`~torchrl_herdt.transforms.curriculum.CurriculumGoalTransform` over the
    evolved trees, its Q-value feedback read from the run's actor and critic (``loss=ddpg``),
    or, for the losses that train copies of their Q heads (``td3``, ``sac``), from the
    parameters ``loss_module`` trains (:class:`~torchrl_herdt.objectives.LossQValue`: the min
    over the heads)."""
    from torchrl_herdt.modules.tree_policy import TreePolicy
    from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform

    h = cfg.herdt
    task = get_task(cfg.task)
    return CurriculumGoalTransform(
        TreePolicy(trees, grid, target_key="target" if h.tree == "goal_conditioned" else None),
        starts,
        targets,
        **({"actor": actor, "critic": critic} if cfg.loss == "ddpg" else {"value_fn": _trained_q_value(loss_module)}),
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


def _trained_q_value(loss_module) -> LossQValue:
    if loss_module is None:
        raise ValueError("a twin-critic loss's curriculum reads the Q heads the loss trains: pass loss_module=.")
    return LossQValue(loss_module)


# --------------------------------------------------------------------------- Hindsight Goal Generation (algo=hgg)
#: Where an HGG cycle's rounds take the seeds of their resets among the cycle's seeds
#: (:func:`episode_seed`): ``episodes_per_cycle`` consecutive ones from here on, clear of the
#: training, test and retest streams.
HGG_STREAM = 4_000
#: The resets HGG's ``max_dis`` (the largest distance between achieved and desired goal at a
#: reset) is taken over, as in the authors' code; and the seed they start from (beside the
#: warm-up's ``seed + 50_000``).
MAX_DIS_RESETS = 1_000
MAX_DIS_SEED = 60_000


def hgg_round_seeds(cfg: Config, cycle: int) -> list[int]:
    """The seed of each round's reset in HGG cycle ``cycle`` (counted from 0). A round's
    ``num_envs`` copies draw their episodes from it, as a batched env's copies do."""
    first = episode_seed(cfg, cycle, HGG_STREAM)
    return [first + r * cfg.num_envs for r in range(cfg.episodes_per_cycle // cfg.num_envs)]


def seeded_resets(env: EnvBase, seeds) -> tuple[torch.Tensor, torch.Tensor]:
    """The achieved and desired goals at ``env``'s reset after each seed, ``[len(seeds) * copies, G]``
    each (the seeds in order, a reset's copies in the order of their batch index)."""
    achieved, desired = [], []
    for seed in seeds:
        env.set_seed(seed)
        reset = env.reset()
        dim = reset["desired_goal"].shape[-1]
        achieved.append(reset["achieved_goal"].reshape(-1, dim))
        desired.append(reset["desired_goal"].reshape(-1, dim))
    return torch.cat(achieved), torch.cat(desired)


def largest_reset_distance(
    env: EnvBase,
    *,
    seed: int,
    resets: int = MAX_DIS_RESETS,
    distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
) -> float:
    """HGG's ``max_dis``: the largest distance between achieved and desired goal over ``resets``
    seeded resets of ``env`` (a batched env's copies count one each), Euclidean or, with
    ``distance``, ``distance(achieved, desired)`` (over the last dimension, as
    :func:`~torchrl_herdt.goals.detour_distance`)."""
    env.set_seed(seed)
    distances = []
    while sum(d.numel() for d in distances) < resets:
        reset = env.reset()
        distances.append((distance or goal_distance)(reset["achieved_goal"], reset["desired_goal"]).reshape(-1))
    return float(torch.cat(distances)[:resets].max())


def make_hgg(cfg: Config, task: GoalTask, planning_env: EnvBase, loss_module):
    """HGG's :class:`~torchrl_herdt.transforms.HGGGoalTransform` with the authors' settings (a pool
    of 1000 trajectories that moved more than 1 cm, ``c = 3``, ``L = 5``, noise of the task's
    success threshold on x and y), ``max_dis`` measured on ``planning_env`` (an env of the
    training env's task, goal distribution and copies), and the value ``V(s, g) = Q(s, pi(s, g), g)``
    of the critic the loss trains (the min over the Q heads for ``td3`` and ``sac``).

    With ``goal_distribution=obstacle``, ``max_dis``, the cost's initial-state term and the pool's
    1 cm test measure the distance around the box
    (:func:`~torchrl_herdt.goals.detour_distance`), as the authors' code does in that
    setting; elsewhere they are Euclidean."""
    from torchrl_herdt.transforms.hgg import HGGGoalTransform

    q = _trained_q_value(loss_module)
    distance = detour_distance if cfg.goal_distribution == "obstacle" else None

    def value(observation: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        td = TensorDict(observation=observation, desired_goal=goal, batch_size=goal.shape[:1])
        return q(td.to(q.device) if q.device is not None else td).to(goal.device)

    return HGGGoalTransform(
        largest_reset_distance(planning_env, seed=cfg.seed + MAX_DIS_SEED, distance=distance),
        value_fn=value,
        distance=distance,
        gamma=cfg.gamma,
        threshold=task.threshold,
        seed=cfg.seed,
    )


def plan_hgg_cycle(cfg: Config, hgg, planning_env: EnvBase, cycle: int) -> TensorDict:
    """Plans HGG cycle ``cycle``'s goals (counted from 0) before its first episode, as the authors
    do for each batch of episodes: ``planning_env`` draws the resets every round will start from
    (:func:`hgg_round_seeds`), and the pool is matched to all of the cycle's episodes at once.

    Returns the plan, one row per episode in reset order (batch ``[episodes_per_cycle]``):
    ``goal``, ``desired_goal``, ``initial_achieved_goal`` and ``trajectory`` (the pool's
    trajectory the goal came from, ``-1``: the env's goal)."""
    initial, desired = seeded_resets(planning_env, hgg_round_seeds(cfg, cycle))
    goals = hgg.plan(initial, desired)
    return TensorDict(
        goal=goals,
        desired_goal=desired,
        initial_achieved_goal=initial,
        trajectory=hgg.planned_trajectory.clone(),
        batch_size=goals.shape[:1],
    )


def start_hgg_round(cfg: Config, hgg, train_env: EnvBase, collector, cycle: int, round_index: int) -> None:
    """Starts a round of an HGG cycle from the resets its plan was made for: the training env
    is seeded with the round's seed and the collector resets it, handing out the round's goals.

    The collector reset its envs at the end of the last round already (the episodes it started
    there are never played): the hand-out goes back to this round's first goal."""
    train_env.set_seed(hgg_round_seeds(cfg, cycle)[round_index])
    hgg.seek(round_index * cfg.num_envs)
    collector.reset()


def hgg_metrics(hgg, plan: TensorDict) -> dict:
    """A cycle's HGG columns: the trajectories in the pool, the share of the cycle's episodes
    that got a goal from it, and the mean distance from their goals to the env's goals."""
    to_desired = torch.linalg.vector_norm(plan["goal"] - plan["desired_goal"], dim=-1)
    return {
        "hgg_pool": len(hgg.pool),
        "hgg_from_pool": round(float((plan["trajectory"] >= 0).float().mean()), 4),
        "hgg_to_desired": round(float(to_desired.mean()), 4),
    }
