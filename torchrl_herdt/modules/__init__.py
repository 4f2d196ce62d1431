"""TensorDict modules: the goal-conditioned actor and critic, exploration, normalisers, the tree policy and the curriculum it walks."""

from torchrl_herdt.modules.actor_critic import make_ddpg_actor_critic
from torchrl_herdt.modules.exploration import HERExploration
from torchrl_herdt.modules.normalizer import GoalObservationNormalizer, RunningNormalizer
from torchrl_herdt.modules.tree_curriculum import TreeCurriculum
from torchrl_herdt.modules.tree_policy import TreePolicy

__all__ = [
    "GoalObservationNormalizer",
    "HERExploration",
    "RunningNormalizer",
    "TreeCurriculum",
    "TreePolicy",
    "make_ddpg_actor_critic",
]
