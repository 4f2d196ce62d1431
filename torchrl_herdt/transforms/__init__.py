"""TorchRL transforms: hindsight relabelling for replay buffers, curriculum goals for envs."""
from torchrl_herdt.transforms.curriculum import CurriculumGoalTransform
from torchrl_herdt.transforms.her import HERRelabelTransform, make_her_replay_buffer

__all__ = ["CurriculumGoalTransform", "HERRelabelTransform", "make_her_replay_buffer"]
