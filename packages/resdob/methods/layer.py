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

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from resdob.core import (
    METHOD_NAMES,
    BatchSafetyFilter,
    ControlAffineModel,
    DisturbanceObserver,
    InvalidInputError,
    MethodName,
    option,
)
from resdob.dynamics import CarNominal, F110Nominal, PointNominal
from resdob.estimation import DisturbanceAssumptions, InputLag, LaggedInputObserver, RowBoundObserver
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
class MeasuredClass:
    """The disturbance class measured for one robot's running system, with the lag in the model.

    Measured in closed loop (the dob-cbf filter, the paper's wind at 5 Hz, 50 %
    model error, four RL drivers, 2 seeds × 32 plants × 5 s) and × 1.25; see
    docs/VERIFICATION.md §1b, where ``verify dob-bound`` checks it on other seeds.
    Valid for the observer settings it was measured with: ``a = 1``, ``T`` = one
    control step, rows ``x, y, θ, v_x``.

    Attributes:
        input_lag_s: The actuators' lag per control channel, s.
        row_gamma: Bounds on ``|d̂_i − d_i|`` on rows ``x, y, θ, v_x``.
    """

    input_lag_s: tuple[float, ...]
    row_gamma: tuple[float, float, float, float]

    @property
    def gamma(self) -> float:
        """The Euclidean bound the rows imply (``‖γ_rows‖₂``)."""
        return math.hypot(*self.row_gamma)


MEASURED_CLASSES: dict[str, MeasuredClass] = {
    "point": MeasuredClass((0.05, 0.2), (0.02, 0.02, 0.83, 4.6)),
    "car": MeasuredClass((0.08,), (0.12, 0.11, 6.5, 11.9)),
    "f110": MeasuredClass((0.05, 0.2), (0.025, 0.045, 0.13, 3.8)),
}
""":class:`MeasuredClass` per robot (``SafetyOptions(disturbance_class="measured")``)."""

_MEASURED_SETTINGS = {"dob_a": 1.0, "dob_period_steps": 1, "dob_channels": (0, 1, 2, 3)}


def check_input_model(
    owner: str,
    input_lag_s: tuple[float, ...] | None,
    row_gamma: tuple[float, ...] | None,
    channels: tuple[int, ...],
    *,
    names: tuple[str, str] = ("dob_input_lag_s", "dob_row_gamma"),
) -> None:
    """Validate a lag (finite, > 0 per channel) and per-row bounds (finite, ≥ 0, one per estimated row).

    Shared by every settings class that carries them (the layer's options and the verifier's).

    Raises:
        InvalidInputError: Naming ``owner`` and the field.
    """
    if input_lag_s is not None and not (input_lag_s and all(math.isfinite(t) and t > 0 for t in input_lag_s)):
        raise InvalidInputError(f"{owner}: {names[0]} must be finite and > 0 per channel, got {input_lag_s}")
    if row_gamma is not None and (
        len(row_gamma) != len(channels) or not all(math.isfinite(g) and g >= 0 for g in row_gamma)
    ):
        raise InvalidInputError(
            f"{owner}: {names[1]} needs one finite value ≥ 0 per estimated row {tuple(channels)}, got {row_gamma}"
        )


