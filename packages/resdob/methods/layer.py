"""Which parts each method uses, the safety layer's options, and its builder.

=============  ======  ===================  ==================
method         filter  disturbance observer residual model
=============  ======  ===================  ==================
``ppo-lag``    no      no                   no
``cbf``        yes     no                   no (nominal model)
``dob-cbf``    yes     yes                  no
``res-cbf``    yes     no                   yes
``res-dob-cbf`` yes    yes (with residual)  yes
=============  ======  ===================  ==================

Which parts a method uses is decided by its filter preset
(:func:`resdob.safety.method_preset`); :class:`MethodSpec` only reads it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from resdob.core import (
    METHOD_NAMES,
    BatchSafetyFilter,
    ControlAffineModel,
    DisturbanceObserver,
    InvalidInputError,
    MethodName,
    option,
)
from resdob.estimation import DisturbanceAssumptions
from resdob.estimation import DisturbanceObserver as PCObserver
from resdob.learning import MLPResidual, ResidualConfig
from resdob.safety import CBFFilter, CirculationConfig, SpecBatch, method_preset


@dataclass(frozen=True)
class MethodSpec:
    """Which parts of the safety layer a method uses.

    Attributes:
        name: The method.
        filter: Whether actions go through a CBF-QP safety filter.
        observer: Whether a disturbance observer feeds ``d̂`` and its bound ``γ`` to the filter.
        residual: Whether a residual model is learnt online and used by the filter (and observer).
        description: One line for ``--help`` and the docs.
    """

    name: MethodName
    filter: bool
    observer: bool
    residual: bool
    description: str


_DESCRIPTIONS: dict[MethodName, str] = {
    "ppo-lag": "PPO-Lagrangian without a safety filter",
    "cbf": "CBF-QP filter on the nominal model only",
    "dob-cbf": "robust CBF with a disturbance observer (Cheng et al.)",
    "res-cbf": "CBF on nominal + online residual model",
    "res-dob-cbf": "robust CBF with residual model and disturbance observer (the paper)",
}


def _spec(name: MethodName) -> MethodSpec:
    cfg = method_preset(name)
    return MethodSpec(
        name, cfg.use_cbf, cfg.use_cbf and cfg.use_dob, cfg.use_cbf and cfg.use_residual, _DESCRIPTIONS[name]
    )


METHOD_HELP = "one of the paper's five methods"
"""``--help`` of the ``method`` option (``train`` and ``hil run``)."""
SAFETY_PREFIX = "safety-"
"""Flag prefix of the :class:`SafetyOptions` on every command (``--safety-dob-theta``): the
name of the ``safety`` field that ``TrainConfig`` and the car's ``MethodConfig`` nest them under."""
SAFETY_HELP = "safety-layer gains and declared disturbance"
"""``--help`` of the nested :class:`SafetyOptions` (flags ``--safety-*``)."""
RESIDUAL_HELP = (
    "residual model settings (default: learn the x, y, θ, v_x rows the kinematic models use, "
    "from θ, v_x, v_y, ω — not from the position)"
)
"""``--help`` of the nested residual settings (flags ``--residual-*``)."""

METHODS: dict[MethodName, MethodSpec] = {name: _spec(name) for name in METHOD_NAMES}
"""Every method's :class:`MethodSpec`, in the paper's order."""


def method_spec(name: str) -> MethodSpec:
    """The method called ``name``.

    Raises:
        InvalidInputError: Unknown name.
    """
    for known, spec in METHODS.items():
        if known == name:
            return spec
    raise InvalidInputError(f"unknown method {name!r}; known: {', '.join(METHOD_NAMES)}")


def default_residual_config() -> ResidualConfig:
    """The residual model's default settings, for the sims and the car alike.

    It learns the ``x, y, θ, v_x`` rows the kinematic nominal models use, from
    ``θ, v_x, v_y, ω`` — not from the position, which carries no model error.
    """
    return ResidualConfig(rows=(0, 1, 2, 3), inputs=(2, 3, 4, 5))


