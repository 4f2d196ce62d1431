"""Does the MuJoCo version change FetchPush? Scripted pushes and random exploration, per version.

The authors ran FetchPush-v1 on MuJoCo 2.1 (mujoco-py); this package runs ``FetchPush-v4`` on
the ``mujoco`` bindings, and gymnasium-robotics 1.4.2 accepts both the 2.3 and the 3.x
series. Run this script once per installed version (one virtual environment each, see
``benchmarks/studies/object-task-levers.md``) and compare what it prints:

- **scripted push**: a feedback controller (go behind the object on the line to the goal,
  lower to the object's height, push along the line, re-aimed every step) on ``--episodes``
  seeded standard-goal episodes, at two speeds: ``careful`` (actions bounded by 0.5) and
  ``fast`` (1.0, a marginal controller that overshoots, whose success rate shows small
  contact differences); the success rate and the final object-goal distance.
- **random exploration**: uniform random actions, as the recipe's 10,000 warm-up steps,
  on ``--random-episodes`` episodes: how often the object moves at least 1 cm / 5 cm, the
  signal HER needs before it can learn anything.

Usage::

    python benchmarks/bench_simulator_versions.py --episodes 30 --random-episodes 200
"""

from __future__ import annotations

import argparse
import json
import platform

import numpy as np


def scripted_action(obs: np.ndarray, goal: np.ndarray, max_speed: float = 0.5) -> np.ndarray:
    """One step of the push controller on FetchPush's observation (gripper 0:3, object 3:6).

    ``max_speed`` bounds each action coordinate: 0.5 pushes carefully, 1.0 (the action
    space's bound) overshoots often, a marginal controller whose success shows small contact
    differences.
    """
    grip, obj = obs[0:3], obs[3:6]
    line = goal[:2] - obj[:2]
    u = line / max(np.linalg.norm(line), 1e-6)
    behind = obj[:2] - 0.05 * u  # where the fingers must be to push the object along u
    hover = obj[2] + 0.07
    if np.linalg.norm(grip[:2] - behind) > 0.02:
        # not behind the object: lift clear of it first, then move over the pushing point
        target = np.array([*grip[:2], hover]) if grip[2] < hover - 0.02 else np.array([*behind, hover])
    elif grip[2] > obj[2] + 0.01:
        target = np.array([*behind, obj[2]])  # lower to the object's height
    else:
        # push along the line, aiming the fingers where they are when the object is at the goal
        target = np.array([*(goal[:2] - 0.05 * u), obj[2]])
    action = np.zeros(4)
    action[:3] = np.clip(10.0 * (target - grip), -max_speed, max_speed)
    action[3] = -1.0  # fingers closed
    return action


def run(episodes: int, random_episodes: int, seed: int) -> dict:
    import gymnasium as gym
    import gymnasium_robotics
    import mujoco

    gym.register_envs(gymnasium_robotics)
    env = gym.make("FetchPush-v4")
    scripted = {}
    for name, speed in (("careful", 0.5), ("fast", 1.0)):
        successes, distances = [], []
        for k in range(episodes):
            obs, _ = env.reset(seed=seed + k)
            for _ in range(50):
                obs, _, _, _, info = env.step(scripted_action(obs["observation"], obs["desired_goal"], speed))
            successes.append(float(info["is_success"]))
            distances.append(float(np.linalg.norm(obs["achieved_goal"] - obs["desired_goal"])))
        scripted[f"scripted_{name}_success"] = float(np.mean(successes))
        scripted[f"scripted_{name}_final_distance_cm"] = 100 * float(np.mean(distances))
    rng = np.random.default_rng(seed)
    moved = []
    for k in range(random_episodes):
        obs, _ = env.reset(seed=seed + 10_000 + k)
        start = obs["achieved_goal"].copy()
        for _ in range(50):
            obs, *_ = env.step(rng.uniform(-1.0, 1.0, size=4))
        moved.append(float(np.linalg.norm(obs["achieved_goal"] - start)))
    env.close()
    moved = np.array(moved)
    return {
        "mujoco": mujoco.__version__,
        "gymnasium_robotics": gymnasium_robotics.__version__,
        "python": platform.python_version(),
        **scripted,
        "random_moved_1cm": float((moved > 0.01).mean()),
        "random_moved_5cm": float((moved > 0.05).mean()),
        "random_mean_displacement_cm": 100 * float(moved.mean()),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--random-episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    print(json.dumps(run(args.episodes, args.random_episodes, args.seed), indent=1))


if __name__ == "__main__":
    main()