def robot_of(model: ControlAffineModel) -> str:
    """``"point"``, ``"car"`` or ``"f110"`` for the three nominal models (error-perturbed copies included).

    Raises:
        InvalidInputError: Any other model (the measured class exists for these three only).
    """
    for robot, cls in (("point", PointNominal), ("car", CarNominal), ("f110", F110Nominal)):
        if isinstance(model, cls):
            return robot
    raise InvalidInputError(f"no measured disturbance class for {type(model).__name__} (point, car and f110 only)")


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
    dob_input_lag_s: tuple[float, ...] | None = option(
        None,
        help="the actuators' lag τ̂ per control channel, s (one value: all channels) in the observer's and the "
        "robust filter's model: the observer's input is the command through a first-order lag, so d does not "
        "jump when the command changes, and the QP row is written for the input at the end of the next "
        "period (resdob.estimation.input_lag; needs dob_period_steps = 1). None: the held command, as the paper",
    )
    dob_row_gamma: tuple[float, ...] | None = option(
        None,
        help="bounds γ_i on |d̂_i − d_i| per estimated row (one per dob_channels entry), once the observer has "
        "converged: the robust row then subtracts Σ_i |∂ψ/∂x_i|·γ_i instead of ‖∂ψ/∂x‖·γ (Hölder; "
        "resdob.estimation.RowBoundObserver). None: the Euclidean γ only",
    )
    disturbance_class: Literal["declared", "measured"] = option(
        "declared",
        help="declared: the paper's held command and γ from dob_theta and dob_l_t; measured: the robot's "
        "measured class (MEASURED_CLASSES: the actuators' lag in the model and per-row bounds that the "
        "audit checks, docs/VERIFICATION.md §1b); dob_input_lag_s, dob_row_gamma and dob_gamma override it",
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
        check_input_model("SafetyOptions", self.dob_input_lag_s, self.dob_row_gamma, self.dob_channels)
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
        if self.disturbance_class not in ("declared", "measured"):
            raise InvalidInputError(
                f"SafetyOptions: disturbance_class must be 'declared' or 'measured', got {self.disturbance_class!r}"
            )
        if self.disturbance_class == "measured" and self.dob_row_gamma is None:
            off = [k for k, v in _MEASURED_SETTINGS.items() if getattr(self, k) != v]
            if off:
                raise InvalidInputError(
                    f"SafetyOptions: the measured class holds for {_MEASURED_SETTINGS}; {', '.join(off)} differ "
                    "(measure the class for them and give dob_row_gamma)"
                )
        if self.dob_input_lag_s is not None and self.dob_period_steps != 1:
            raise InvalidInputError(
                "SafetyOptions: dob_input_lag_s needs dob_period_steps = 1 (the lag is tracked per control step)"
            )


def resolved_options(options: SafetyOptions, robot: str) -> SafetyOptions:
    """``options`` with a measured class written out for ``robot`` (explicit fields win); others unchanged.

    Raises:
        InvalidInputError: A measured class for an unknown robot.
    """
    if options.disturbance_class != "measured":
        return options
    mc = MEASURED_CLASSES.get(robot)
    if mc is None:
        raise InvalidInputError(f"no measured disturbance class for robot {robot!r}; known: {sorted(MEASURED_CLASSES)}")
    return dataclasses.replace(
        options,
        dob_input_lag_s=options.dob_input_lag_s if options.dob_input_lag_s is not None else mc.input_lag_s,
        dob_row_gamma=options.dob_row_gamma if options.dob_row_gamma is not None else mc.row_gamma,
        dob_gamma=options.dob_gamma if options.dob_gamma is not None else mc.gamma,
    )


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
        input_lag: The actuators' lag the observer and filter model (``None``: the held command);
            the residual then learns from the hold's mean of ``ū`` too (:meth:`InputLag.advance`).
    """

    filter: BatchSafetyFilter[SpecBatch] | None
    observer: DisturbanceObserver | None = None
    residual: MLPResidual | None = None
    dob_channels: tuple[int, ...] = ()
    input_lag: InputLag | None = None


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
    if s.disturbance_class == "measured" and spec.observer:
        s = resolved_options(s, robot_of(model))
    if not (math.isfinite(period_s) and period_s > 0):
        raise InvalidInputError(f"build_safety_layer: period_s must be finite and > 0, got {period_s}")
    if not spec.filter:
        return SafetyLayer(filter=None)
    n = model.state_dim
    if any(c >= n for c in s.dob_channels):
        raise InvalidInputError(f"SafetyOptions: dob_channels {s.dob_channels} outside the {n}-state model")
    res = build_residual(spec, model, residual or default_residual_config())
    observer: DisturbanceObserver | None = None
    lag = None
    if spec.observer:
        observer = PCObserver(
            model,
            a=s.dob_a,
            T=s.dob_period_steps * period_s,
            residual=res,
            assumptions=DisturbanceAssumptions(l_t=s.dob_l_t, theta=s.dob_theta, gamma=s.dob_gamma),
            mask=[i in s.dob_channels for i in range(n)],
        )
        if s.dob_row_gamma is not None:
            rows = np.zeros(n)
            rows[list(s.dob_channels)] = s.dob_row_gamma
            observer = RowBoundObserver(observer, rows)
        if s.dob_input_lag_s is not None:
            lag = InputLag(s.dob_input_lag_s, period_s)
            observer = LaggedInputObserver(observer, lag, model.control_dim)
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
        filter=flt,
        observer=observer,
        residual=res,
        dob_channels=tuple(s.dob_channels) if spec.observer else (),
        input_lag=lag,
    )
