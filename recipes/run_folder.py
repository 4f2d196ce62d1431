"""A run's folder on disk: the one place that names its files and reads and writes them.

A run folder (``out_dir``) holds:

- ``config.yaml``: the run's :class:`~recipes.config.Config` (:func:`write_config`, :func:`read_config`);
- ``metrics.csv``: one row per cycle (:func:`write_metrics`, :func:`read_metrics`);
- ``checkpoint.pt`` and ``replay_buffer-<cycle>/``: everything a resume restores (:func:`save_run`;
  its components by key: :func:`checkpoint_components`; its trained networks: :func:`load_trained_networks`);
- ``policies/cycle-<cycle>.pt``: the tested weights of each cycle with ``keep_policies=true``
  (:func:`policy_path`), and ``retest.csv``: their retests on more episodes (:func:`read_retest`);
- with HERDT, ``warmup.pt``, ``warmup_summary.json`` and ``trees.pt`` (:func:`save_warmup`,
  :func:`load_warmup`) and ``curriculum-<cycle>.pt`` (:mod:`recipes.curriculum_history`);
- the figures (:func:`write_figures`).

``recipes/train.py`` writes it; ``retest.py``, ``sweep.py``, ``inspect_policy.py`` and
``analyse_replay.py`` read it through this module, so none of them imports another script.
"""

from __future__ import annotations

import csv
import json
import shutil
import textwrap
from pathlib import Path

import torch

from recipes import plots
from recipes.config import Config, config_differences, default_out_dir, saved_config
from recipes.curriculum_history import read_curriculum, read_hgg_goals
from torchrl_herdt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_herdt.envs.tasks import get_task

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.csv"
CHECKPOINT_FILE = "checkpoint.pt"
#: the folder of a run's kept policies, and the retest's record, inside the run folder
POLICIES_DIR = "policies"
RETEST_FILE = "retest.csv"
RETEST_COLUMNS = ("cycle", "env_steps", "rollouts", "success_rate", "seed")
#: the column :func:`read_metrics` adds where a run has retests
RETEST_COLUMN = "success_rate_retest"


# --------------------------------------------------------------------------- configuration
def config_yaml(cfg: Config) -> str:
    from omegaconf import OmegaConf

    return OmegaConf.to_yaml(OmegaConf.structured(cfg))


def write_config(out_dir: Path, cfg: Config) -> None:
    (Path(out_dir) / CONFIG_FILE).write_text(config_yaml(cfg))


def repository_relative(path: Path) -> str:
    """``path`` relative to the root of the git repository that holds it (a checkout or a git
    worktree), for files that are committed: they must not carry a machine's paths.

    Raises:
        ValueError: ``path`` lies in no repository.
    """
    path = Path(path).resolve()
    for root in (path, *path.parents):
        if (root / ".git").exists():
            return path.relative_to(root).as_posix()
    raise ValueError(
        f"{path} lies in no git repository: publish runs made inside the repository (out_dir=benchmarks/runs/...)."
    )


def relative_config_yaml(out_dir: Path) -> str:
    """A run's ``config.yaml`` with its ``out_dir`` made relative to its repository
    (:func:`repository_relative`), the form in which it is committed."""
    lines = (Path(out_dir) / CONFIG_FILE).read_text().splitlines()
    relative = repository_relative(out_dir)
    return "\n".join(f"out_dir: {relative}" if line.startswith("out_dir:") else line for line in lines) + "\n"


def read_config(out_dir: Path) -> Config:
    """The :class:`Config` a run was made with, from its ``config.yaml`` (settings the recipe
    added later read as their defaults)."""
    from omegaconf import OmegaConf

    path = Path(out_dir) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{out_dir} has no {CONFIG_FILE}: it is not a training run.")
    return saved_config(OmegaConf.to_container(OmegaConf.load(path)))


