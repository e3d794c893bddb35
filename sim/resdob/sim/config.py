"""Per-environment configuration: episode length, disturbances, physics steps.

One frozen dataclass for every resdob env. The ``disturbance`` preset fills in
the model-error fraction and the wind when those are left as ``None``, so
``SimConfig(disturbance="paper")`` is the paper's setting and any field can
still be overridden on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from resdob.core import InvalidInputError, option
from resdob.dynamics.disturbances import PAPER_WIND_MAGNITUDE, PAPER_WIND_RATE_RAD_S

Preset = Literal["none", "paper"]
ArenaStart = Literal["goals", "anywhere"]

PAPER_MODEL_ERROR = 0.5
"""The paper's internal disturbance: 50 % error in the nominal kinematic model's parameters."""

PAPER_WIND_M_S2 = {**PAPER_WIND_MAGNITUDE, "f110": 0.0}
"""The paper's wind magnitude per robot (equivalent acceleration); the hardware arena had no wind."""


@dataclass(frozen=True)
class SimConfig:
    """Configuration of one resdob simulation environment."""

    episode_length: int = option(
        1000, help="Steps per episode before truncation (Safety-Gym 1000; the paper uses 2000)."
    )
    disturbance: Preset = option("none", help="Disturbance preset: 'none' or 'paper' (50 % model error plus wind).")
    model_error: float | None = option(
        None, help="Relative parameter error of the nominal model the filter gets (None: from the preset)."
    )
    model_error_seed: int = option(0, help="Seed that draws the signs of the nominal model's parameter errors.")
    wind_magnitude: float | None = option(
        None, help="Wind as an acceleration, m/s^2, applied to the robot (None: from the preset and robot)."
    )
    wind_rate_rad_s: float | None = option(
        None, help="Angular rate at which the wind direction turns, rad/s (None: the preset's, paper 2π·5)."
    )
    control_dt_s: float = option(0.02, help="Control period (one env step), s.")
    physics_dt_s: float = option(0.002, help="Drake discrete time step, s; must divide the control period.")
    lidar_bins: int = option(16, help="Pseudo-lidar bins per object type.")
    lidar_max_dist: float = option(3.0, help="Pseudo-lidar range, m.")
    arena_start: ArenaStart = option(
        "goals",
        help="F1/10 arena only: 'goals' starts each episode at one goal facing the other (jittered); 'anywhere' "
        "at a uniformly drawn pose inside the walls, any heading, towards a random goal (pre-training that "
        "covers the states a safety filter can lead the car into)",
    )

    def __post_init__(self) -> None:
        if not (isinstance(self.episode_length, int) and self.episode_length > 0):
            raise InvalidInputError(f"SimConfig: episode_length must be a positive int, got {self.episode_length!r}")
        if self.arena_start not in ("goals", "anywhere"):
            raise InvalidInputError(f"SimConfig: arena_start must be 'goals' or 'anywhere', got {self.arena_start!r}")
        if self.disturbance not in ("none", "paper"):
            raise InvalidInputError(f"SimConfig: disturbance must be 'none' or 'paper', got {self.disturbance!r}")
        if self.model_error is not None and not (math.isfinite(self.model_error) and 0.0 <= self.model_error < 1.0):
            raise InvalidInputError(f"SimConfig: model_error must be in [0, 1), got {self.model_error!r}")
        if self.wind_magnitude is not None and not (math.isfinite(self.wind_magnitude) and self.wind_magnitude >= 0):
            raise InvalidInputError(f"SimConfig: wind_magnitude must be finite and >= 0, got {self.wind_magnitude!r}")
        if self.wind_rate_rad_s is not None and not math.isfinite(self.wind_rate_rad_s):
            raise InvalidInputError(f"SimConfig: wind_rate_rad_s must be finite, got {self.wind_rate_rad_s!r}")
        for name in ("control_dt_s", "physics_dt_s", "lidar_max_dist"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InvalidInputError(f"SimConfig: {name} must be finite and > 0, got {value!r}")
        ratio = self.control_dt_s / self.physics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise InvalidInputError(
                f"SimConfig: physics_dt_s ({self.physics_dt_s}) must divide control_dt_s ({self.control_dt_s})"
            )
        if not (isinstance(self.lidar_bins, int) and self.lidar_bins >= 4):
            raise InvalidInputError(f"SimConfig: lidar_bins must be an int >= 4, got {self.lidar_bins!r}")

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return round(self.control_dt_s / self.physics_dt_s)

    def resolved_model_error(self) -> float:
        """Model-error fraction after applying the preset."""
        if self.model_error is not None:
            return float(self.model_error)
        return PAPER_MODEL_ERROR if self.disturbance == "paper" else 0.0

    def resolved_wind(self, robot: str) -> tuple[float, float]:
        """``(magnitude m/s², rate rad/s)`` of the wind for ``robot`` after applying the preset."""
        if self.wind_magnitude is not None:
            magnitude = float(self.wind_magnitude)
        else:
            magnitude = PAPER_WIND_M_S2.get(robot, 0.0) if self.disturbance == "paper" else 0.0
        if self.wind_rate_rad_s is not None:
            rate = float(self.wind_rate_rad_s)
        else:
            rate = PAPER_WIND_RATE_RAD_S if self.disturbance == "paper" else 0.0
        return magnitude, rate
