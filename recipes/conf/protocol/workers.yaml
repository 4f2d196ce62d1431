# @package _global_
# The workers-equivalent protocol: 8 episodes side by side per round in one batched env, then
# updates_per_episode updates of batch 8 x 256 (what averaging the gradients of 8 HER workers
# amounts to), one target update per round. The samples per env step equal the single-worker
# protocol's (20 x 256 per episode); published DDPG+HER curves on the object tasks come from
# 8-19 such workers.
num_envs: 8
episodes_per_cycle: 48
batch_size: 2048
