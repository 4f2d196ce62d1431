"""GymGoalEnv: the lean gymnasium goal-env wrapper gives exactly what GymEnv + DoubleToFloat give."""
import pytest
import torch

gym = pytest.importorskip("gymnasium")
pytest.importorskip("gymnasium_robotics")

from torchrl.envs import DoubleToFloat, GymEnv, TransformedEnv  # noqa: E402
from torchrl.envs.libs.gym import default_info_dict_reader  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

from torchrl_herdt.envs.gym_goal_env import GOAL_KEYS, GymGoalEnv  # noqa: E402
from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs  # noqa: E402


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
