"""Losses: TorchRL objectives extended with the HER-paper extras."""

from torchrl_herdt.objectives.ddpg_her import ForeachSoftUpdate, HERDDPGLoss

__all__ = ["ForeachSoftUpdate", "HERDDPGLoss"]