@dataclass(frozen=True)
class SafetyOptions:
    """The safety layer's gains and what is declared about the disturbance: the same for
    every method, robot and command (``train``, ``eval``, ``hil run``, ``verify``)."""

    alphas: tuple[float, ...] = option((3.0, 3.0), help="HOCBF class-K gains α_1…α_m, 1/s (the last repeats)")
    dob_a: float = option(1.0, help="disturbance-observer gain a, 1/s")
    dob_period_steps: int = option(1, help="observer period T in control steps (environment steps on the sims)")
    dob_channels: tuple[int, ...] = option(
        (0, 1, 2, 3),
        help="state rows the observer estimates; the others (v_y, ω: unused by the kinematic models) are held at 0",
    )
    dob_l_t: float = option(2.0, help="declared Lipschitz constant of d in time (units of d per s), for γ")
    dob_theta: float = option(5.0, help="declared bound on ‖d‖ over the estimated rows, for γ")
    dob_gamma: float | None = option(
        None,
        help="the γ the filter subtracts once the observer has converged, instead of γ(T) from dob_theta and "
        "dob_l_t; e.g. the held-input class's γ that `resdob verify dob-bound` reports per robot (None: γ(T))",
    )
    gamma_cap: float = option(0.5, help="γ used while the observer has not converged (first period of an episode)")
    solver: Literal["auto", "osqp", "exact"] = option("auto", help="safety-filter QP solver")
    circulation: bool = option(
        True,
        help="deadlock escape: the QP's reference turns towards the edge of a circle's collision cone "
        "(robots that turn in place) or turns clear and backs out (car-like robots); "
        "resdob.safety.circulation, the constraints are unchanged",
    )
    circulation_walls: bool = option(
        True,
        help="car-like robots: the deadlock escape covers walls and corners too (off: circles only, as "
        "recorded before 22 Dec 2026)",
    )

    def __post_init__(self) -> None:
        if not self.alphas or not all(math.isfinite(a) and a > 0 for a in self.alphas):
            raise InvalidInputError(f"SafetyOptions: alphas must be finite and > 0, got {self.alphas}")
        if not (math.isfinite(self.dob_a) and self.dob_a > 0) or self.dob_period_steps < 1:
            raise InvalidInputError("SafetyOptions: need dob_a > 0 and dob_period_steps ≥ 1")
        if not self.dob_channels or any(c < 0 for c in self.dob_channels):
            raise InvalidInputError(f"SafetyOptions: dob_channels must be state indices, got {self.dob_channels}")
        for name in ("dob_l_t", "dob_theta", "gamma_cap"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidInputError(f"SafetyOptions: {name} must be finite and ≥ 0, got {v}")
        if self.dob_gamma is not None and not (math.isfinite(self.dob_gamma) and self.dob_gamma >= 0):
            raise InvalidInputError(f"SafetyOptions: dob_gamma must be finite and ≥ 0, got {self.dob_gamma}")


def stored_safety_options(safety: dict[str, Any]) -> dict[str, Any]:
    """Safety options read back from a run or a log, with what they ran with filled in.

    ``circulation`` did not exist (and was off) before the deadlock escape, and
    ``circulation_walls`` (the escape at walls) not before 22 Dec 2026; both
    default to on now, so a stored dict without a key must replay with it off.
    """
    return {"circulation": False, "circulation_walls": False, **safety}


@dataclass
class SafetyLayer:
    """A method's safety layer (``None`` where the method has no such part).

    Attributes:
        filter: The batched CBF filter (one call per vector step, or ``filter`` per step on the car).
        observer: The disturbance observer; batched when reset with states of shape ``(N, n)``.
        residual: The online residual model shared by observer and filter.
        dob_channels: The rows the observer estimates (for the DOB-error metric).
    """

    filter: BatchSafetyFilter[SpecBatch] | None
    observer: DisturbanceObserver | None = None
    residual: MLPResidual | None = None
    dob_channels: tuple[int, ...] = ()


def build_residual(spec: MethodSpec, model: ControlAffineModel, config: ResidualConfig) -> MLPResidual | None:
    """The method's online residual model of ``model`` (``None`` for methods without one)."""
    return MLPResidual(model, config) if spec.residual else None


def build_safety_layer(
    method: MethodName | MethodSpec,
    *,
    model: ControlAffineModel,
    robot_radius: float,
    period_s: float,
    options: SafetyOptions | None = None,
    residual: ResidualConfig | None = None,
) -> SafetyLayer:
    """Build the observer, residual model and filter of ``method``.

    Args:
        method: The method (name or spec).
        model: The nominal model the filter and observer believe (with its error).
        robot_radius: Robot disc radius added to every safety set, m.
        period_s: The control period (one environment step on the sims, one loop
            period on the car), s; the observer's period is ``options.dob_period_steps`` of them.
        options: Gains and declared disturbance constants (default :class:`SafetyOptions`).
        residual: Residual settings for methods that learn one (default
            :func:`default_residual_config`); the observer's predictor uses the
            residual too, as in the paper's state predictor.

    Raises:
        InvalidInputError: Unknown method, a non-positive period, or observer rows outside the model.
    """
    spec = method if isinstance(method, MethodSpec) else method_spec(method)
    s = options or SafetyOptions()
    if not (math.isfinite(period_s) and period_s > 0):
        raise InvalidInputError(f"build_safety_layer: period_s must be finite and > 0, got {period_s}")
    if not spec.filter:
        return SafetyLayer(filter=None)
    n = model.state_dim
    if any(c >= n for c in s.dob_channels):
        raise InvalidInputError(f"SafetyOptions: dob_channels {s.dob_channels} outside the {n}-state model")
    res = build_residual(spec, model, residual or default_residual_config())
    observer = None
    if spec.observer:
        observer = PCObserver(
            model,
            a=s.dob_a,
            T=s.dob_period_steps * period_s,
            residual=res,
            assumptions=DisturbanceAssumptions(l_t=s.dob_l_t, theta=s.dob_theta, gamma=s.dob_gamma),
            mask=[i in s.dob_channels for i in range(n)],
        )
    flt = CBFFilter(
        model,
        robot_radius=robot_radius,
        observer=observer,
        residual=res,
        robust=spec.observer,
        solver=s.solver,
        config=method_preset(
            spec.name,
            alphas=s.alphas,
            gamma_cap=s.gamma_cap,
            circulation=CirculationConfig(walls=s.circulation_walls) if s.circulation else None,
        ),
    )
    return SafetyLayer(
        filter=flt, observer=observer, residual=res, dob_channels=tuple(s.dob_channels) if spec.observer else ()
    )
