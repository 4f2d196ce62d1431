"""torchrl_herdt: HERDT (hindsight experience replay with curriculum goals from evolved
decision trees) as TorchRL components."""

from torchrl_herdt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from torchrl_herdt.data import ProportionalSampler, make_her_replay_buffer
from torchrl_herdt.envs import FETCH_TASKS, PointGoalEnv, make_fetch_env
from torchrl_herdt.evaluation import ProcessEvaluator, success_rate
from torchrl_herdt.goals import SparseGoalReward, goal_distance
from torchrl_herdt.modules import (
    GoalObservationNormalizer,
    HERExploration,
    RunningNormalizer,
    TreeCurriculum,
    TreePolicy,
    make_ddpg_actor_critic,
)
from torchrl_herdt.objectives import ForeachSoftUpdate, HERDDPGLoss, HERSACLoss, HERTD3Loss, LossQValue
from torchrl_herdt.transforms import (
    CurriculumGoalTransform,
    EpisodeEnergyTransform,
    HERRelabelTransform,
)
from torchrl_herdt.trees import (
    DecisionTree,
    EvolutionConfig,
    GoalGrid,
    GridWorld,
    WarmupResult,
    evolve_trees,
    grid_for_pairs,
    sample_start_target_pairs,
    warm_up,
)

__version__ = "0.1.0"

__all__ = [
    "CheckpointError",
    "CurriculumGoalTransform",
    "DecisionTree",
    "EpisodeEnergyTransform",
    "EvolutionConfig",
    "FETCH_TASKS",
    "ForeachSoftUpdate",
    "GoalGrid",
    "GoalObservationNormalizer",
    "GridWorld",
    "HERDDPGLoss",
    "HERSACLoss",
    "HERTD3Loss",
    "HERExploration",
    "HERRelabelTransform",
    "LossQValue",
    "PointGoalEnv",
    "ProcessEvaluator",
    "ProportionalSampler",
    "RunningNormalizer",
    "SparseGoalReward",
    "TreeCurriculum",
    "TreePolicy",
    "WarmupResult",
    "evolve_trees",
    "goal_distance",
    "grid_for_pairs",
    "load_checkpoint",
    "make_ddpg_actor_critic",
    "make_fetch_env",
    "make_her_replay_buffer",
    "sample_start_target_pairs",
    "save_checkpoint",
    "success_rate",
    "warm_up",
]
