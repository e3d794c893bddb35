"""The paper's five methods assembled for the car, and the emulated world behind the bus.

:func:`build_method` turns a :class:`MethodConfig` into the injected parts of
the harness (nominal model with model error, DOB with declared assumptions,
online residual, robust CBF filter preset, goal-seeking policy);
:func:`build_plant` makes the emulator's F1/10 plant with wind. Both configs
are written into every log, so a replay rebuilds exactly the same parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from resdob.core import ControlAffineModel, InvalidInputError, Plant, TimeNs, option
from resdob.dynamics import F110Nominal, F110Plant, ModelError, Wind
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver
from resdob.firmware_bridge import STEER_MAX_RAD, STEER_MIN_RAD
from resdob.hil.harness import Method
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.learning import MLPResidual, ResidualConfig
from resdob.safety import METHODS, CBFFilter, method_preset
from resdob.sim import arena

MethodName = Literal["ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf"]

SERVO_STEER_LIMIT = min(abs(STEER_MIN_RAD), abs(STEER_MAX_RAD))
"""Largest symmetric steering angle the F1TENTH servo clamp can deliver (≈ 0.263 rad)."""


@dataclass(frozen=True)
class MethodConfig:
    """One method on the car: which parts, their gains and what is declared about d."""

    method: MethodName = option("res-dob-cbf", help="Method: ppo-lag, cbf, dob-cbf, res-cbf or res-dob-cbf.")
    robot_radius: float = option(0.2, help="Car footprint radius added to every obstacle and wall (m).")
    model_error: float = option(0.5, help="Relative error of the nominal model's identified parameters.")
    model_error_seed: int = option(0, help="Seed of the model-error signs.")
    alphas: tuple[float, ...] = option((2.0, 2.0), help="HOCBF class-K gains (1/s).")
    dob_a: float = option(1.0, help="DOB predictor gain a (1/s).")
    dob_T_ms: float = option(10.0, help="DOB estimation period T (ms).")
    l_t: float = option(2.0, help="Declared Lipschitz constant of d in time (units of d per s).")
    theta: float = option(2.0, help="Declared bound on ||d|| over the state set.")
    gamma_cap: float = option(0.5, help="DOB bound used before the observer has converged.")
    residual_lr: float = option(1e-3, help="Online residual learning rate.")
    residual_seed: int = option(0, help="Seed of the residual network.")
    v_max: float = option(1.5, help="Cruise speed of the goal-seeking policy (m/s).")

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise InvalidInputError(f"MethodConfig: unknown method {self.method!r}; known: {', '.join(METHODS)}")
        for name in ("robot_radius", "dob_a", "dob_T_ms", "residual_lr", "v_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"MethodConfig: {name} must be finite and > 0, got {v}")
        for name in ("l_t", "theta", "gamma_cap"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"MethodConfig: {name} must be finite and ≥ 0, got {v}")
        if not (0 <= self.model_error < 1):
            raise InvalidInputError(f"MethodConfig: model_error must be in [0, 1), got {self.model_error}")

    @property
    def uses_dob(self) -> bool:
        """Whether the method has a disturbance observer (as its safety preset says)."""
        return method_preset(self.method).use_dob

    @property
    def uses_residual(self) -> bool:
        """Whether the method learns a residual model (as its safety preset says)."""
        return method_preset(self.method).use_residual


@dataclass(frozen=True)
class WorldConfig:
    """The emulated car's world: wind and the plant's integration step."""

    wind_magnitude: float = option(0.5, help="Wind acceleration magnitude (m/s²).")
    wind_rate_rad_s: float = option(1.0, help="Angular rate of the wind direction (rad/s).")
    wind_phase_rad: float = option(0.0, help="Wind direction at t = 0 (rad).")

    def __post_init__(self) -> None:
        if not (math.isfinite(self.wind_magnitude) and self.wind_magnitude >= 0):
            raise InvalidInputError("WorldConfig: wind_magnitude must be finite and ≥ 0")
        if not (math.isfinite(self.wind_rate_rad_s) and math.isfinite(self.wind_phase_rad)):
            raise InvalidInputError("WorldConfig: wind rate and phase must be finite")


def nominal_model(cfg: MethodConfig) -> ControlAffineModel:
    """The method's nominal F1/10 model: steering limited to what the servo delivers, with model error."""
    base = F110Nominal(steer_max=SERVO_STEER_LIMIT)
    if cfg.model_error == 0:
        return base
    return ModelError(fraction=cfg.model_error, seed=cfg.model_error_seed).apply(base)


def build_method(cfg: MethodConfig, task: CommuteTask | None = None) -> Method:
    """The harness's parts for ``cfg.method``."""
    model = nominal_model(cfg)
    residual = (
        MLPResidual(model, ResidualConfig(lr=cfg.residual_lr, seed=cfg.residual_seed)) if cfg.uses_residual else None
    )
    observer = None
    if cfg.uses_dob:
        observer = DisturbanceObserver(
            model,
            a=cfg.dob_a,
            T=cfg.dob_T_ms / 1000.0,
            residual=residual,
            assumptions=DisturbanceAssumptions(l_t=cfg.l_t, theta=cfg.theta),
        )
    fcfg = method_preset(cfg.method, alphas=cfg.alphas, gamma_cap=cfg.gamma_cap)
    flt = CBFFilter(model, robot_radius=cfg.robot_radius, observer=observer, residual=residual, config=fcfg)
    task = task if task is not None else CommuteTask()
    return Method(
        policy=CommutePolicy(v_max=cfg.v_max),
        model=model,
        specs=arena.SPECS,
        observer=observer,
        residual=residual,
        safety_filter=flt,
        observation=task.observation,
        name=cfg.method,
    )


def build_plant(world: WorldConfig) -> Plant:
    """The emulated car's F1/10 plant (dynamic single-track with tyres) with wind."""
    wind = Wind(world.wind_magnitude, world.wind_rate_rad_s, world.wind_phase_rad)
    return F110Plant(wind=wind)


def period_ns_of(rate_hz: float) -> TimeNs:
    """Loop period for a rate."""
    return round(1e9 / rate_hz)
