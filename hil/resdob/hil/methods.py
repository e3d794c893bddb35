"""The paper's five methods assembled for the car, and the emulated world behind the bus.

:func:`build_method` turns a :class:`MethodConfig` into the injected parts of
the harness: the nominal model with model error and the goal-seeking policy
here, observer, residual and filter from :func:`resdob.methods.build_safety_layer`
(the builder training uses, with the same options). :func:`build_plant` makes
the emulator's F1/10 plant with wind. Both configs are written into every log,
so a replay rebuilds exactly the same parts (:func:`method_config_from_dict`
also reads the logs written before the options were shared).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from resdob.core import (
    ControlAffineModel,
    InvalidInputError,
    MethodName,
    Plant,
    TimeNs,
    config_from_dict,
    ns_to_seconds,
    option,
)
from resdob.dynamics import F110Nominal, F110Plant, ModelError, Wind
from resdob.hil.harness import Method
from resdob.hil.task import CommutePolicy, CommuteTask
from resdob.learning import ResidualConfig
from resdob.methods import (
    METHOD_HELP,
    RESIDUAL_HELP,
    SAFETY_HELP,
    SafetyLayer,
    SafetyOptions,
    build_safety_layer,
    default_residual_config,
    method_spec,
    stored_safety_options,
)
from resdob.sim import arena


def car_safety_options() -> SafetyOptions:
    """The car's safety options: the shared defaults (the deadlock escape on).

    A kinematic bicycle stopped by the CBF in front of the hazard has no steering
    authority (``θ̇ = k_ω·v·tan δ``); :mod:`resdob.safety.circulation` turns or
    backs out the QP's reference so it gets past (the constraints are unchanged).
    Logs recorded before the option existed store no ``circulation`` key and
    replay with it off, as they were driven (:func:`method_config_from_dict`).
    """
    return SafetyOptions()


@dataclass(frozen=True)
class MethodConfig:
    """One method on the car: the robot's own settings, and the safety options every command shares."""

    method: MethodName = option("res-dob-cbf", help=METHOD_HELP)
    robot_radius: float = option(0.2, help="Car footprint radius added to every obstacle and wall (m).")
    model_error: float = option(0.5, help="Relative error of the nominal model's identified parameters.")
    model_error_seed: int = option(0, help="Seed of the model-error signs.")
    v_max: float = option(1.5, help="Cruise speed of the goal-seeking policy (m/s).")
    safety: SafetyOptions = option(factory=car_safety_options, help=SAFETY_HELP)
    residual: ResidualConfig = option(factory=default_residual_config, help=RESIDUAL_HELP)

    def __post_init__(self) -> None:
        method_spec(self.method)
        for name in ("robot_radius", "v_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InvalidInputError(f"MethodConfig: {name} must be finite and > 0, got {v}")
        if not (0 <= self.model_error < 1):
            raise InvalidInputError(f"MethodConfig: model_error must be in [0, 1), got {self.model_error}")


_LEGACY_SAFETY = {
    "alphas": "alphas",
    "dob_a": "dob_a",
    "l_t": "dob_l_t",
    "theta": "dob_theta",
    "gamma_cap": "gamma_cap",
}
"""Old flat :class:`MethodConfig` key → :class:`~resdob.methods.SafetyOptions` field."""


def method_config_from_dict(data: dict[str, Any], period_ns: TimeNs) -> MethodConfig:
    """The :class:`MethodConfig` stored in a log, also from logs written before the options were shared.

    Those stored the safety options flat under the car's own names (``theta``,
    ``l_t``, the DOB period as ``dob_T_ms``, ``residual_lr``/``residual_seed``)
    and meant the car's former defaults for what they did not store: every
    state row estimated and learnt. They are mapped onto the shared options
    here, so old logs replay with exactly the parts they were recorded with.

    Args:
        data: The log's ``method_config``.
        period_ns: The logged control period (the DOB period was stored in ms).

    Raises:
        InvalidInputError: Unknown keys, or a DOB period that is not a whole number of control periods.
    """
    if "safety" in data or not any(k in data for k in ("dob_T_ms", "theta", "residual_lr")):
        if isinstance(data.get("safety"), dict):
            data = {**data, "safety": stored_safety_options(data["safety"])}
        return config_from_dict(MethodConfig, data)
    old = dict(data)
    safety: dict[str, Any] = {new: old.pop(name) for name, new in _LEGACY_SAFETY.items() if name in old}
    if "dob_T_ms" in old:
        steps = float(old.pop("dob_T_ms")) * 1e6 / period_ns
        if round(steps) < 1 or abs(steps - round(steps)) > 1e-9:
            raise InvalidInputError(f"log: DOB period is {steps:g} control periods, not a whole number")
        safety["dob_period_steps"] = round(steps)
    safety["dob_channels"] = list(range(F110Nominal.state_dim))
    residual = {k: old.pop(f"residual_{k}") for k in ("lr", "seed") if f"residual_{k}" in old}
    return config_from_dict(MethodConfig, {**old, "safety": stored_safety_options(safety), "residual": residual})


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
    """The method's nominal F1/10 model with model error; its limits are the car's (:mod:`resdob.dynamics.limits`)."""
    base = F110Nominal()
    if cfg.model_error == 0:
        return base
    return ModelError(fraction=cfg.model_error, seed=cfg.model_error_seed).apply(base)


def build_layer(cfg: MethodConfig, period_ns: TimeNs, model: ControlAffineModel | None = None) -> SafetyLayer:
    """Observer, residual and filter of ``cfg.method`` on the car, for a control loop of period ``period_ns``.

    ``model`` is the nominal model they believe (default :func:`nominal_model` of ``cfg``).
    """
    return build_safety_layer(
        cfg.method,
        model=model if model is not None else nominal_model(cfg),
        robot_radius=cfg.robot_radius,
        period_s=ns_to_seconds(period_ns),
        options=cfg.safety,
        residual=cfg.residual,
    )


def build_method(cfg: MethodConfig, period_ns: TimeNs, task: CommuteTask | None = None) -> Method:
    """The harness's parts for ``cfg.method`` at control period ``period_ns``."""
    model = nominal_model(cfg)
    layer = build_layer(cfg, period_ns, model)
    task = task if task is not None else CommuteTask()
    return Method(
        policy=CommutePolicy(v_max=cfg.v_max),
        model=model,
        specs=arena.SPECS,
        observer=layer.observer,
        residual=layer.residual,
        safety_filter=layer.filter,
        observation=task.observation,
        name=cfg.method,
        input_lag=layer.input_lag,
    )


def build_plant(world: WorldConfig) -> Plant:
    """The emulated car's F1/10 plant (dynamic single-track with tyres) with wind."""
    wind = Wind(world.wind_magnitude, world.wind_rate_rad_s, world.wind_phase_rad)
    return F110Plant(wind=wind)


def period_ns_of(rate_hz: float) -> TimeNs:
    """Loop period for a rate."""
    return round(1e9 / rate_hz)
