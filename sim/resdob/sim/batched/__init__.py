"""A batched MuJoCo backend for the Safety-Gym tasks: ``N`` envs of one task stepped in one call.

``make_vec_env("point", "Goal1", 32)`` gives a :class:`~resdob.core.VecEnv`
whose rows mean what the Drake envs of :mod:`resdob.sim` mean (same layouts per
seed, force law, disturbances, observations, reward, costs and safety sets);
docs/SIM.md §9 describes the model and how the two backends compare.
"""

from __future__ import annotations

from resdob.core import VecEnv
from resdob.sim.batched.env import PAD_CIRCLE_CENTER, BatchedSafetyGymEnv
from resdob.sim.config import SimConfig

__all__ = ["PAD_CIRCLE_CENTER", "BatchedSafetyGymEnv", "make_vec_env"]


def make_vec_env(robot: str, task: str, num_envs: int, config: SimConfig | None = None) -> VecEnv:
    """``num_envs`` rows of ``robot`` on Safety-Gym ``task`` ("Goal1" ... "Push2"), on MuJoCo.

    Raises:
        InvalidInputError: Unknown robot or task, ``num_envs < 1``, or a config that is not a ``SimConfig``.
    """
    return BatchedSafetyGymEnv(robot, task, num_envs, config)
