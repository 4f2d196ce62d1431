"""One collection step costs the simulator's step and the actor's forward, plus a bounded TorchRL share.

Not a timing test: it counts the Python and C function calls one env step executes, which do not
depend on the machine or its load. The collection is the recipe's single-process one (TorchRL's
``Collector`` over :class:`~torchrl_herdt.envs.GymGoalEnv`, one env or a gymnasium
``SyncVectorEnv`` of N copies, HER's exploration around the DDPG actor, one batch of whole
50-step episodes); the floor is the same gymnasium env stepped by the same actor network on the
same observations (``torch.from_numpy``, the ``nn.Module`` forward, the action back to numpy).
The env is a pure-numpy goal env, so the counts are TorchRL's and the wrapper's, not MuJoCo's.

What a slower step path looks like here: a per-key or per-copy Python loop in the conversion
(the TorchRL share then grows with N), a TensorDict round trip or transform layer added per step
(GymWrapper + its info reader + ``DoubleToFloat``, what batched Fetch envs went through before:
``test_batched_share_is_below_the_old_wrapper``), or a spec check run on every step.
"""

from __future__ import annotations


import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")

from torchrl.collectors import Collector  # noqa: E402

from tests.call_count import function_calls  # noqa: E402
from torchrl_herdt.envs.gym_goal_env import GOAL_KEYS, GymGoalEnv  # noqa: E402
from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic  # noqa: E402
from torchrl_herdt.modules.exploration import HERExploration  # noqa: E402

EPISODE, OBS, GOAL, ACT = 50, 10, 3, 4
#: Function calls per env step that the collection adds to the floor, measured with TorchRL 0.14.1
#: and tensordict 0.14.3 (N = 1: 757; N = 8: 106 per copy's step; the floor's own: 87 and 60), with a margin of 1.4x: a step
#: path twice as heavy fails.
BUDGET = {1: 1060, 8: 150}


class _PointGoalGymEnv(gym.Env):
    """A pure-numpy gymnasium goal env: the achieved goal moves by the action's first coordinates."""

    def __init__(self) -> None:
        box = gym.spaces.Box
        self.observation_space = gym.spaces.Dict(
            observation=box(-np.inf, np.inf, (OBS,), np.float64),
            achieved_goal=box(-np.inf, np.inf, (GOAL,), np.float64),
            desired_goal=box(-np.inf, np.inf, (GOAL,), np.float64),
        )
        self.action_space = box(-1.0, 1.0, (ACT,), np.float32)

    def _obs(self) -> dict:
        return {
            "observation": np.tile(self._pos, 4)[:OBS],
            "achieved_goal": self._pos.copy(),
            "desired_goal": self._goal,
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._pos = self.np_random.uniform(-1, 1, GOAL)
        self._goal = self.np_random.uniform(-1, 1, GOAL)
        return self._obs(), {}

    def step(self, action):
        self._pos = self._pos + 0.05 * np.asarray(action[:GOAL], dtype=np.float64)
        success = float(np.linalg.norm(self._pos - self._goal) <= 0.05)
        return self._obs(), success - 1.0, False, False, {"is_success": success}


def _gym_env(num_envs: int):
    def one():
        return gym.wrappers.TimeLimit(_PointGoalGymEnv(), max_episode_steps=EPISODE)

    if num_envs == 1:
        return one()
    return gym.vector.SyncVectorEnv([one] * num_envs, autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def _actor():
    torch.manual_seed(0)
    actor, _, _ = make_ddpg_actor_critic(OBS, GOAL, ACT, hidden_sizes=(32,))
    return actor


def _floor_calls_per_step(num_envs: int) -> float:
    env, net = _gym_env(num_envs), _actor().module
    obs, _ = env.reset(seed=0)

    @torch.no_grad()
    def episode():
        o = obs
        for _ in range(EPISODE):
            observation = torch.from_numpy(np.asarray(o["observation"], dtype=np.float32))
            goal = torch.from_numpy(np.asarray(o["desired_goal"], dtype=np.float32))
            o, *_ = env.step(net(observation, goal).numpy())
        env.reset()

    episode()  # warm-up: first-call caches
    return function_calls(episode) / (EPISODE * num_envs)


def _collector(env, num_envs: int):
    env.set_seed(0)
    collector = Collector(
        env,
        HERExploration(_actor()),
        frames_per_batch=EPISODE * num_envs,
        total_frames=-1,
        auto_register_policy_transforms=False,
        # the recipe's single collector names its devices (recipes/collectors.py)
        env_device="cpu",
        policy_device="cpu",
        storing_device="cpu",
    )
    return iter(collector)


def _collection_calls_per_step(env, num_envs: int) -> float:
    rounds = _collector(env, num_envs)
    next(rounds)  # warm-up: the collector's first round builds its buffers
    return function_calls(lambda: next(rounds)) / (EPISODE * num_envs)


@pytest.mark.parametrize("num_envs", [1, 8])
def test_collection_adds_a_bounded_share_to_the_floor(num_envs):
    floor = _floor_calls_per_step(num_envs)
    share = _collection_calls_per_step(GymGoalEnv(_gym_env(num_envs)), num_envs) - floor
    assert 0 < share <= BUDGET[num_envs], (
        f"N={num_envs}: the collection makes {share:.0f} function calls per env step above the floor's "
        f"{floor:.0f} (budget {BUDGET[num_envs]})"
    )


def test_share_per_copy_falls_with_the_batch():
    # one TorchRL step serves every copy: no per-copy Python work in the step path, so the
    # share per copy's step at N = 8 is a fraction of N = 1's (1/7 measured; 1/8 is the ideal)
    shares = {n: _collection_calls_per_step(GymGoalEnv(_gym_env(n)), n) - _floor_calls_per_step(n) for n in (1, 8)}
    assert shares[8] <= shares[1] / 4, shares


def test_batched_share_is_below_the_old_wrapper():
    # GymWrapper + info reader + DoubleToFloat around the same vector env: the batched path of
    # make_fetch_env before GymGoalEnv took vector envs (the same episodes: tests/envs/test_fetch.py)
    from torchrl.data import Unbounded
    from torchrl.envs import DoubleToFloat, GymWrapper, TransformedEnv
    from torchrl.envs.libs.gym import default_info_dict_reader

    n = 8
    base = GymWrapper(_gym_env(n), device="cpu")
    spec = {"is_success": Unbounded(shape=(n,), dtype=torch.float32)}
    base.set_info_dict_reader(default_info_dict_reader(["is_success"], spec=spec))
    old = TransformedEnv(base, DoubleToFloat(in_keys=list(GOAL_KEYS)))
    floor = _floor_calls_per_step(n)
    old_share = _collection_calls_per_step(old, n) - floor
    new_share = _collection_calls_per_step(GymGoalEnv(_gym_env(n)), n) - floor
    # measured: 106 vs 267 calls per copy's step
    assert new_share <= 0.7 * old_share, (new_share, old_share)