# --------------------------------------------------------------------------- metrics
def write_metrics(out_dir: Path, history: list[dict]) -> None:
    if not history:
        return
    # every column any row has (a run resumed by a newer recipe may log more than its first rows)
    keys = list(dict.fromkeys(k for row in history for k in row))
    lines = [",".join(keys)] + [",".join(str(row.get(k, "")) for k in keys) for row in history]
    tmp = Path(out_dir) / (METRICS_FILE + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(Path(out_dir) / METRICS_FILE)


def read_metrics(out_dir: Path) -> list[dict]:
    """The rows of a run's ``metrics.csv``, as floats; with a ``retest.csv`` beside it each row
    also has ``success_rate_retest``: the retest's success where the cycle was retested on more
    episodes, the training's test where it was not."""
    path = Path(out_dir) / METRICS_FILE
    if not path.is_file():
        return []
    with open(path) as f:
        # a column the recipe added after a run's first cycles is empty in those rows
        rows = [{k: float(v) if v != "" else float("nan") for k, v in row.items()} for row in csv.DictReader(f)]
    retested = read_retest(out_dir)
    if retested:
        for row in rows:
            hit = retested.get(int(row["cycle"]))
            row[RETEST_COLUMN] = hit["success_rate"] if hit is not None else row["success_rate"]
    return rows


# --------------------------------------------------------------------------- kept policies and retests
def policy_path(out_dir: Path, cycle: int) -> Path:
    """Where a run keeps the policy it tested after ``cycle`` (1-based, as ``metrics.csv``)."""
    return Path(out_dir) / POLICIES_DIR / f"cycle-{cycle:05d}.pt"


def kept_cycles(out_dir: Path) -> set[int]:
    """The cycles whose tested policy the run keeps."""
    return {int(p.stem.split("-")[1]) for p in (Path(out_dir) / POLICIES_DIR).glob("cycle-*.pt")}


def read_retest(out_dir: Path) -> dict[int, dict]:
    """``retest.csv`` of a run folder by cycle (empty when it has none)."""
    path = Path(out_dir) / RETEST_FILE
    if not path.is_file():
        return {}
    with open(path) as f:
        # files written before the seed column: their episodes are not known (None)
        return {
            int(row["cycle"]): {
                "cycle": int(row["cycle"]),
                "env_steps": int(row["env_steps"]),
                "rollouts": int(row["rollouts"]),
                "success_rate": float(row["success_rate"]),
                "seed": int(row["seed"]) if row.get("seed") not in (None, "") else None,
            }
            for row in csv.DictReader(f)
        }


def write_retest(out_dir: Path, rows: dict[int, dict]) -> None:
    def cell(value) -> str:
        return "" if value is None else str(value)

    lines = [",".join(RETEST_COLUMNS)] + [",".join(cell(rows[c].get(k)) for k in RETEST_COLUMNS) for c in sorted(rows)]
    tmp = Path(out_dir) / (RETEST_FILE + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(Path(out_dir) / RETEST_FILE)


# --------------------------------------------------------------------------- checkpoints
def open_run(cfg: Config) -> tuple[Path, dict | None]:
    """The run's folder (made if it is new, its ``config.yaml`` written) and the checkpoint a
    resume continues from (``None`` for a new run).

    ``resume=auto`` continues a run that has a checkpoint and starts one that has none (a
    resubmitted sweep); ``resume=true`` insists on the checkpoint, which must have been written
    by the same configuration (the settings that differ are named).
    """
    out_dir = Path(cfg.out_dir or default_out_dir(cfg))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / CHECKPOINT_FILE
    has_checkpoint = path.exists()
    resuming = cfg.resume is True or (cfg.resume == "auto" and has_checkpoint)
    if not resuming and has_checkpoint:
        raise FileExistsError(
            f"{out_dir} already holds a run; pass resume=true to continue it or pick another out_dir."
        )
    ckpt = load_checkpoint(path) if resuming else None
    if ckpt is not None:
        if not isinstance(ckpt.get("config"), dict):
            raise CheckpointError(f"checkpoint {path} holds no run configuration; it is not this recipe's.")
        diffs = config_differences(ckpt["config"], cfg)
        if diffs:
            raise CheckpointError(f"checkpoint {path} was written by another configuration: " + "; ".join(diffs))
    write_config(out_dir, cfg)
    return out_dir, ckpt


def _loss_trains_the_critic(cfg: Config) -> bool:
    # DDPG's loss trains the critic's own tensors; TD3's and SAC's train stacked copies of the
    # Q heads (their ``qvalue_network_params``), leaving the heads with their initial weights
    return cfg.loss == "ddpg"


def checkpoint_components(cfg: Config, *, actor, critic, loss_module, optimizers: dict, goal_setting=None) -> dict:
    """Everything of the learner whose state a run's checkpoint saves and a resume restores, by
    checkpoint key: ``actor``, ``critic`` where it is the module the loss trains, ``loss``, the
    optimisers (:func:`recipes.utils.make_optimizers`'s keys) and ``curriculum``, the goal
    setting of HERDT or HGG where the run has one.

    ``loss=ddpg`` trains the critic in place: the checkpoint's ``critic`` is the trained critic,
    as in every checkpoint of a DDPG run. ``loss=td3`` and ``loss=sac`` train copies of the Q
    heads, which the ``loss`` entry saves (``qvalue_network_params``, stacked): the heads
    :func:`~recipes.utils.make_networks` built are never trained, so the checkpoint has no
    ``critic``. A TD3 or SAC checkpoint written before this rule (with the untrained heads under
    ``critic``) resumes all the same: a resume restores the components listed here and does not
    read that entry.

    Args:
        cfg (Config): the run's configuration (its ``loss``).

    Keyword Args:
        actor, critic, loss_module: :func:`~recipes.utils.make_networks`'s actor and critic and
            :func:`~recipes.utils.make_loss`'s loss over them.
        optimizers (dict): :func:`~recipes.utils.make_optimizers`'s optimisers, by key.
        goal_setting (Transform, optional): :func:`recipes.goal_setting.make_goal_setting`'s
            curriculum or goal generation. Defaults to none (``algo=her``).

    Examples:
        >>> from recipes.config import Config
        >>> from recipes.utils import make_base_env, make_loss, make_networks, make_optimizers
        >>> cfg = Config(task="Point2D", goal_distribution="interval", loss="td3", hidden_size=8)
        >>> env = make_base_env(cfg.task, cfg.goal_distribution)
        >>> actor, critic, _ = make_networks(cfg, env)
        >>> loss_module, _ = make_loss(cfg, actor, critic)
        >>> components = checkpoint_components(
        ...     cfg, actor=actor, critic=critic, loss_module=loss_module, optimizers=make_optimizers(cfg, loss_module)
        ... )
        >>> list(components)
        ['actor', 'loss', 'actor_opt', 'critic_opt']
    """
    components = {"actor": actor}
    if _loss_trains_the_critic(cfg):
        components["critic"] = critic
    components = {**components, "loss": loss_module, **optimizers}
    if goal_setting is not None:
        components["curriculum"] = goal_setting
    return components


def load_trained_networks(ckpt: dict, env, *, device=None):
    """The actor a run's checkpoint saved and its Q with the critic weights the loss trained,
    built as the recipe builds them (:func:`~recipes.utils.make_networks` and
    :func:`~recipes.utils.make_loss` under the checkpoint's configuration, sized by ``env``).

    The Q is a :class:`~torchrl_herdt.objectives.LossQValue` over the loss: ``Q(s, pi(s), g)``
    at the actor's deterministic action (SAC's: the tanh of its Gaussian's location), read from
    the checkpoint's ``critic`` for ``loss=ddpg`` and from its ``loss`` entry for ``td3`` and
    ``sac`` (the minimum over the trained Q heads; see :func:`checkpoint_components`): the Q
    that HERDT's curriculum reads during training.

    Args:
        ckpt (dict): a run's checkpoint (:func:`save_run`), or any dict with its ``config``,
            ``actor`` and, by loss, ``critic`` or ``loss`` entries.
        env (EnvBase): an env of the run's task: its specs size the networks.

    Keyword Args:
        device (torch.device, optional): where the networks live. Defaults to the CPU.

    Returns:
        ``(actor, q_value)``: the actor with the saved weights and the trained Q (one value per
        batch entry of the tensordict it is called on).
    """
    from recipes.utils import make_loss, make_networks
    from torchrl_herdt.objectives import LossQValue

    cfg = saved_config(ckpt["config"])
    actor, critic, _ = make_networks(cfg, env, device=device)
    loss_module, _ = make_loss(cfg, actor, critic)
    actor.load_state_dict(ckpt["actor"])
    if _loss_trains_the_critic(cfg):
        critic.load_state_dict(ckpt["critic"])  # in place: the loss reads the critic's own tensors
    else:
        loss_module.load_state_dict(ckpt["loss"])
    return actor, LossQValue(loss_module)


def save_run(out_dir: Path, cfg: Config, state: dict, rb) -> None:
    """Writes the replay buffer under a per-cycle name, then the checkpoint that points to it."""
    rb_dir = f"replay_buffer-{state['cycle']:05d}"
    if cfg.checkpoint_buffer:
        tmp = out_dir / (rb_dir + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        rb.dumps(tmp)
        shutil.rmtree(out_dir / rb_dir, ignore_errors=True)
        tmp.rename(out_dir / rb_dir)
    save_checkpoint(out_dir / CHECKPOINT_FILE, {**state, "replay_buffer_dir": rb_dir if cfg.checkpoint_buffer else ""})
    for old in out_dir.glob("replay_buffer-*"):  # only the buffer the checkpoint names stays
        if old.name != rb_dir:
            shutil.rmtree(old, ignore_errors=True)


def load_replay_buffer(out_dir: Path, ckpt: dict, rb) -> None:
    """Fills ``rb`` from the replay buffer the checkpoint names (none when the run was made
    with ``checkpoint_buffer=false``)."""
    if not ckpt["replay_buffer_dir"]:
        return
    rb_dir = out_dir / ckpt["replay_buffer_dir"]
    if not (rb_dir / "storage").is_dir():
        raise CheckpointError(
            f"{out_dir / CHECKPOINT_FILE} names the replay buffer {rb_dir}, which is missing or incomplete: "
            "restore that folder, or start a new run in another out_dir (a resume without its buffer "
            "would not continue the same run)."
        )
    rb.loads(rb_dir)


def saved_transitions(run_dir: Path):
    """Every transition of a run's last saved replay buffer, in the order they were stored
    (memory-mapped); an error if there is none or if it wrapped (its first cycles are gone)."""
    dumps = sorted(Path(run_dir).glob("replay_buffer-*"))
    if not dumps:
        raise FileNotFoundError(f"{run_dir} holds no replay_buffer-NNNNN folder (was checkpoint_buffer off?).")
    written = json.loads((dumps[-1] / "writer" / "metadata.json").read_text())["write_count"]
    from tensordict import TensorDict

    td = TensorDict.load_memmap(dumps[-1] / "storage")
    if written > td.shape[0]:
        raise ValueError(
            f"{run_dir}: the buffer wrapped ({written} > {td.shape[0]} transitions); early cycles are gone."
        )
    return td[:written]


def save_policy(out_dir: Path, cycle: int, env_steps: int, actor) -> None:
    """Keeps the weights a cycle tested, for a retest on more episodes (``recipes/retest.py``)."""
    save_checkpoint(policy_path(out_dir, cycle), {"env_steps": env_steps, "weights": actor.state_dict()})


def save_curriculum_goals(out_dir: Path, cycle: int, goals) -> None:
    """The curriculum goals a cycle issued (:mod:`recipes.curriculum_history` reads them)."""
    torch.save(goals.to_dict(), Path(out_dir) / f"curriculum-{cycle:05d}.pt")


# --------------------------------------------------------------------------- the warm-up's products (HERDT)
def save_warmup(out_dir: Path, summary: dict, grid, trees, starts, targets, result) -> None:
    (out_dir / "warmup_summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    torch.save(
        {
            "starts": starts,
            "targets": targets,
            "grid_low": grid.low,
            "grid_cell_size": grid.cell_size,
            "grid_cells": grid.cells,
            "grid_rounding": grid.rounding,
            "history": result.history,
            "reached": result.reached,
            # the generation each track's evolution stopped at (the goal-conditioned tree: none)
            "stopped_at": getattr(result, "stopped_at", None),
        },
        out_dir / "warmup.pt",
    )
    trees.save(out_dir / "trees.pt")


def load_warmup(out_dir: Path):
    """The warm-up's products, as :func:`save_warmup` wrote them (a resume skips the evolution):
    ``grid, trees, starts, targets``."""
    from torchrl_herdt.trees.goal_grid import GoalGrid
    from torchrl_herdt.trees.tree import DecisionTree

    try:
        trees = DecisionTree.load(out_dir / "trees.pt")
    except (OSError, ValueError) as err:
        raise CheckpointError(
            f"the run's evolved trees cannot be read ({err}); restore trees.pt or start a new run."
        ) from err
    saved = load_checkpoint(out_dir / "warmup.pt")  # a clear CheckpointError if it is missing or corrupt
    grid = GoalGrid(saved["grid_low"], saved["grid_cell_size"], saved["grid_cells"], rounding=saved["grid_rounding"])
    return grid, trees, saved["starts"], saved["targets"]


# --------------------------------------------------------------------------- figures
def write_figures(cfg: Config, out_dir: Path, history: list[dict]) -> None:
    """The run's figures: curves; with HERDT the curriculum, the tree of track 0, the warm-up;
    with HGG its goals."""
    plots.plot_training_curves(history, out_dir / "curves.png", title=f"{cfg.task} {cfg.algo} seed {cfg.seed}")
    obstacles = get_task(cfg.task).obstacles_of(cfg.goal_distribution)
    hgg_goals = read_hgg_goals(out_dir) if cfg.algo == "hgg" else None
    if hgg_goals is not None:
        title = f"{cfg.task} HGG goals, seed {cfg.seed}"
        plots.plot_hgg_goals(hgg_goals, out_dir / "curriculum.png", title=title, obstacles=obstacles)
    if cfg.algo != "herdt":
        return
    curriculum = read_curriculum(out_dir)
    if curriculum is not None:
        plots.plot_curriculum(
            curriculum,
            out_dir / "curriculum.png",
            title=f"{cfg.task} curriculum goals, seed {cfg.seed}",
            obstacles=obstacles,
        )
    grid, trees = load_warmup(out_dir)[:2]
    cells = f"thresholds count {grid.describe_cells()}"
    if cfg.herdt.tree == "goal_conditioned":  # one tree for every track, over relative cells
        cells = f"the goal-conditioned tree of every track; it reads cell - target cell + {grid.cells - 1}, {cells}"
    (out_dir / "tree.txt").write_text(f"# the evolved tree of track 0; {cells}\n{trees.to_text(track=0)}\n")
    trees.plot(out_dir / "tree.png", track=0, title=textwrap.fill(f"track 0; {cells}", 48))
    plots.plot_warmup_convergence(out_dir / "warmup.pt", out_dir / "warmup_convergence.png")
