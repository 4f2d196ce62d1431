"""Losses: TorchRL objectives extended with the HER-paper extras, and the fused soft update."""

from torchrl_herdt.objectives.ddpg_her import ClippedTD0Estimator, HERDDPGLoss
from torchrl_herdt.objectives.soft_update import ForeachSoftUpdate

__all__ = ["ClippedTD0Estimator", "ForeachSoftUpdate", "HERDDPGLoss"]
