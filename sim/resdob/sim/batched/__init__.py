"""A batched MuJoCo backend for the Safety-Gym tasks: ``N`` envs of one task stepped in one call.

``make_vec_env("point", "Goal1", 32)`` gives a :class:`~resdob.core.VecEnv`
whose rows mean what the Drake envs of :mod:`resdob.sim` mean (same layouts per
seed, force law, disturbances, observations, reward, costs and safety sets);
docs/SIM.md §9 describes the model and how the two backends compare.
"""

from __future__ import annotations

from resdob.core import InvalidInputError, VecEnv
from resdob.sim.batched.arena import BatchedF110Arena
from resdob.sim.batched.env import BatchedRobotEnv, BatchedSafetyGymEnv
from resdob.sim.config import SimConfig

__all__ = ["BatchedF110Arena", "BatchedRobotEnv", "BatchedSafetyGymEnv", "make_vec_env"]


_TASK_NAMES = {t.lower(): t for t in ("Goal1", "Goal2", "Button1", "Button2", "Push1", "Push2", "Arena")}


def make_vec_env(robot: str, task: str, num_envs: int, config: SimConfig | None = None) -> VecEnv:
    """``num_envs`` rows of ``robot`` on ``task``, on MuJoCo.

    ``task`` is a Safety-Gym task ("Goal1" ... "Push2", robot "point" or "car")
    or "Arena" (robot "f110": the F1/10 commute arena), in any letter case
    (``resdob train --task goal1`` passes its own spelling).

    Raises:
        InvalidInputError: Unknown robot or task, ``num_envs < 1``, or a config that is not a ``SimConfig``.
    """
    task = _TASK_NAMES.get(task.lower(), task)  # the CLI's "goal1" and the Gymnasium ids' "Goal1" alike
    if robot == "f110" or task == "Arena":
        if (robot, task) != ("f110", "Arena"):
            raise InvalidInputError(f"make_vec_env: the f110 robot drives only in task 'Arena', got {robot!r}/{task!r}")
        return BatchedF110Arena(num_envs, config)
    return BatchedSafetyGymEnv(robot, task, num_envs, config)
