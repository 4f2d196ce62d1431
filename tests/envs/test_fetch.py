import subprocess
import sys

import numpy as np
import pytest
import torch

from torchrl_herdt.envs.fetch import (
    FETCH_TASKS,
    GOAL_DISTRIBUTIONS,
    FetchTaskInfo,
    fetch_task_info,
    make_fetch_env,
)

TASKS = sorted(FETCH_TASKS)
#: (task, goal distribution) pairs make_fetch_env offers: "obstacle" only where there is one
OFFERED = [
    (task, dist)
    for task in TASKS
    for dist in GOAL_DISTRIBUTIONS
    if dist != "obstacle" or task in ("FetchPush", "FetchPickAndPlace")
]
pytestmark = pytest.mark.fetch


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_import_does_not_need_mujoco():
    # Simulate an install without MuJoCo: the module (and its metadata) must still import,
    # without importing gymnasium-robotics, and the factory must fail with a clear message.
    code = (
        "import sys\n"
        "sys.modules['mujoco'] = None\n"
        "import torchrl_herdt.envs.fetch as fetch\n"
        "import torchrl_herdt.envs.interval_goals\n"
        "import torchrl_herdt.envs.obstacle\n"
        "import torchrl_herdt.envs.tasks as tasks\n"
        "assert 'gymnasium_robotics' not in sys.modules\n"
        "assert tasks.get_task('FetchPush').obstacles_of('obstacle')[0].centre == (1.25, 0.7, 0.44)\n"
        "assert fetch.FETCH_TASKS['FetchPush'].grid_dims == 2\n"
        "try:\n"
        "    fetch.make_fetch_env('FetchPush')\n"
        "except ImportError as err:\n"
        "    assert 'gymnasium-robotics' in str(err), err\n"
        "else:\n"
        "    raise AssertionError('no ImportError')\n"
        "try:\n"
        "    fetch.make_fetch_env('FetchPush', goal_distribution='obstacle')\n"
        "except ImportError as err:\n"
        "    assert 'gymnasium-robotics' in str(err), err\n"
        "else:\n"
        "    raise AssertionError('no ImportError')\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_task_metadata():
    assert set(FETCH_TASKS) == {"FetchReach", "FetchPush", "FetchSlide", "FetchPickAndPlace"}
    for name, info in FETCH_TASKS.items():
        assert isinstance(info, FetchTaskInfo)
        assert info.env_id == f"{name}-v4"
        assert info.goal_dim == 3 and info.threshold == 0.05
        assert fetch_task_info(info.env_id) is info
    assert {t: FETCH_TASKS[t].grid_dims for t in TASKS} == {
        "FetchReach": 3,
        "FetchPush": 2,
        "FetchSlide": 2,
        "FetchPickAndPlace": 3,
    }
    assert FETCH_TASKS["FetchSlide"].curriculum_step == 0.015
    assert FETCH_TASKS["FetchPush"].curriculum_step == 0.01


def test_bad_names():
    with pytest.raises(ValueError, match="FetchPickAndPlace"):
        make_fetch_env("FetchPull")
    with pytest.raises(ValueError, match="interval"):
        make_fetch_env("FetchPush", goal_distribution="hgg")


@pytest.fixture(scope="module")
def envs():
    # One env per (task, distribution), shared by the tests of this module (creation costs).
    return {(task, dist): make_fetch_env(task, goal_distribution=dist, seed=0) for task, dist in OFFERED}


@pytest.mark.parametrize("task, dist", OFFERED)
def test_specs_keys_and_truncation(envs, task, dist):
    from torchrl.envs.utils import check_env_specs

    env = envs[task, dist]
    check_env_specs(env, seed=0)
    td = env.rollout(55, break_when_any_done=False)
    obs_dim = 10 if task == "FetchReach" else 25
    assert td["observation"].shape == (55, obs_dim)
    for key in ("observation", "achieved_goal", "desired_goal", "is_success"):
        assert td[key].dtype == torch.float32, key
        assert td["next", key].dtype == torch.float32, key
    assert td["achieved_goal"].shape == td["desired_goal"].shape == (55, 3)
    assert td["is_success"].shape == (55,)
    assert td["next", "reward"].shape == (55, 1)
    # 50-step episodes: truncated at the 50th step, never terminated
    truncated = td["next", "truncated"].squeeze(-1)
    assert truncated.nonzero().squeeze(-1).tolist() == [49]
    assert not td["next", "terminated"].any()
    # the reward is the sparse goal reward of the env's own goal
    dist_to_goal = torch.linalg.vector_norm(td["next", "achieved_goal"] - td["next", "desired_goal"], dim=-1)
    expected = -(dist_to_goal > 0.05).float()
    mismatch = (td["next", "reward"].squeeze(-1) != expected) & ((dist_to_goal - 0.05).abs() > 1e-5)
    assert not mismatch.any()


@pytest.mark.parametrize("dist", GOAL_DISTRIBUTIONS)
def test_seeding_reproducible(dist):
    def first_goals(seed):
        env = make_fetch_env("FetchPush", goal_distribution=dist, seed=seed)
        tds = [env.reset() for _ in range(3)]
        return torch.stack([torch.cat([t["desired_goal"], t["achieved_goal"]]) for t in tds])

    a, b, c = first_goals(3), first_goals(3), first_goals(4)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)


def test_device_argument():
    env = make_fetch_env("FetchReach", device="cpu")
    assert env.device == torch.device("cpu")
    assert env.reset()["desired_goal"].device == torch.device("cpu")


