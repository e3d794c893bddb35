"""The paper's five methods as named presets of one training loop.

A method only decides which uncertainty compensation the safety filter gets:

=============  ======  ===================  ==================
preset         filter  disturbance observer residual model
=============  ======  ===================  ==================
``ppo-lag``    no      no                   no
``cbf``        yes     no                   no (nominal model)
``dob-cbf``    yes     yes                  no
``res-cbf``    yes     no                   yes
``res-dob-cbf`` yes    yes (with residual)  yes
=============  ======  ===================  ==================

Everything else (PPO-Lagrangian, the cost limit, the environment and its
disturbances) is the same for all five, so their curves compare like for like.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from resdob.core import (
    ControlAffineModel,
    DisturbanceObserver,
    InvalidInputError,
    ResidualModel,
    SafetyFilter,
    option,
)

MethodName = Literal["ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf"]
METHOD_NAMES: tuple[str, ...] = ("ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf")


@dataclass(frozen=True)
class MethodSpec:
    """Which parts of the safety layer a method uses.

    Attributes:
        name: Preset name.
        filter: Whether actions go through a CBF-QP safety filter.
        observer: Whether a disturbance observer feeds ``d̂`` and its bound ``γ`` to the filter.
        residual: Whether a residual model is learnt online and used by the filter (and observer).
        description: One line for ``--help`` and the docs.
    """

    name: str
    filter: bool
    observer: bool
    residual: bool
    description: str


_DESCRIPTIONS = {
    "ppo-lag": "PPO-Lagrangian without a safety filter",
    "cbf": "CBF-QP filter on the nominal model only",
    "dob-cbf": "robust CBF with a disturbance observer (Cheng et al.)",
    "res-cbf": "CBF on nominal + online residual model",
    "res-dob-cbf": "robust CBF with residual model and disturbance observer (the paper)",
}


def _spec(name: str) -> MethodSpec:
    # Which parts a method uses is decided once, by its safety-filter preset.
    from resdob.safety import method_preset

    cfg = method_preset(name)
    return MethodSpec(
        name, cfg.use_cbf, cfg.use_cbf and cfg.use_dob, cfg.use_cbf and cfg.use_residual, _DESCRIPTIONS[name]
    )


METHODS: dict[str, MethodSpec] = {name: _spec(name) for name in METHOD_NAMES}


def method_spec(name: str) -> MethodSpec:
    """The preset called ``name``.

    Raises:
        InvalidInputError: Unknown name.
    """
    try:
        return METHODS[name]
    except KeyError:
        raise InvalidInputError(f"unknown method {name!r}; known: {', '.join(METHOD_NAMES)}") from None


@dataclass(frozen=True)
class SafetySettings:
    """The safety layer's gains and what is declared about the disturbance (same for all methods)."""

    alphas: tuple[float, ...] = option((3.0, 3.0), help="HOCBF class-K gains α_1…α_m, 1/s (the last repeats)")
    dob_a: float = option(1.0, help="disturbance-observer gain a, 1/s")
    dob_period_steps: int = option(1, help="observer period T in environment steps")
    dob_channels: tuple[int, ...] = option(
        (0, 1, 2, 3),
        help="state rows the observer estimates; the others (v_y, ω: unused by the kinematic models) are held at 0",
    )
    dob_l_t: float = option(2.0, help="declared Lipschitz constant of d in time (units of d per s), for γ")
    dob_theta: float = option(5.0, help="declared bound on ‖d‖ over the estimated rows, for γ")
    gamma_cap: float = option(0.5, help="γ used while the observer has not converged (first period of an episode)")
    solver: Literal["auto", "osqp", "exact"] = option("auto", help="safety-filter QP solver")

    def __post_init__(self) -> None:
        if not self.alphas or not all(math.isfinite(a) and a > 0 for a in self.alphas):
            raise InvalidInputError(f"SafetySettings: alphas must be finite and > 0, got {self.alphas}")
        if not (math.isfinite(self.dob_a) and self.dob_a > 0) or self.dob_period_steps < 1:
            raise InvalidInputError("SafetySettings: need dob_a > 0 and dob_period_steps ≥ 1")
        if not self.dob_channels or any(c < 0 for c in self.dob_channels):
            raise InvalidInputError(f"SafetySettings: dob_channels must be state indices, got {self.dob_channels}")
        for name in ("dob_l_t", "dob_theta", "gamma_cap"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"SafetySettings: {name} must be finite and ≥ 0, got {v}")


@dataclass
class SafetyLayer:
    """The safety layer of a vector of envs (``None`` where the method has no such part).

    Attributes:
        filter: A :class:`~resdob.core.SafetyFilter`; one with ``filter_batch`` is called once per vector step.
        observer: A batched disturbance observer (``reset(t, X)`` with ``X`` of shape ``(N, n)``).
        dob_channels: The rows the observer estimates (for the DOB-error metric).
    """

    filter: SafetyFilter | None
    observer: DisturbanceObserver | None
    dob_channels: tuple[int, ...] = ()


def build_safety_layer(
    spec: MethodSpec,
    *,
    model: ControlAffineModel,
    robot_radius: float,
    dt_s: float,
    residual: ResidualModel | None,
    settings: SafetySettings | None = None,
) -> SafetyLayer:
    """Build the filter and observer of method ``spec`` (shared by all envs of a pool).

    Args:
        spec: The method.
        model: The nominal model the filter and observer believe (with its error).
        robot_radius: Robot disc radius added to every safety set, m.
        dt_s: Environment step, s.
        residual: The shared online residual model (used only by ``res-*`` methods; the
            observer's predictor includes it too, as in the paper's state predictor).
        settings: Gains and declared disturbance constants.
    """
    s = settings or SafetySettings()
    if not spec.filter:
        return SafetyLayer(filter=None, observer=None)
    from resdob.estimation import DisturbanceAssumptions
    from resdob.estimation import DisturbanceObserver as DOB
    from resdob.safety import CBFFilter, method_preset

    n = model.state_dim
    if any(c >= n for c in s.dob_channels):
        raise InvalidInputError(f"SafetySettings: dob_channels {s.dob_channels} outside the {n}-state model")
    res = residual if spec.residual else None
    observer = None
    if spec.observer:
        mask = [i in s.dob_channels for i in range(n)]
        observer = DOB(
            model,
            a=s.dob_a,
            T=s.dob_period_steps * dt_s,
            residual=res,
            assumptions=DisturbanceAssumptions(l_t=s.dob_l_t, theta=s.dob_theta),
            mask=mask,
        )
    fcfg = method_preset(spec.name, alphas=s.alphas, gamma_cap=s.gamma_cap)
    flt = CBFFilter(
        model,
        robot_radius=robot_radius,
        observer=observer,
        residual=res,
        robust=spec.observer,
        solver=s.solver,
        config=fcfg,
    )
    return SafetyLayer(filter=flt, observer=observer, dob_channels=tuple(s.dob_channels) if spec.observer else ())
