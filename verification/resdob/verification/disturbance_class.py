"""The disturbance class of the running system, derived from the plant, the model error and the wind.

:func:`derive_disturbance_class` gives the :class:`resdob.estimation.HeldInputClass`
of one robot and method preset, and from it the filter's ``γ``:

* the jump ``J`` at command changes analytically, from the model the filter
  believes (with its model error, and the residual for ``res-*`` presets)
  over the control box and the speed envelope (:func:`resdob.estimation.input_jump_bound`);
* the continuous part's size ``θ`` and its lag error ``Λ`` by measurement:
  batches of the ``resdob.dynamics`` plants with the wind, run by drivers that
  switch the command as hard as the box allows (random vertices, full flips
  every step, random commands, 0.2 s segments), each multiplied by a stated
  margin.

:func:`closed_loop_errors` runs the filter in closed loop with such a ``γ`` and
reports ``‖d̂ − d‖`` at both ends of every hold, against which the class is
checked (the tests and ``verify``'s plant audit).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from resdob.core import DisturbanceEstimate, InvalidInputError, ResidualModel, option
from resdob.methods import check_input_model

__all__ = [
    "DRIVERS",
    "ClassSettings",
    "ClosedLoopErrors",
    "DerivedClass",
    "InputModelErrors",
    "closed_loop_errors",
    "derive_disturbance_class",
    "input_model_errors",
    "paper_model",
    "paper_winds",
]

DRIVERS = ("vertex", "flip", "uniform", "segments")
"""Command drivers: a random box vertex per step, lo/hi flipped every step, uniform per step, 0.2 s segments."""

DEFAULT_GAMMA = 2.0 * (2.0 * 2.0 * 0.02 + (1.0 - math.exp(-0.02)) * 5.0)
"""The γ the app's default settings give (θ = 5, l_t = 2, a = 1, T = 20 ms, 4 rows): √4·(2ηT + (1 − e^{−aT})θ)."""

PAPER_WIND = {"point": 0.25, "car": 2.5, "f110": 1.0}
"""Wind magnitude per robot (m/s²): the paper's for Point and Car, the falsifier's 1.0 for the F1/10."""


@dataclass(frozen=True)
class ClassSettings:
    """What the class is derived for (defaults: the app's dob-cbf settings with the paper's disturbances)."""

    dob_a: float = option(1.0, help="observer gain a (1/s)")
    dob_channels: tuple[int, ...] = option((0, 1, 2, 3), help="state rows the observer estimates")
    dt_s: float = option(0.02, help="control period = observer period T (s)")
    model_error: float = option(0.5, help="relative error of the filter's model parameters (the paper's 50 %)")
    model_error_seed: int = option(0, help="seed of the error's signs (the sim's default)")
    wind_rate_rad_s: float = option(2 * math.pi * 5, help="wind direction rate (the paper's 5 Hz)")
    margin: float = option(1.25, help="factor on the measured θ and Λ")
    input_lag_s: tuple[float, ...] | None = option(
        None,
        help="actuator lag τ̂ per control channel in the observer's and filter's model (closed_loop_errors); "
        "None: the held command",
    )
    row_gamma: tuple[float, ...] | None = option(
        None,
        help="per-row bounds γ_i on the estimated rows the filter subtracts row by row (closed_loop_errors); "
        "None: the Euclidean γ only",
    )
    envs: int = option(64, help="plants per measurement batch")
    steps: int = option(250, help="control steps per measurement run")
    seed: int = option(0, help="seed of the drivers and wind phases")

    def __post_init__(self) -> None:
        if not (self.dob_a > 0 and self.dt_s > 0 and self.margin >= 1.0):
            raise InvalidInputError("ClassSettings: need dob_a > 0, dt_s > 0 and margin ≥ 1")
        if not 0.0 <= self.model_error < 1.0 or not self.dob_channels:
            raise InvalidInputError("ClassSettings: model_error in [0, 1) and at least one channel")
        if self.envs < 4 or self.steps < 10:
            raise InvalidInputError("ClassSettings: need envs ≥ 4 and steps ≥ 10")
        check_input_model(
            "ClassSettings", self.input_lag_s, self.row_gamma, self.dob_channels, names=("input_lag_s", "row_gamma")
        )


@dataclass(frozen=True)
class DerivedClass:
    """A derived class, its ``γ``, and what it was derived from."""

    robot: str
    preset: str
    cls: Any  # resdob.estimation.HeldInputClass
    gamma: float
    measured: dict[str, float]
    assumptions: tuple[str, ...] = field(default=())


