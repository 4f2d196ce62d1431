"""Replay-buffer components: the HER replay buffer, the proportional sampler, and HGG's pool of
achieved-goal trajectories."""

from torchrl_herdt.data.hgg_pool import AchievedGoalPool
from torchrl_herdt.data.her_buffer import make_her_replay_buffer
from torchrl_herdt.data.proportional_sampler import ProportionalSampler

__all__ = ["AchievedGoalPool", "ProportionalSampler", "make_her_replay_buffer"]
