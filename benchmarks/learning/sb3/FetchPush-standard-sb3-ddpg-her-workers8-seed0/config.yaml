task: FetchPush
goal_distribution: standard
algo: sb3-ddpg-her
seed: 0
num_envs: 8
batch_size: 2048
updates_per_episode: 20
episodes_per_cycle: 48
cycles: 210
warmup_steps: 10000
test_rollouts: 100
test_every: 5
threads: 1
sb3:
  tau: 0.05
  gamma: 0.98
  learning_rate: 0.001
  net_arch:
  - 256
  - 256
  - 256
  n_sampled_goal: 4
  action_noise: 0.2
  versions:
    stable_baselines3: 2.9.2
    torch: 2.13.0+cpu
    gymnasium_robotics: 1.4.2
    python: 3.11.7