def paper_model(robot: str, s: ClassSettings) -> Any:
    """The nominal model the filter believes: the identified one with the configured model error."""
    from resdob.dynamics import CarNominal, F110Nominal, ModelError, PointNominal

    base = {"point": PointNominal, "car": CarNominal, "f110": F110Nominal}[robot]()
    return ModelError(s.model_error, s.model_error_seed).apply(base) if s.model_error > 0 else base


def paper_winds(robot: str, n: int, s: ClassSettings, seed: int) -> list[Any]:
    """``n`` winds of the robot's magnitude at the configured rate, random phases."""
    from resdob.dynamics import Wind

    phases = np.random.default_rng(seed).uniform(0.0, 2 * math.pi, n)
    return [Wind(PAPER_WIND[robot], s.wind_rate_rad_s, float(p)) for p in phases]


def _driver(name: str, lo: np.ndarray, hi: np.ndarray, rng: np.random.Generator) -> Callable[[int, int], np.ndarray]:
    m = lo.shape[0]
    held: dict[str, np.ndarray] = {}

    def step(k: int, n: int) -> np.ndarray:
        if name == "vertex":
            return np.where(rng.random((n, m)) < 0.5, lo, hi)
        if name == "flip":
            return np.broadcast_to(lo if k % 2 else hi, (n, m)).copy()
        if name == "uniform":
            return rng.uniform(lo, hi, (n, m))
        if k % 10 == 0 or "u" not in held:
            held["u"] = rng.uniform(lo, hi, (n, m))
        return held["u"]

    if name not in DRIVERS:
        raise InvalidInputError(f"unknown driver {name!r}; known: {DRIVERS}")
    return step


def _observer(model: Any, s: ClassSettings, residual: ResidualModel | None) -> Any:
    from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver

    mask = [i in s.dob_channels for i in range(model.state_dim)]
    # the observer's own bound is not used here (γ comes from the class); its constants only gate convergence
    return DisturbanceObserver(
        model, a=s.dob_a, T=s.dt_s, residual=residual, assumptions=DisturbanceAssumptions(l_t=0.0, theta=0.0), mask=mask
    )


def _start(
    robot: str, model: Any, s: ClassSettings, residual: ResidualModel | None, envs: int, seed: int, heading: float
) -> tuple[np.random.Generator, Any, Any]:
    """``envs`` plants at rest, headings uniform in ``±heading``, the paper's wind, and an observer on them."""
    from resdob.dynamics import BatchPlant

    rng = np.random.default_rng(seed)
    plant = BatchPlant(robot, envs, wind=paper_winds(robot, envs, s, seed))
    x0 = np.zeros((envs, 6))
    x0[:, 2] = rng.uniform(-heading, heading, envs)
    plant.reset(x0)
    obs = _observer(model, s, residual)
    obs.reset(0, plant.state)
    return rng, plant, obs


