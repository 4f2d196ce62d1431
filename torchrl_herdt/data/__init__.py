"""Replay-buffer components: the HER replay buffer and the proportional sampler."""
from torchrl_herdt.data.hgg_pool import AchievedGoalPool
from torchrl_herdt.data.her_buffer import make_her_replay_buffer
from torchrl_herdt.data.proportional_sampler import ProportionalSampler

__all__ = ["AchievedGoalPool", "ProportionalSampler", "make_her_replay_buffer"]
