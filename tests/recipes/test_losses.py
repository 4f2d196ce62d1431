"""The recipe under each loss (``loss=ddpg|td3|sac``): tiny end-to-end runs, resumes, and the
setting's reading of runs that predate it."""

from __future__ import annotations

import math
import shutil

import pytest
import torch

from recipes import run_folder
from recipes.config import Config, _choices_of, config_dict, config_differences, saved_config
from tests.recipes.tiny_config import read_rows, run_tiny
from torchrl_herdt.checkpoint import load_checkpoint, save_checkpoint

POINT = ("task=Point2D", "goal_distribution=interval")


def test_loss_choices_are_the_recipes():
    from recipes.utils import LOSSES

    choices = _choices_of(Config, "loss")
    assert set(choices) == set(LOSSES) and Config().loss == "ddpg"


def test_a_config_that_predates_loss_reads_as_ddpg():
    stored = config_dict(Config())
    stored.pop("loss")
    assert saved_config(stored).loss == "ddpg"
    assert config_differences(stored, Config()) == []
    assert any(d.startswith("loss:") for d in config_differences(stored, Config(loss="td3")))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["her", "herdt"])
@pytest.mark.parametrize("loss", ["td3", "sac"])
def test_point_run_under_each_loss(tmp_path, loss, algo):
    from torchrl_herdt.objectives import HERSACLoss, HERTD3Loss

    result, out = run_tiny(tmp_path, *POINT, f"algo={algo}", f"loss={loss}")
    assert isinstance(result["loss"], {"td3": HERTD3Loss, "sac": HERSACLoss}[loss])
    rows = read_rows(out)
    assert [int(r["cycle"]) for r in rows] == [1, 2] and [int(r["env_steps"]) for r in rows] == [200, 300]
    assert all(0.0 <= float(r["success_rate"]) <= 1.0 for r in rows)
    assert all(math.isfinite(float(r[k])) for r in rows for k in ("loss_actor", "loss_value"))
    assert len(result["optimizers"]) == (3 if loss == "sac" else 2)  # SAC's temperature has its own
    if algo == "herdt":
        # the feedback read the loss's Q heads: a Q per issued goal, inside the clipped range
        q = torch.tensor([float(r["curriculum_q"]) for r in rows])
        assert torch.isfinite(q).all() and (q <= 0.0).all() and (q >= -1.0 / (1.0 - 0.98)).all()


def _state_equal(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["td3", "sac"])
def test_resume_under_each_loss(tmp_path, loss):
    common = (*POINT, "algo=herdt", f"loss={loss}")
    first, out = run_tiny(tmp_path, *common, "cycles=2")
    again, _ = run_tiny(tmp_path, *common, "cycles=2", "resume=true")  # rebuilt from the checkpoint alone
    assert _state_equal(first["actor"].state_dict(), again["actor"].state_dict())
    assert _state_equal(first["loss"].state_dict(), again["loss"].state_dict())  # Q heads, targets, alpha
    assert len(first["optimizers"]) == len(again["optimizers"])
    for opt_a, opt_b in zip(first["optimizers"], again["optimizers"]):
        sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
        assert sa.keys() == sb.keys() and all(_state_equal(sa[k], sb[k]) for k in sa)
    # the restored loss still reads the live normaliser: its copies follow a statistics update
    loss_module = again["loss"]
    live = next(b for n, b in again["actor"].named_buffers() if n.endswith("normalizer.observation.loc"))
    tied = loss_module.target_qvalue_network_params.get(("module", "normalizer", "observation", "loc"))
    assert tied.data_ptr() == live.data_ptr()
    # and the run goes on from there
    _, _ = run_tiny(tmp_path, *common, "cycles=3", "resume=true")
    assert [int(r["cycle"]) for r in read_rows(out)] == [1, 2, 3]
    from torchrl_herdt.checkpoint import CheckpointError

    with pytest.raises(CheckpointError, match=f"loss: checkpoint has '{loss}'"):  # another loss is refused, by name
        run_tiny(tmp_path, *common[:-1], "loss=ddpg", "cycles=4", "resume=true")


@pytest.mark.parametrize("loss", ["ddpg", "td3", "sac"])
def test_a_checkpoint_saves_the_critic_only_where_the_loss_trains_it(loss):
    from recipes.utils import make_base_env, make_loss, make_networks, make_optimizers

    cfg = Config(task="Point2D", goal_distribution="interval", loss=loss, hidden_size=8)
    env = make_base_env(cfg.task, cfg.goal_distribution)
    actor, critic, _ = make_networks(cfg, env)
    env.close()
    loss_module, _ = make_loss(cfg, actor, critic)
    optimizers = make_optimizers(cfg, loss_module)
    components = run_folder.checkpoint_components(
        cfg, actor=actor, critic=critic, loss_module=loss_module, optimizers=optimizers
    )
    # the critic module is what the critic's optimiser steps for DDPG only; TD3 and SAC step the loss's copies
    stepped = {p.data_ptr() for group in optimizers["critic_opt"].param_groups for p in group["params"]}
    critic_is_trained = all(p.data_ptr() in stepped for p in critic.parameters())
    assert critic_is_trained == (loss == "ddpg")
    assert ("critic" in components) == critic_is_trained
    assert components["actor"] is actor and components["loss"] is loss_module
    assert all(components[key] is opt for key, opt in optimizers.items())
    assert set(components) == {"actor", "loss", *optimizers} | ({"critic"} if critic_is_trained else set())


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["td3", "sac"])
def test_a_twin_critic_checkpoint_that_saved_the_untrained_heads_resumes_as_one_that_did_not(tmp_path, loss):
    common = (*POINT, "algo=herdt", f"loss={loss}")
    first, new = run_tiny(tmp_path, *common, name="new")
    ckpt = load_checkpoint(new / run_folder.CHECKPOINT_FILE)
    assert "critic" not in ckpt  # the Q heads make_networks built are never trained: not saved
    assert {"actor", "loss", "critic_opt"} <= set(ckpt)
    # the same checkpoint as the recipe wrote it before: the heads' initial weights under "critic"
    old = tmp_path / "old"
    shutil.copytree(new, old)
    save_checkpoint(old / run_folder.CHECKPOINT_FILE, {**ckpt, "critic": first["critic"].state_dict()})
    resumed = {name: run_tiny(tmp_path, *common, "cycles=3", "resume=true", name=name)[0] for name in ("new", "old")}
    # one more cycle from either gives the same run: the old entry is not read
    assert _state_equal(resumed["new"]["actor"].state_dict(), resumed["old"]["actor"].state_dict())
    assert _state_equal(resumed["new"]["loss"].state_dict(), resumed["old"]["loss"].state_dict())
    drop = ("train_time_s", "cycle_time_s", "wall_s")
    rows = {
        name: [{k: v for k, v in r.items() if k not in drop} for r in read_rows(tmp_path / name)] for name in resumed
    }
    assert len(rows["old"]) == 3 and rows["old"] == rows["new"]
    # and the resumed run's checkpoint is in the new form
    assert "critic" not in load_checkpoint(old / run_folder.CHECKPOINT_FILE)
