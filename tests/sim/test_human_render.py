"""``render_mode="human"``: a clear error without pygame, gymnasium's HumanRendering with it."""

from __future__ import annotations

import sys
import types
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import resdob.sim  # noqa: F401 - registers the ids
from resdob.core import InvalidInputError
from resdob.sim import SafetyGymEnv


@pytest.mark.parametrize("env_id", ["resdob/PointGoal1-v0", "resdob/F110Arena-v0"])
def test_human_without_pygame_fails_at_make_with_how_to_fix(env_id: str, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "pygame", None)  # `import pygame` raises ImportError
    with pytest.raises(InvalidInputError, match=r"pip install pygame.*rgb_array"):
        gym.make(env_id, render_mode="human")


def test_direct_construction_points_to_make() -> None:
    with pytest.raises(InvalidInputError, match=r"gymnasium\.make"):
        SafetyGymEnv(render_mode="human")


def _fake_pygame(shown: list[Any]) -> types.ModuleType:
    """Just the pygame calls gymnasium's HumanRendering makes, recording each frame shown."""

    class Window:
        def blit(self, surf: Any, pos: Any) -> None:
            shown.append(surf)

    class Clock:
        def tick(self, fps: float) -> None:
            pass

    mod = types.ModuleType("pygame")
    mod.display = types.SimpleNamespace(  # type: ignore[attr-defined]
        init=lambda: None, set_mode=lambda size: Window(), flip=lambda: None, quit=lambda: None
    )
    mod.time = types.SimpleNamespace(Clock=Clock)  # type: ignore[attr-defined]
    mod.surfarray = types.SimpleNamespace(make_surface=lambda a: np.array(a))  # type: ignore[attr-defined]
    mod.event = types.SimpleNamespace(pump=lambda: None)  # type: ignore[attr-defined]
    mod.quit = lambda: None  # type: ignore[attr-defined]
    return mod


def test_human_with_pygame_shows_every_frame(monkeypatch) -> None:
    shown: list[Any] = []
    monkeypatch.setitem(sys.modules, "pygame", _fake_pygame(shown))
    env = gym.make("resdob/PointGoal1-v0", render_mode="human")
    assert env.render_mode == "human"
    env.reset(seed=0)
    env.step(env.action_space.sample())
    env.step(env.action_space.sample())
    frame = env.unwrapped.render()
    assert len(shown) == 3  # reset and each step
    assert shown[-1].shape == np.transpose(frame, (1, 0, 2)).shape
    env.close()
