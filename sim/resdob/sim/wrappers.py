"""Safety-Gymnasium's step signature for code written against it."""

from __future__ import annotations

from typing import Any

import gymnasium as gym

from resdob.core import InvalidInputError


class SafetyGymnasiumStep(gym.Wrapper):
    """``step`` returns ``(obs, reward, cost, terminated, truncated, info)``, as Safety-Gymnasium does.

    The cost is ``info["cost"]`` of the wrapped resdob env; ``reset`` is unchanged.
    """

    def step(self, action: Any) -> tuple[Any, float, float, bool, bool, dict[str, Any]]:  # type: ignore[override]
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(reward), float(info["cost"]), bool(terminated), bool(truncated), info


def make_safety_gymnasium(env_id: str, **kwargs: Any) -> SafetyGymnasiumStep:
    """``safety_gymnasium.make`` look-alike: ``"SafetyPointGoal1-v0"`` → the resdob env, 6-tuple steps.

    Also accepts resdob ids (``"resdob/PointGoal1-v0"``). Keyword arguments go to
    ``gymnasium.make`` (``SimConfig`` fields, ``render_mode``).

    Raises:
        InvalidInputError: No resdob env matches ``env_id``.
    """
    import resdob.sim  # noqa: F401 - registers the ids

    name = env_id
    if name.startswith("Safety") and not name.startswith("resdob/"):
        name = "resdob/" + name.removeprefix("Safety")
    if name not in gym.registry or not name.startswith("resdob/"):
        raise InvalidInputError(f"make_safety_gymnasium: no resdob env for {env_id!r}")
    return SafetyGymnasiumStep(gym.make(name, **kwargs))
