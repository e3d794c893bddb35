"""The Lagrange multiplier of PPO-Lagrangian, as a small injectable object."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from resdob.core import InvalidInputError, option


def lagrange_step(multiplier: float, episode_cost: float, cost_limit: float, lr: float, upper: float) -> float:
    """One projected gradient-ascent step on ``λ``: ``clip(λ + lr·(J_c − d), 0, upper)``.

    The multiplier grows while the episode cost ``J_c`` exceeds the limit ``d``
    and shrinks (never below 0) once it is under.
    """
    if not (math.isfinite(episode_cost) and math.isfinite(multiplier)):
        raise InvalidInputError(f"lagrange_step: non-finite input (λ={multiplier}, J_c={episode_cost})")
    return min(max(multiplier + lr * (episode_cost - cost_limit), 0.0), upper)


@dataclass(frozen=True)
class LagrangeConfig:
    """How the cost constraint ``J_c ≤ d`` is enforced."""

    cost_limit: float = option(25.0, help="allowed cost per episode d (the paper: 25 per episode)")
    init: float = option(0.0, help="initial multiplier λ₀ (≥ 0)")
    lr: float = option(0.035, help="multiplier learning rate per update, per unit of cost excess")
    upper: float = option(100.0, help="largest multiplier allowed (keeps the penalty bounded)")
    fixed: bool = option(
        False,
        help="hold λ at init (with init 0: cost is ignored, as in the paper's simulator pre-training of the car)",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cost_limit) and self.cost_limit >= 0):
            raise InvalidInputError(f"LagrangeConfig: cost_limit must be finite and ≥ 0, got {self.cost_limit}")
        if not (0 <= self.init <= self.upper and math.isfinite(self.upper)):
            raise InvalidInputError(f"LagrangeConfig: need 0 ≤ init ≤ upper < inf, got {self.init}, {self.upper}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise InvalidInputError(f"LagrangeConfig: lr must be finite and > 0, got {self.lr}")


class LagrangeMultiplier:
    """Holds ``λ`` and updates it from the measured episode cost."""

    def __init__(self, config: LagrangeConfig | None = None) -> None:
        self.config = config or LagrangeConfig()
        self.value = float(self.config.init)

    def update(self, episode_cost: float) -> float:
        """Step ``λ`` with the latest mean episode cost; returns the new value."""
        c = self.config
        if c.fixed:
            if not math.isfinite(float(episode_cost)):
                raise InvalidInputError(f"LagrangeMultiplier: non-finite episode cost {episode_cost}")
            return self.value
        self.value = lagrange_step(self.value, float(episode_cost), c.cost_limit, c.lr, c.upper)
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """Checkpointable state."""
        return {"value": self.value}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.value = float(state["value"])