def _believed(model: Any, residual: ResidualModel | None, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    from resdob.core import xdot

    out = np.asarray(xdot(model, x, u), dtype=np.float64)
    if residual is not None:
        out = out + np.asarray(residual.delta_f(x)) + np.einsum("bij,bj->bi", np.asarray(residual.delta_g(x)), u)
    return out


def _measure(
    robot: str, model: Any, residual: ResidualModel | None, s: ClassSettings, driver: str, seed: int
) -> dict[str, float]:
    """θ (max ‖d_s‖), Λ (max ‖d̄ − d_s(t)‖ over the next hold, both ends) and the speed range of one run.

    With a residual also the jump over the visited states (``Δg`` is a network: no vertex argument).
    """
    from resdob.estimation import input_jump_bound

    n = s.envs
    rng, plant, obs = _start(robot, model, s, residual, n, seed, math.pi)
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    drive = _driver(driver, lo, hi, rng)
    rows = list(s.dob_channels)
    dt_ns = round(s.dt_s * 1e9)
    ebar = math.exp(s.dob_a * s.dt_s)
    u_prev = np.zeros((n, model.control_dim))
    theta = lag = 0.0
    v_lo, v_hi = math.inf, -math.inf
    visited: list[np.ndarray] = []
    for k in range(s.steps):
        u = drive(k, n)
        x = plant.state
        d_s0 = plant.state_derivative(u) - _believed(model, residual, x, u_prev)
        x1 = plant.step(u, dt_ns)
        d_s1_prev = plant.state_derivative(u) - _believed(model, residual, x1, u_prev)
        if k >= 2:
            dbar = np.asarray(obs.estimate.d_hat)[:, rows] * ebar
            for d_s in (d_s0, d_s1_prev):
                lag = max(lag, float(np.max(np.linalg.norm(dbar - d_s[:, rows], axis=1))))
            theta = max(theta, float(np.max(np.linalg.norm(d_s0[:, rows], axis=1))))
        v_lo, v_hi = min(v_lo, float(x1[:, 3].min())), max(v_hi, float(x1[:, 3].max()))
        obs.update((k + 1) * dt_ns, x1, u)
        u_prev = u
        if residual is not None and k % 5 == 0:
            visited.append(x1.copy())
    out = {"theta": theta, "lag": lag, "v_min": v_lo, "v_max": v_hi}
    if residual is not None:
        out["jump"] = input_jump_bound(model, s.dob_channels, np.concatenate(visited), residual)
    return out


def derive_disturbance_class(
    robot: str, preset: str = "dob-cbf", settings: ClassSettings | None = None, residual: ResidualModel | None = None
) -> DerivedClass:
    """The class and ``γ`` of ``robot`` under ``preset`` (``dob-cbf`` or ``res-dob-cbf``).

    ``res-dob-cbf`` needs the residual the observer's predictor uses; its ``Δg``
    enters the jump, which is then a maximum over the measured states' envelope
    vertices (not analytic: ``Δg`` is a network).
    """
    from resdob.estimation import HeldInputClass, input_jump_bound

    s = settings or ClassSettings()
    if preset not in ("dob-cbf", "res-dob-cbf"):
        raise InvalidInputError(f"derive_disturbance_class: preset must be dob-cbf or res-dob-cbf, got {preset!r}")
    if (preset == "res-dob-cbf") != (residual is not None):
        raise InvalidInputError("derive_disturbance_class: res-dob-cbf needs a residual, dob-cbf takes none")
    model = paper_model(robot, s)
    runs = [_measure(robot, model, residual, s, d, s.seed + 17 * i) for i, d in enumerate(DRIVERS)]
    theta = max(r["theta"] for r in runs)
    lag = max(r["lag"] for r in runs)
    v_lo, v_hi = min(r["v_min"] for r in runs), max(r["v_max"] for r in runs)
    # the speed envelope with the same margin on each side; ĝ is affine in v_x, so its ends suffice
    v_env = (v_lo - (s.margin - 1) * abs(v_lo), v_hi + (s.margin - 1) * abs(v_hi))
    corners = np.zeros((2, 6))
    corners[:, 3] = v_env
    jump = input_jump_bound(model, s.dob_channels, corners, residual)
    if residual is not None:
        jump = s.margin * max(jump, *(r["jump"] for r in runs))
    cls = HeldInputClass(theta=s.margin * theta, lag=s.margin * lag, jump=jump)
    gamma = cls.gamma(s.dob_a, s.dt_s)
    return DerivedClass(
        robot=robot,
        preset=preset,
        cls=cls,
        gamma=gamma,
        measured={"theta": theta, "lag": lag, "v_min": v_lo, "v_max": v_hi, "jump": jump},
        assumptions=(
            f"filter's model: the identified {robot} nominal with {s.model_error:.0%} parameter error "
            f"(seed {s.model_error_seed}){' plus the residual' if residual is not None else ''}",
            f"wind {PAPER_WIND[robot]} m/s² turning at {s.wind_rate_rad_s:.3g} rad/s, random phases",
            f"observer a = {s.dob_a}, T = control period {s.dt_s:g} s, rows {tuple(s.dob_channels)}",
            f"θ, Λ measured over drivers {DRIVERS} ({s.envs} plants × {s.steps} steps each) × margin {s.margin}",
            f"J analytic over the control box and v_x ∈ [{v_env[0]:.3g}, {v_env[1]:.3g}] m/s"
            + (" and, for Δg, measured over the visited states × the margin" if residual is not None else ""),
        ),
    )


@dataclass(frozen=True)
class ClosedLoopErrors:
    """``‖d̂ − d‖`` on the estimated rows at both ends of every hold after the first period, ``(steps − 2, N)``."""

    errors: np.ndarray
    interventions: float
    min_barrier: float
    max_speed: float
    d_hat_heading_speed: float = 0.0
    """max ‖d̂‖ on the heading and speed rows (θ̂ of the SOS claims)."""
    d_hat_position: float = 0.0
    """max ‖d̂‖ on the position rows (θ̂_p)."""
    layer_speed_min: float = math.inf
    """smallest ``v_x`` while a barrier is within the boundary layer ``h ≤ 0.2 m``."""
    rows_max: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """max ``|d̂_i − d_i|`` per estimated row (the per-row bounds' claim)."""


def closed_loop_errors(
    robot: str,
    gamma: float = DEFAULT_GAMMA,
    *,
    preset: str = "dob-cbf",
    settings: ClassSettings | None = None,
    residual: ResidualModel | None = None,
    driver: str = "vertex",
    steps: int = 300,
    envs: int = 32,
    seed: int = 1,
    alphas: tuple[float, float] = (3.0, 3.0),
) -> ClosedLoopErrors:
    """Run ``envs`` robots through the ``preset`` filter using ``γ`` and measure the observer's error.

    ``γ`` is what the filter subtracts (default: the app's declared one, 0.358);
    the errors returned are checked against a class's ``γ`` by the caller.

    Each robot starts 0.15–0.6 m from a disc obstacle, heading at it, so the
    filter intervenes and the boundary layer is reached; the RL command comes from ``driver``. ``d`` at a time in a hold
    is ``ẋ − F − G·u`` with the command held then (so the jump counts), or, with ``settings.input_lag_s``,
    ``ẋ − F − G·ū`` with ``ū`` the lagged command the observer and filter then model
    (:class:`resdob.estimation.LaggedInputObserver`).
    """
    from resdob.core import Circle
    from resdob.safety import CBFFilter, method_preset, pack_specs
    from resdob.verification.falsify import robot_radius

    s = settings or ClassSettings()
    model = paper_model(robot, s)
    rng, plant, obs = _start(robot, model, s, residual, envs, seed, 0.5)
    radius = 0.8 if robot == "f110" else 0.2
    centres = rng.uniform(0.15, 0.6, envs) + radius + robot_radius(robot)
    specs = pack_specs([[Circle((float(c), 0.0), radius)] for c in centres])
    flt = CBFFilter(
        model,
        robot_radius=robot_radius(robot),
        residual=residual,
        robust=True,
        config=method_preset(preset, alphas=alphas, gamma_cap=gamma),
    )
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    drive = _driver(driver, lo, hi, rng)
    rows = list(s.dob_channels)
    dt_ns = round(s.dt_s * 1e9)
    out, changed, min_h, v_max = [], 0, math.inf, 0.0
    rows_max = np.zeros(len(rows))
    row_bound = None
    if s.row_gamma is not None:
        row_bound = np.zeros(model.state_dim)
        row_bound[rows] = s.row_gamma
    dh_hs = dh_p = 0.0
    layer_v = math.inf
    lagged = s.input_lag_s is not None
    if lagged:
        from resdob.estimation import InputLag, LaggedInputObserver

        assert s.input_lag_s is not None
        obs = LaggedInputObserver(obs, InputLag(s.input_lag_s, s.dt_s), model.control_dim)
        obs.reset(0, plant.state)
    for k in range(steps):
        x = plant.state
        est = obs.estimate
        d_hat = np.asarray(est.d_hat, dtype=np.float64)
        estimate = DisturbanceEstimate(
            t_ns=k * dt_ns,
            d_hat=d_hat,
            bound=np.full(envs, gamma),
            input_state=est.input_state,
            input_gain=est.input_gain,
            row_bound=row_bound,
        )
        res = flt.filter_batch(x, drive(k, envs), specs, estimate)
        u = res.u
        changed += int(np.count_nonzero(np.any(np.abs(u - res.u_nominal) > 1e-6, axis=1)))
        min_h = min(min_h, float(np.min(res.barriers)))
        in_layer = np.min(res.barriers, axis=1) <= 0.2
        if k >= 2 and np.any(in_layer):
            layer_v = min(layer_v, float(np.min(x[in_layer, 3])))
        if k >= 2:
            dh_hs = max(dh_hs, float(np.max(np.linalg.norm(d_hat[:, 2:4], axis=1))))
            dh_p = max(dh_p, float(np.max(np.linalg.norm(d_hat[:, 0:2], axis=1))))
        u_start = u_stop = u
        if lagged:  # the model's input: ū now, and where the lag takes it by the end of the hold
            u_start = np.asarray(est.input_state, dtype=np.float64)
            u_stop = u_start + np.asarray(est.input_gain) * (u - u_start)
        d0 = plant.state_derivative(u) - _believed(model, residual, x, u_start)
        x1 = plant.step(u, dt_ns)
        v_max = max(v_max, float(np.max(np.abs(x1[:, 3]))))
        d1 = plant.state_derivative(u) - _believed(model, residual, x1, u_stop)
        if k >= 2:
            e = [np.linalg.norm(d_hat[:, rows] - d[:, rows], axis=1) for d in (d0, d1)]
            out.append(np.maximum(e[0], e[1]))
            for d in (d0, d1):
                rows_max = np.maximum(rows_max, np.abs(d_hat[:, rows] - d[:, rows]).max(axis=0))
        obs.update((k + 1) * dt_ns, x1, u)
    return ClosedLoopErrors(np.asarray(out), changed / (steps * envs), min_h, v_max, dh_hs, dh_p, layer_v, rows_max)


@dataclass(frozen=True)
class InputModelErrors:
    """``|d̂ − d|`` of the observer when the model's input is the command through a first-order lag."""

    tau_s: float
    rows_max: np.ndarray
    """max per estimated row, over both ends of every hold after the first periods."""
    norm_max: float
    norm_p99: float


def input_model_errors(
    robot: str,
    tau_s: float,
    *,
    driver: str = "vertex",
    settings: ClassSettings | None = None,
    envs: int = 32,
    steps: int = 250,
    seed: int = 3,
) -> InputModelErrors:
    """What the observer's error would be if the filter's model saw the actuator lag.

    The plants' actuators lag the command, so with the held command as the model's
    input ``d`` jumps by ``−G·Δu`` at every change (the class's ``J``). Here the model's
    input is ``ū``, the command through ``ū' = (u − ū)/τ`` (``tau_s`` = 0: the held
    command, as the filter runs today): the observer is fed the hold's mean of ``ū``
    and ``d = ẋ − F(x) − G(x)·ū(t)`` is compared at both ends of every hold. The
    plants, wind and model error are the class's; the driver switches as hard as the box
    allows. This measures the design the bound asks for, it does not build it: no
    filter row uses ``ū`` yet (docs/VERIFICATION.md, "Not done").
    """

    if not (math.isfinite(tau_s) and tau_s >= 0):
        raise InvalidInputError(f"input_model_errors: tau_s must be finite and ≥ 0, got {tau_s}")
    s = settings or ClassSettings()
    model = paper_model(robot, s)
    rng, plant, obs = _start(robot, model, s, None, envs, seed, math.pi)
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    drive = _driver(driver, lo, hi, rng)
    rows = list(s.dob_channels)
    dt_ns = round(s.dt_s * 1e9)
    # over a hold, ū moves the fraction `end` of the way to u; its mean over the hold the fraction `mean`
    end = 1.0 - math.exp(-s.dt_s / tau_s) if tau_s > 0 else 1.0
    mean = 1.0 - tau_s / s.dt_s * end if tau_s > 0 else 1.0
    u_bar = np.broadcast_to(np.clip(0.0, lo, hi), (envs, model.control_dim)).copy()
    rows_max = np.zeros(len(rows))
    norms: list[np.ndarray] = []
    for k in range(steps):
        u = drive(k, envs)
        start, stop, fed = (u_bar, u_bar + end * (u - u_bar), u_bar + mean * (u - u_bar)) if tau_s > 0 else (u, u, u)
        x = plant.state
        d_hat = np.asarray(obs.estimate.d_hat, dtype=np.float64)[:, rows]
        d0 = plant.state_derivative(u) - _believed(model, None, x, start)
        x1 = plant.step(u, dt_ns)
        d1 = plant.state_derivative(u) - _believed(model, None, x1, stop)
        if k >= 3:
            for d in (d0, d1):
                e = np.abs(d_hat - d[:, rows])
                rows_max = np.maximum(rows_max, e.max(axis=0))
                norms.append(np.linalg.norm(e, axis=1))
        obs.update((k + 1) * dt_ns, x1, fed)
        u_bar = stop
    allnorms = np.concatenate(norms)
    return InputModelErrors(tau_s, rows_max, float(allnorms.max()), float(np.percentile(allnorms, 99)))
