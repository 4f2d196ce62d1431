"""GymGoalEnv: the lean gymnasium goal-env wrapper gives exactly what GymEnv + DoubleToFloat give."""

import numpy as np
import pytest
import torch

gym = pytest.importorskip("gymnasium")
pytest.importorskip("gymnasium_robotics")

from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv  # noqa: E402
from torchrl.envs.libs.gym import default_info_dict_reader  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_herdt.envs.gym_goal_env import GOAL_KEYS, GymGoalEnv  # noqa: E402
from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs  # noqa: E402

pytestmark = pytest.mark.fetch


def _gymenv_reference(env_id):
    base = GymEnv(env_id)
    base.set_info_dict_reader(default_info_dict_reader(["is_success"]))
    return TransformedEnv(base, DoubleToFloat(in_keys=list(GOAL_KEYS)))


def _rollout(env, actions, seed):
    env.set_seed(seed)
    it = iter(actions)
    return env.rollout(len(actions), lambda td: td.set("action", next(it)), break_when_any_done=False)


@pytest.mark.parametrize("env_id", ["FetchPush-v4", "interval:FetchPickAndPlace-v4", "interval:FetchSlide-v4"])
def test_same_episodes_as_gymenv(env_id):
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    register_interval_envs()
    if env_id.startswith("interval:"):
        env_id = interval_env_id(env_id.split(":", 1)[1])
    lean = GymGoalEnv(gym.make(env_id))
    check_env_specs(lean)
    actions = torch.rand(110, 4, generator=torch.Generator().manual_seed(0)) * 2 - 1  # spans resets
    a, b = _rollout(_gymenv_reference(env_id), actions, 5), _rollout(lean, actions, 5)
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert a[key].dtype == b[key].dtype, key
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=str(key))
    assert b["next", "truncated"].nonzero()[:, 0].tolist() == [49, 99]


def test_success_is_read_from_info():
    import gymnasium_robotics

    gym.register_envs(gymnasium_robotics)
    lean, ref = GymGoalEnv(gym.make("FetchReach-v4")), _gymenv_reference("FetchReach-v4")

    def seek(td):  # drive the gripper to the goal: success within a few steps
        delta = (td["desired_goal"] - td["achieved_goal"]) * 20
        return td.set("action", torch.cat([delta.clamp(-1, 1), torch.zeros(1)]))

    rollouts = []
    for env in (ref, lean):
        env.set_seed(2)
        rollouts.append(env.rollout(50, seek, break_when_any_done=False))
    assert rollouts[1]["next", "is_success"][-1] == 1.0
    torch.testing.assert_close(rollouts[0]["next", "is_success"], rollouts[1]["next", "is_success"], rtol=0, atol=0)


def test_rejects_a_non_goal_env():
    with pytest.raises(TypeError, match="goal env"):
        GymGoalEnv(gym.make("CartPole-v1"))


class _SuccessGoalEnv(gym.Env):
    """A point in the plane that names its success ``info["success"]`` and pays +1 / 0, like
    gymnasium-robotics' mazes (not ``is_success`` and -1 / 0, like Fetch)."""

    def __init__(self):
        box = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict(observation=box, achieved_goal=box, desired_goal=box)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)

    def _obs(self):
        return {"observation": self.pos.copy(), "achieved_goal": self.pos.copy(), "desired_goal": self.goal.copy()}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.goal = np.zeros(2), np.array([0.5, 0.0])
        return self._obs(), {"success": False}

    def step(self, action):
        self.pos = np.clip(self.pos + 0.1 * np.asarray(action, dtype=np.float64), -1, 1)
        success = bool(np.linalg.norm(self.pos - self.goal) <= 0.05)
        return self._obs(), float(success), False, False, {"success": success}


def _walk_to_goal(env):
    env.set_seed(0)
    return env.rollout(8, lambda td: td.set("action", torch.tensor([1.0, 0.0])), break_when_any_done=False)


def test_success_is_read_from_a_configurable_info_entry():
    env = GymGoalEnv(_SuccessGoalEnv(), success_key="success")
    check_env_specs(env)
    success = _walk_to_goal(env)["next", "is_success"]
    assert success.tolist() == [0, 0, 0, 0, 1, 0, 0, 0]  # at x = 0.5 after 5 steps, then past it
    assert "success_key='success'" in repr(env)


