"""Test rollouts: the success rate, played here or in the evaluator's process."""

from __future__ import annotations

import functools

import pytest
import torch
from tensordict.nn import TensorDictModule

from torchrl_herdt import PointGoalEnv, ProcessEvaluator, success_rate


class _Seek(torch.nn.Module):
    """Steers towards the goal with a learnable gain: gain 20 reaches every goal, 0 none."""

    def __init__(self, gain: float):
        super().__init__()
        self.gain = torch.nn.Parameter(torch.tensor(gain))

    def forward(self, achieved, goal):
        return (self.gain * (goal - achieved)).clamp(-1, 1)


def _seek_policy(gain: float) -> TensorDictModule:
    return TensorDictModule(_Seek(gain), in_keys=["achieved_goal", "desired_goal"], out_keys=["action"])


def _far_env(num_envs: int = 4) -> PointGoalEnv:
    # starts in the lower part of the box, goals in the upper part: standing still never succeeds
    return PointGoalEnv(2, start_high=-0.5, goal_low=0.5, batch_size=(num_envs,))


def test_success_rate_plays_exactly_the_requested_episodes_on_a_batched_env():
    env = _far_env()
    env.set_seed(0)
    calls = []
    rollout = env.rollout
    env.rollout = lambda *a, **k: calls.append(1) or rollout(*a, **k)
    assert success_rate(env, _seek_policy(20.0), 6, 50) == 1.0
    assert len(calls) == 2  # 6 episodes on 4 copies: two batched rollouts, 6 of 8 episodes counted
    assert success_rate(env, _seek_policy(0.0), 6, 50) == 0.0


@pytest.mark.slow
def test_process_evaluator_plays_the_weights_of_the_submit_and_gives_the_inline_rate():
    policy = _seek_policy(20.0)
    evaluator = ProcessEvaluator(_far_env, policy, num_rollouts=6, episode_length=50)
    try:
        evaluator.submit(3, seed=7)
        with torch.no_grad():
            policy.module.gain.fill_(0.0)  # training goes on: the submitted test keeps its snapshot
        evaluator.submit(4, seed=7)
        assert sorted(evaluator.pending) == [3, 4] and "pending=[3, 4]" in repr(evaluator)
        assert evaluator.results(wait=True) == {3: 1.0, 4: 0.0}
        assert evaluator.pending == {} and evaluator.results() == {}
        # a half-way gain succeeds on some episodes only: the process's rate is the inline one
        with torch.no_grad():
            policy.module.gain.fill_(0.7)
        env = _far_env()
        env.set_seed(11)
        inline = success_rate(env, policy, 6, 50)
        evaluator.submit(5, seed=11)
        assert evaluator.results(wait=True) == {5: inline}
        # saved weights (a checkpoint's pending test) are played as given, and the process
        # loading them leaves the learner's live parameters alone (it holds a copy of its own,
        # not the live tensors in shared memory: a test would otherwise play weights training
        # keeps changing, and write its snapshot back into the learner)
        evaluator.submit(6, seed=11, weights={"module.gain": torch.tensor(20.0)})
        assert evaluator.results(wait=True) == {6: 1.0}
        assert policy.module.gain.item() == pytest.approx(0.7)
        with torch.no_grad():
            policy.module.gain.fill_(0.0)  # after the submit, before the process plays it
        evaluator.submit(7, seed=11, weights={"module.gain": torch.tensor(0.7)})
        with torch.no_grad():
            policy.module.gain.fill_(20.0)
        assert evaluator.results(wait=True) == {7: inline}
        assert policy.module.gain.item() == 20.0
        with pytest.raises(ValueError, match="already pending"):
            evaluator.submit(8, seed=0)
            evaluator.submit(8, seed=0)
    finally:
        evaluator.close()
    assert "alive=False" in repr(evaluator)


def _broken_env():
    raise RuntimeError("no simulator here")


@pytest.mark.slow
def test_process_evaluator_reports_a_failure_in_its_process():
    evaluator = ProcessEvaluator(_broken_env, _seek_policy(1.0), num_rollouts=2, episode_length=50)
    evaluator.submit(1, seed=0)
    with pytest.raises(RuntimeError, match="no simulator here"):
        evaluator.results(wait=True)
    evaluator.close()


def test_process_evaluator_rejects_an_empty_test():
    with pytest.raises(ValueError, match="num_rollouts"):
        ProcessEvaluator(functools.partial(_far_env, 2), _seek_policy(1.0), num_rollouts=0, episode_length=50)
