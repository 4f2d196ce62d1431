"""TorchRL transforms: hindsight relabelling and episode energy for replay buffers; curriculum goals
(HERDT's trees, HGG's matched hindsight goals) for envs."""

from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.transforms.energy import EpisodeEnergyTransform
from torchrl_herdt.transforms.her import HERRelabelTransform
from torchrl_herdt.transforms.hgg import HGGGoalTransform

__all__ = ["CurriculumGoalTransform", "EpisodeEnergyTransform", "HERRelabelTransform", "HGGGoalTransform"]