def test_a_missing_success_entry_is_an_error_or_computed_from_the_goals():
    with pytest.raises(KeyError, match=r"no 'is_success' entry \(its keys: \['success'\]\).*success_key="):
        _walk_to_goal(GymGoalEnv(_SuccessGoalEnv()))
    # with a threshold the goals decide where the info says nothing
    computed = GymGoalEnv(_SuccessGoalEnv(), success_key="reached", success_threshold=0.05)
    assert _walk_to_goal(computed)["next", "is_success"].tolist() == [0, 0, 0, 0, 1, 0, 0, 0]
    with pytest.raises(ValueError, match="success_threshold"):
        GymGoalEnv(_SuccessGoalEnv(), success_threshold=0.0)


def _vector(env_id, n, **kw):
    return gym.vector.SyncVectorEnv(
        [lambda: gym.make(env_id)] * n, autoreset_mode=kw.get("mode", gym.vector.AutoresetMode.DISABLED)
    )


def _gymwrapper_reference(env_id, n):
    # make_fetch_env's batched env before GymGoalEnv took vector envs
    from torchrl.data import Unbounded
    from torchrl.envs import GymWrapper

    base = GymWrapper(_vector(env_id, n), device="cpu")
    spec = {"is_success": Unbounded(shape=(n,), dtype=torch.float32)}
    base.set_info_dict_reader(default_info_dict_reader(["is_success"], spec=spec))
    return TransformedEnv(base, DoubleToFloat(in_keys=list(GOAL_KEYS)))


def _assert_same(a, b):
    assert set(a.keys(True, True)) == set(b.keys(True, True))
    for key in a.keys(True, True):
        assert a[key].dtype == b[key].dtype, key
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=str(key))


def test_vector_env_gives_the_gymwrapper_collection():
    # the recipe's collector, random warm-up frames then HER's exploration, over both batched
    # envs: the same rounds to the last bit, and the same torch random stream after them
    from torchrl.collectors import Collector

    from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
    from torchrl_herdt.modules.exploration import HERExploration

    register_interval_envs()
    env_id, n = interval_env_id("FetchPush-v4"), 3
    rounds = []
    for env in (_gymwrapper_reference(env_id, n), GymGoalEnv(_vector(env_id, n))):
        torch.manual_seed(0)
        actor, _, _ = make_ddpg_actor_critic(25, 3, 4, hidden_sizes=(32,))
        env.set_seed(3)
        collector = Collector(
            env,
            HERExploration(actor),
            frames_per_batch=50 * n,
            total_frames=-1,
            init_random_frames=50 * n,
            auto_register_policy_transforms=False,
            env_device="cpu",
            policy_device="cpu",
            storing_device="cpu",
        )
        it = iter(collector)
        rounds.append(([next(it).clone() for _ in range(3)], torch.rand(4)))
    (old, old_rng), (new, new_rng) = rounds
    for a, b in zip(old, new):
        _assert_same(a, b)
    assert torch.equal(old_rng, new_rng)
    assert new[-1]["next", "truncated"][:, -1].all()


def test_vector_env_partial_reset_and_specs():
    register_interval_envs()
    env_id, n = interval_env_id("FetchPush-v4"), 4
    ref, lean = _gymwrapper_reference(env_id, n), GymGoalEnv(_vector(env_id, n))
    check_env_specs(lean)
    for k in ("full_observation_spec", "full_action_spec", "full_reward_spec", "full_done_spec"):
        assert getattr(ref, k) == getattr(lean, k), k
    ref.set_seed(1), lean.set_seed(1)
    a, b = ref.reset(), lean.reset()
    for _ in range(3):
        a = ref.rand_step(a)
        b = lean.step(b.set("action", a["action"]))
        _assert_same(a, b)
        a, b = a["next"].clone(), b["next"].clone()
    mask = torch.tensor([[True], [False], [True], [False]])
    a, b = ref.reset(a.set("_reset", mask)), lean.reset(b.set("_reset", mask))
    _assert_same(a, b)  # copies 0 and 2 start anew, 1 and 3 keep their state


def test_vector_env_must_not_reset_itself():
    register_interval_envs()  # registers gymnasium-robotics' envs too
    with pytest.raises(ValueError, match="autoreset_mode"):
        GymGoalEnv(_vector("FetchReach-v4", 2, mode=gym.vector.AutoresetMode.NEXT_STEP))