def _interval_samples(task, n=150):
    import gymnasium as gym

    from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs

    register_interval_envs()
    env = gym.make(interval_env_id(task))
    objects, goals = [], []
    obs, _ = env.reset(seed=0)
    for _ in range(n):
        obs, _ = env.reset()
        objects.append(obs["achieved_goal"])
        goals.append(obs["desired_goal"])
    fetch = env.unwrapped
    offset = np.broadcast_to(np.asarray(fetch.target_offset, dtype=np.float64), (3,))
    return fetch, np.array(objects), np.array(goals), offset


def _spans(values, low, high):
    # inside [low, high] and spread over most of it (a uniform draw, not a constant)
    tol = 1e-9
    assert (values >= low - tol).all() and (values <= high + tol).all()
    assert values.max() - values.min() > 0.8 * (high - low)


ATOL = 1e-7  # site positions vs the placed qpos, float64


@pytest.mark.parametrize("task", ["FetchPush", "FetchPickAndPlace"])
def test_interval_push_and_pick_and_place(task):
    fetch, obj, goal, off = _interval_samples(task)
    g0, r, tr = fetch.initial_gripper_xpos, fetch.obj_range, fetch.target_range
    np.testing.assert_allclose(obj[:, 1], g0[1] - r, atol=ATOL)
    _spans(obj[:, 0], g0[0] - r, g0[0] + r)
    np.testing.assert_allclose(obj[:, 2], fetch.height_offset, atol=1e-4)  # on the table
    np.testing.assert_allclose(goal[:, 1], g0[1] + off[1] + tr, atol=1e-12)
    _spans(goal[:, 0], g0[0] + off[0] - tr, g0[0] + off[0] + tr)
    z = fetch.height_offset + (0.45 if task == "FetchPickAndPlace" else 0.0)
    np.testing.assert_allclose(goal[:, 2], z, atol=1e-12)


def test_interval_slide():
    fetch, obj, goal, off = _interval_samples("FetchSlide")
    g0, r, tr = fetch.initial_gripper_xpos, fetch.obj_range, fetch.target_range
    np.testing.assert_allclose(obj[:, 0], g0[0] - 0.5 * r, atol=ATOL)
    _spans(obj[:, 1], g0[1] - r, g0[1] + r)
    np.testing.assert_allclose(goal[:, 0], g0[0] + off[0] + 0.5 * tr, atol=1e-12)
    _spans(goal[:, 1], g0[1] + off[1] - 0.5 * tr, g0[1] + off[1] + 0.5 * tr)
    np.testing.assert_allclose(goal[:, 2], fetch.height_offset, atol=1e-12)


def test_interval_reach():
    fetch, grip, goal, _ = _interval_samples("FetchReach")
    g0, tr = fetch.initial_gripper_xpos, fetch.target_range
    _spans(goal[:, 0], g0[0] - tr, g0[0] + tr)
    np.testing.assert_allclose(goal[:, 1:], np.broadcast_to(g0[1:] + tr, (len(goal), 2)), atol=1e-12)
    np.testing.assert_allclose(grip, np.broadcast_to(g0, grip.shape), atol=1e-4)


def test_interval_differs_from_standard(envs):
    # The standard distribution spreads Push goals in y; the interval one fixes y.
    ys = {}
    for dist in ("standard", "interval"):
        env = envs["FetchPush", dist]
        ys[dist] = torch.stack([env.reset()["desired_goal"][1] for _ in range(20)])
    assert ys["interval"].std() < 1e-6 < ys["standard"].std()


def test_interval_through_torchrl_matches_formula(envs):
    env = envs["FetchPickAndPlace", "interval"]
    fetch = env.gym_env.unwrapped
    td = env.reset()
    g0 = torch.as_tensor(fetch.initial_gripper_xpos, dtype=torch.float32)
    torch.testing.assert_close(td["desired_goal"][1], g0[1] + fetch.target_range)
    torch.testing.assert_close(td["desired_goal"][2], torch.tensor(fetch.height_offset + 0.45, dtype=torch.float32))
    torch.testing.assert_close(td["achieved_goal"][1], g0[1] - fetch.obj_range)


def test_interval_object_is_at_rest(envs):
    # The placed object is a consistent simulator state: it does not jump or fall.
    env = envs["FetchPush", "interval"]
    td = env.reset()
    start = td["achieved_goal"].clone()
    td["action"] = torch.zeros(4)
    for _ in range(5):
        td = env.step(td)["next"].set("action", torch.zeros(4))
    torch.testing.assert_close(td["achieved_goal"], start, atol=1e-3, rtol=0)


@pytest.mark.parametrize("dist", GOAL_DISTRIBUTIONS)
def test_batched_env_matches_single_copies(dist):
    from torchrl.envs.utils import check_env_specs

    env = make_fetch_env("FetchPush", goal_distribution=dist, num_envs=3, seed=7)
    assert env.batch_size == torch.Size([3])
    check_env_specs(env)
    env.set_seed(7)
    first = env.reset()
    for i in range(3):  # copy i draws what a single env seeded with seed + i draws
        single = make_fetch_env("FetchPush", goal_distribution=dist, seed=7 + i).reset()
        for key in ("observation", "achieved_goal", "desired_goal"):
            torch.testing.assert_close(first[key][i], single[key], rtol=0, atol=0)
    rollout = env.rollout(50, break_when_any_done=False)
    assert rollout.shape == (3, 50)
    assert rollout["next", "truncated"][:, -1].all() and not rollout["next", "done"][:, :-1].any()
    assert rollout["next", "is_success"].dtype == torch.float32
    # a second episode after the batched reset starts from fresh draws
    again = env.rollout(2, break_when_any_done=False)
    assert not torch.equal(again["desired_goal"][:, 0], rollout["desired_goal"][:, 0])


@pytest.mark.parametrize("bad", [0, -2, 1.5, True])
def test_bad_num_envs(bad):
    with pytest.raises(ValueError, match="num_envs"):
        make_fetch_env("FetchReach", num_envs=bad)
