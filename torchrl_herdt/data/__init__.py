"""Replay-buffer components: samplers."""
from torchrl_herdt.data.proportional_sampler import ProportionalSampler

__all__ = ["ProportionalSampler"]
