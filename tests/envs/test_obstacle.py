"""The obstacle tasks: Push and PickAndPlace with the authors' box on the table and their draws."""

import numpy as np
import pytest
import torch

from torchrl_herdt.envs.obstacle import FETCH_OBSTACLES, ObstacleBox, obstacle_env_id
from torchrl_herdt.envs.tasks import GoalTask, get_task

pytestmark = pytest.mark.fetch
OBSTACLE_TASKS = sorted(FETCH_OBSTACLES)
OBJECT_HALF = 0.025  # the Fetch object is a 5 cm cube


def test_the_box_and_the_registry_entries_need_no_simulator():
    box = FETCH_OBSTACLES["FetchPush"][0]
    assert box == ObstacleBox((1.25, 0.70, 0.44), (0.10, 0.025, 0.04), mass=1000.0)
    np.testing.assert_allclose(box.low, (1.15, 0.675, 0.40))
    np.testing.assert_allclose(box.high, (1.35, 0.725, 0.48))
    # PickAndPlace's box is the authors' smaller one, shifted 5 cm to the left
    pick = FETCH_OBSTACLES["FetchPickAndPlace"][0]
    assert pick == ObstacleBox((1.20, 0.70, 0.44), (0.05, 0.025, 0.04), mass=1000.0)
    for name in OBSTACLE_TASKS:
        task = get_task(name)
        assert task.goal_distributions == ("standard", "interval", "obstacle")
        assert task.obstacles_of("obstacle") == FETCH_OBSTACLES[name]
        assert task.obstacles_of("interval") == () == task.obstacles_of("standard")
    for name in ("FetchReach", "FetchSlide"):
        assert "obstacle" not in get_task(name).goal_distributions
        with pytest.raises(ValueError, match="goal distributions"):
            get_task(name).obstacles_of("obstacle")
    with pytest.raises(ValueError, match="not among its goal distributions"):
        GoalTask("bad", lambda *a: None, goal_dim=2, grid_dims=2, curriculum_step=0.1, obstacles={"obstacle": (box,)})
    with pytest.raises(ValueError, match="half_size"):
        ObstacleBox((0.0, 0.0, 0.0), (0.1, 0.0, 0.1))


def test_tasks_without_an_obstacle_refuse_the_setting():
    from torchrl_herdt.envs.fetch import make_fetch_env

    for name in ("FetchReach", "FetchSlide"):
        with pytest.raises(ValueError, match="no obstacle setting"):
            make_fetch_env(name, goal_distribution="obstacle")
        with pytest.raises(ValueError, match="no obstacle setting"):
            obstacle_env_id(name)


def _gym_env(task, goal_distribution):
    import gymnasium as gym

    from torchrl_herdt.envs.interval_goals import interval_env_id, register_interval_envs
    from torchrl_herdt.envs.obstacle import register_obstacle_envs

    register_interval_envs()
    register_obstacle_envs()
    env_id = obstacle_env_id(task) if goal_distribution == "obstacle" else interval_env_id(task)
    return gym.make(env_id).unwrapped  # no time limit: the scripted push below takes longer


@pytest.mark.parametrize("task", OBSTACLE_TASKS)
def test_the_box_stands_on_the_table_between_the_starts_and_the_goals(task):
    fetch = _gym_env(task, "obstacle")
    model, data = fetch.model, fetch.data
    (box,) = FETCH_OBSTACLES[task]
    geom = model.geom("obstacle0")
    np.testing.assert_allclose(data.geom("obstacle0").xpos, box.centre, atol=1e-12)
    np.testing.assert_allclose(geom.size, box.half_size, atol=1e-12)
    assert model.body("obstacle0").mass[0] == pytest.approx(1000.0)
    assert model.body("obstacle0").jntnum[0] == 0  # no joint: fixed to the world
    # on the table top
    table = model.body("table0")
    table_top = table.pos[2] + model.geom_size[table.geomadr[0]][2]
    assert box.low[2] == pytest.approx(table_top)
    # the same scene as the interval one, plus the box (one body, one geom, no joint)
    plain = _gym_env(task, "interval")
    assert (model.nbody, model.ngeom, model.nq) == (plain.model.nbody + 1, plain.model.ngeom + 1, plain.model.nq)
    starts, goals = [], []
    fetch.reset(seed=0)
    for _ in range(100):
        obs, _ = fetch.reset()
        starts.append(obs["achieved_goal"])
        goals.append(obs["desired_goal"])
    starts, goals = np.array(starts), np.array(goals)
    # the authors' draws: object and goal 4.5-15 cm to the gripper's left, 15 cm before and
    # behind it (the interval setting draws x within 15 cm on either side)
    g0 = fetch.initial_gripper_xpos
    for points, dy in ((starts, -0.15), (goals, 0.15)):
        dx = points[:, 0] - g0[0]
        assert dx.min() >= -0.15 and dx.max() <= -0.045 and np.ptp(dx) > 0.09
        np.testing.assert_allclose(points[:, 1], g0[1] + dy, atol=1e-6)
    # along y the box lies between the object's start (with its half-width) and every goal
    assert (starts[:, 1] + OBJECT_HALF < box.low[1]).all() and (goals[:, 1] > box.high[1]).all()
    # along x it stands in the way of the straight pushes: of all of them on Push, of most on
    # PickAndPlace, whose box is half as long
    in_its_way = np.abs(starts[:, 0] - box.centre[0]) < box.half_size[0] + OBJECT_HALF
    assert in_its_way.mean() == (1.0 if task == "FetchPush" else pytest.approx(0.8, abs=0.1))
    assert not any(box.contains(p, margin=OBJECT_HALF) for p in np.concatenate([starts, goals]))


