"""resdob.sim: Safety-Gym's tasks and the F1/10 arena on Drake, with the paper's disturbances.

Importing this package registers the gymnasium ids ``resdob/{Point,Car}{Goal1,
Goal2,Button1,Button2,Push1,Push2}-v0`` and ``resdob/F110Arena-v0``. Keyword
arguments of ``gymnasium.make`` are :class:`SimConfig` fields (``episode_length``,
``disturbance``, ``model_error``, ``wind_magnitude``, ``wind_rate_rad_s``, ...) or a
whole ``config=SimConfig(...)``; the episode seed is ``reset(seed=...)``.

Without importing this package first, ``gymnasium.make("resdob.sim:resdob/PointGoal1-v0")``
imports it (gymnasium 1.x's ``module:id`` form; 1.x dropped the plugin entry points that
0.26–0.29 loaded, which the distribution still declares for those versions).

:class:`SafetyShield` puts any of the five methods' safety layers around an env
(resdob's, or any other given a nominal model and the state and safety-set callables).
"""

from __future__ import annotations

import gymnasium

from resdob.sim import arena
from resdob.sim.checks import check_vec_env
from resdob.sim.config import SimConfig
from resdob.sim.f110_arena import F110ArenaEnv
from resdob.sim.layouts import TASK_NAMES, TASKS
from resdob.sim.render import render_frame
from resdob.sim.safety_gym import SafetyGymEnv
from resdob.sim.shield import SafetyShield, ShieldConfig
from resdob.sim.video import record_episode, save_video
from resdob.sim.wrappers import SafetyGymnasiumStep, make_safety_gymnasium

ROBOT_PREFIX = {"point": "Point", "car": "Car"}


def env_ids() -> tuple[str, ...]:
    """Every registered resdob env id."""
    ids = [f"resdob/{ROBOT_PREFIX[r]}{t}-v0" for r in ("point", "car") for t in TASK_NAMES]
    return (*ids, "resdob/F110Arena-v0")


def register_envs() -> None:
    """Register every resdob id with gymnasium (idempotent; the ``gymnasium.envs`` entry point)."""
    for robot, prefix in ROBOT_PREFIX.items():
        for task in TASK_NAMES:
            env_id = f"resdob/{prefix}{task}-v0"
            if env_id not in gymnasium.registry:
                gymnasium.register(
                    id=env_id,
                    entry_point="resdob.sim.human:safety_gym",
                    kwargs={"robot": robot, "task": task},
                    disable_env_checker=True,
                )
    if "resdob/F110Arena-v0" not in gymnasium.registry:
        gymnasium.register(
            id="resdob/F110Arena-v0", entry_point="resdob.sim.human:f110_arena", disable_env_checker=True
        )


register_envs()

__all__ = [
    "TASKS",
    "TASK_NAMES",
    "F110ArenaEnv",
    "SafetyGymEnv",
    "SafetyGymnasiumStep",
    "SafetyShield",
    "ShieldConfig",
    "SimConfig",
    "arena",
    "check_vec_env",
    "env_ids",
    "make_safety_gymnasium",
    "record_episode",
    "register_envs",
    "render_frame",
    "save_video",
]
