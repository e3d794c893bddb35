"""``render_mode="human"``: resdob's frames in a pygame window, through gymnasium's ``HumanRendering``.

The envs draw ``rgb_array`` frames only; the registered entry points wrap them
in :class:`gymnasium.wrappers.HumanRendering` when ``gymnasium.make`` asks for
``"human"``. pygame is not a dependency of resdob: asking for ``"human"``
without it fails at ``make`` with how to get it (or what to use instead),
rather than at the first ``reset`` with gymnasium's generic hint.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

import gymnasium as gym

from resdob.core import InvalidInputError

HUMAN_NEEDS_PYGAME = (
    "render_mode='human' shows the frames in a pygame window and pygame is not installed: "
    "`pip install pygame`, or use render_mode='rgb_array' (frames as arrays; resdob.sim.save_video "
    "writes them to a GIF or MP4)"
)


def check_pygame() -> None:
    """Raise the clear error when pygame cannot be imported.

    Raises:
        InvalidInputError: pygame is missing.
    """
    try:
        importlib.import_module("pygame")  # an optional module with no stubs: not a static import
    except ImportError as err:
        raise InvalidInputError(HUMAN_NEEDS_PYGAME) from err


def _make(cls: Callable[..., gym.Env[Any, Any]], render_mode: str | None, kwargs: dict[str, Any]) -> gym.Env[Any, Any]:
    if render_mode == "human":
        check_pygame()
        return gym.wrappers.HumanRendering(cls(render_mode="rgb_array", **kwargs))
    return cls(render_mode=render_mode, **kwargs)


def safety_gym(render_mode: str | None = None, **kwargs: Any) -> gym.Env[Any, Any]:
    """Entry point of the Safety-Gym ids (``resdob/PointGoal1-v0`` ...)."""
    from resdob.sim.safety_gym import SafetyGymEnv

    return _make(SafetyGymEnv, render_mode, kwargs)


def f110_arena(render_mode: str | None = None, **kwargs: Any) -> gym.Env[Any, Any]:
    """Entry point of ``resdob/F110Arena-v0``."""
    from resdob.sim.f110_arena import F110ArenaEnv

    return _make(F110ArenaEnv, render_mode, kwargs)