def _scripted_push(fetch, x, *, steps=30):
    """Puts the object at ``x`` on the interval start line, brings the gripper behind it over
    the box, and pushes straight along +y (towards the goals); the object's y at every push step."""
    fetch.reset(seed=0)
    qpos = fetch._utils.get_joint_qpos(fetch.model, fetch.data, "object0:joint")
    qpos[0] = x
    fetch._utils.set_joint_qpos(fetch.model, fetch.data, "object0:joint", qpos)
    fetch._mujoco.mj_forward(fetch.model, fetch.data)
    obs = fetch._get_obs()
    obj = obs["achieved_goal"].copy()

    def move_to(target, limit):
        nonlocal obs
        for _ in range(limit):
            action = np.zeros(4)
            action[:3] = np.clip(10 * (target - obs["observation"][:3]), -1, 1)
            action[3] = -1.0  # fingers closed
            obs, *_ = fetch.step(action)

    grip = obs["observation"][:3]
    move_to(np.array([grip[0], grip[1], 0.56]), 30)  # up, clear of the box's top (0.48 m)
    move_to(np.array([obj[0], obj[1] - 0.07, 0.56]), 40)  # over the box, behind the object
    move_to(np.array([obj[0], obj[1] - 0.07, obj[2]]), 30)  # down to the object's height
    ys = []
    for _ in range(steps):
        obs, *_ = fetch.step(np.array([np.clip(10 * (obj[0] - obs["observation"][0]), -1, 1), 0.5, 0.0, -1.0]))
        ys.append(obs["achieved_goal"][1])
    return np.array(ys)


@pytest.mark.parametrize("task", OBSTACLE_TASKS)
def test_a_straight_push_stops_at_the_box(task):
    (box,) = FETCH_OBSTACLES[task]
    blocked = _scripted_push(_gym_env(task, "obstacle"), box.centre[0])
    # MuJoCo's soft contact lets the pushed object sink a few cm into the box, never through it
    assert blocked.max() < box.high[1] - OBJECT_HALF
    assert blocked[-1] < box.low[1]
    # without the box the same push carries the object past the goal line
    free = _scripted_push(_gym_env(task, "interval"), box.centre[0])
    assert free.max() > 0.899
    # past the box's end the push is free in the obstacle scene too
    beside = _scripted_push(_gym_env(task, "obstacle"), box.high[0] + 0.06)
    assert beside.max() > 0.899


def test_obstacle_envs_through_the_registry():
    from torchrl.envs.utils import check_env_specs

    for name in OBSTACLE_TASKS:
        env = get_task(name).make("obstacle")
        check_env_specs(env, seed=0)
        td = env.rollout(50)
        assert td["next", "truncated"][-1].item() and td["observation"].shape == (50, 25)
        assert td["is_success"].dtype == torch.float32
    batched = get_task("FetchPush").make("obstacle", num_envs=2)
    assert batched.batch_size == (2,) and batched.reset()["desired_goal"][:, 1].gt(0.725).all()


def test_the_gripper_starts_above_the_box():
    # the authors' obstacle scenes start the gripper 20 cm higher than gymnasium-robotics'
    # Push, where PickAndPlace's starts anyway: above the box's top, not against its corner
    start = _gym_env("FetchPickAndPlace", "interval").initial_gripper_xpos
    for task in OBSTACLE_TASKS:
        (box,) = FETCH_OBSTACLES[task]
        fetch = _gym_env(task, "obstacle")
        np.testing.assert_allclose(fetch.initial_gripper_xpos, start, atol=1e-6)
        assert fetch.initial_gripper_xpos[2] > box.high[2] + 0.05
        assert fetch.height_offset == pytest.approx(_gym_env(task, "interval").height_offset)
