"""The recipe's collector without trajectory ids: the same rounds, the same replay samples,
and a buffer written with the ids (an earlier checkpoint's) goes on taking rounds without them."""

from __future__ import annotations

import pytest
import torch
from torchrl.collectors import Collector

from recipes.collectors import EpisodeCollector
from recipes.config import parse_config
from recipes.utils import make_replay_buffer
from tests.call_count import function_calls
from torchrl_herdt import PointGoalEnv
from torchrl_herdt.envs.tasks import get_task
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration

TRAJ_IDS = ("collector", "traj_ids")
EPISODE = 50
NUM_ENVS = 3


def _collector(collector_class, num_envs: int = NUM_ENVS):
    """A collector of whole Point2D episodes, exploration noise and random actions on."""
    torch.manual_seed(0)
    actor, _, _ = make_ddpg_actor_critic(4, 2, 2, hidden_sizes=(16,))
    env = PointGoalEnv(2, batch_size=(num_envs,))
    env.set_seed(3)
    return collector_class(
        env,
        HERExploration(actor, random_action_prob=0.3, noise_std=0.2),
        frames_per_batch=num_envs * EPISODE,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )


def _rounds(collector_class, rounds: int = 3) -> list:
    collector = _collector(collector_class)
    try:
        collected = iter(collector)
        return [next(collected).reshape(-1) for _ in range(rounds)]
    finally:
        collector.shutdown()


def _buffer():
    cfg = parse_config(["task=Point2D", "batch_size=64", "buffer_size=5000", "replay_priority=energy"])
    return make_replay_buffer(cfg, get_task(cfg.task), torch.device("cpu"))


def _samples(rb, n: int = 3) -> list:
    torch.manual_seed(7)
    return [rb.sample().exclude("collector") for _ in range(n)]


def _assert_same(got, want) -> None:
    assert set(got.keys(True, True)) == set(want.keys(True, True))
    for key in want.keys(True, True):
        torch.testing.assert_close(got[key], want[key], rtol=0, atol=0, msg=lambda m: f"{key}: {m}")


@pytest.fixture(scope="module")
def rounds():
    return {"ids": _rounds(Collector), "no ids": _rounds(EpisodeCollector)}


def test_the_rounds_are_torchrls_less_the_trajectory_ids(rounds):
    for with_ids, without in zip(rounds["ids"], rounds["no ids"]):
        assert TRAJ_IDS in with_ids.keys(True, True)
        assert "collector" not in without.keys()
        _assert_same(without, with_ids.exclude("collector"))


def test_the_her_buffer_samples_the_same_without_the_ids(rounds):
    # episodes found from the done flags are the ones the ids named: the same relabelled samples
    buffers = {name: _buffer() for name in rounds}
    for name, rb in buffers.items():
        for batch in rounds[name]:
            rb.extend(batch)
    for got, want in zip(_samples(buffers["no ids"]), _samples(buffers["ids"])):
        _assert_same(got, want)


def test_a_buffer_written_with_the_ids_takes_rounds_without_them(rounds):
    # a checkpoint from before the recipe dropped the ids resumes onto a buffer that holds them
    resumed, throughout = _buffer(), _buffer()
    resumed.extend(rounds["ids"][0])
    for batch in rounds["no ids"][1:]:
        resumed.extend(batch)
    for batch in rounds["ids"]:
        throughout.extend(batch)
    for got, want in zip(_samples(resumed), _samples(throughout)):
        _assert_same(got, want)


def test_a_round_without_the_ids_makes_fewer_calls_per_step():
    # the per-step bookkeeping the ids cost (1,500 calls per step with them, 1,250 without, on
    # TorchRL 0.14): counted, not timed, so a machine's load cannot hide its return
    calls = {}
    for collector_class in (Collector, EpisodeCollector):
        collector = _collector(collector_class, num_envs=1)
        try:
            collected = iter(collector)
            next(collected)  # the first round allocates the collector's buffers
            calls[collector_class] = function_calls(lambda: next(collected))
        finally:
            collector.shutdown()
    assert calls[EpisodeCollector] <= 0.9 * calls[Collector]
