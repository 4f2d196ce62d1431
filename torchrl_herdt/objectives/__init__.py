"""Losses: TorchRL objectives extended with the HER-paper extras, the fused soft update, and
the Q-value a loss trains read back for the curriculum."""

from torchrl_herdt.objectives.ddpg_her import ClippedTD0Estimator, HERDDPGLoss
from torchrl_herdt.objectives.q_value import LossQValue
from torchrl_herdt.objectives.sac_her import HERSACLoss
from torchrl_herdt.objectives.soft_update import ForeachSoftUpdate
from torchrl_herdt.objectives.td3_her import HERTD3Loss

__all__ = ["ClippedTD0Estimator", "ForeachSoftUpdate", "HERDDPGLoss", "HERSACLoss", "HERTD3Loss", "LossQValue"]
