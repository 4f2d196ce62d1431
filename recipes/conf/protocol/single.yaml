# @package _global_
# The paper's single-worker protocol: one episode per round, updates of 256 transitions
# (the settings' defaults: num_envs=1, episodes_per_cycle=50, batch_size=256).
