"""resdob.learning: the online residual model and PPO-Lagrangian.

Depends on :mod:`resdob.core` only. The residual model implements
:class:`resdob.core.ResidualModel`; the agent is assembled from a Gaussian
policy, reward and cost critics, an observation normaliser and an injectable
:class:`LagrangeMultiplier`. The pure maths (GAE, losses, multiplier step) is
in :mod:`resdob.learning.ppo` and :mod:`resdob.learning.lagrange`.
"""

from resdob.learning.action_map import ActionMap
from resdob.learning.agent import Action, PPOLagConfig, PPOLagrangian
from resdob.learning.buffer import RolloutBatch, RolloutBuffer
from resdob.learning.checkpoint import CHECKPOINT_FORMAT, PolicyIO, load_checkpoint, save_checkpoint
from resdob.learning.lagrange import (
    AdamState,
    LagrangeConfig,
    LagrangeMultiplier,
    PIDState,
    adam_lagrange_step,
    lagrange_step,
    pid_lagrange_step,
)
from resdob.learning.networks import Critic, GaussianPolicy, RunningMeanStd
from resdob.learning.ppo import (
    approx_kl,
    clipped_surrogate_loss,
    gae,
    gaussian_log_prob,
    normalise,
    penalised_advantage,
    value_loss,
)
from resdob.learning.residual import (
    MLPResidual,
    ResidualConfig,
    observed_derivative,
    residual_target,
    wrap_angle,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "Action",
    "ActionMap",
    "AdamState",
    "Critic",
    "GaussianPolicy",
    "LagrangeConfig",
    "LagrangeMultiplier",
    "MLPResidual",
    "PIDState",
    "PPOLagConfig",
    "PPOLagrangian",
    "PolicyIO",
    "ResidualConfig",
    "RolloutBatch",
    "RolloutBuffer",
    "RunningMeanStd",
    "adam_lagrange_step",
    "approx_kl",
    "clipped_surrogate_loss",
    "gae",
    "gaussian_log_prob",
    "lagrange_step",
    "load_checkpoint",
    "normalise",
    "observed_derivative",
    "penalised_advantage",
    "pid_lagrange_step",
    "residual_target",
    "save_checkpoint",
    "value_loss",
    "wrap_angle",
]
