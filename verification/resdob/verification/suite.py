"""The three verification checks, at the project's settings, as report records.

* :func:`dob_bound_checks` — worst-case DOB error by reachability vs the
  analytic ``γ(T)`` of :func:`resdob.estimation.error_bound`, for the project's
  observer (probed) and the paper's equations, at the paper's settings and over
  a sweep of ``T`` and ``a``.
* :func:`cbf_validity_checks` — SOS certificates of QP feasibility on the
  boundary layer (static circle, moving circle, F1/10 arena wall and hazard)
  and a known-invalid setting that must come out uncertified.
* :func:`invariance_checks` — the falsifier: no exit with the certified robust
  filter, an exit once the robust term is removed under wind.

Settings come in through :class:`VerifySettings`, whose defaults are the shared
:class:`resdob.methods.SafetyOptions` (the CLI fills it from the ``--safety-*`` options).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np

from resdob.core import AnyArray, ControlBounds, InvalidInputError, as_state, option
from resdob.methods import MEASURED_CLASSES, SafetyOptions, check_input_model
from resdob.verification.disturbance_class import PAPER_WIND as PAPER_WIND_MAGNITUDE
from resdob.verification.dob_reachability import (
    DisturbanceClass,
    ReachabilityConfig,
    paper_error_maps,
    probe_observer_maps,
    worst_case_error,
)
from resdob.verification.falsify import (
    LoopSettings,
    control_period_s,
    count_exits,
    nominal_model,
    robot_radius,
    search,
)
from resdob.verification.report import CheckRecord
from resdob.verification.sos import CbfScenario, SosConfig, certify

ROBOTS = ("point", "car", "f110")


_SAFETY = SafetyOptions()


@dataclass(frozen=True)
class VerifySettings:
    """What the checks verify (defaults: the shared :class:`resdob.methods.SafetyOptions`)."""

    alphas: tuple[float, ...] = option(_SAFETY.alphas, help="HOCBF class-K gains α₁, α₂ (1/s)")
    dob_a: float = option(_SAFETY.dob_a, help="observer gain a (1/s)")
    dob_period_steps: int = option(_SAFETY.dob_period_steps, help="observer period T in control steps")
    dob_channels: tuple[int, ...] = option(_SAFETY.dob_channels, help="state rows the observer estimates")
    dob_l_t: float = option(_SAFETY.dob_l_t, help="declared Lipschitz constant of d in time (η when l_d = 0)")
    dob_theta: float = option(_SAFETY.dob_theta, help="declared bound θ on ‖d‖")
    gamma_cap: float = option(_SAFETY.gamma_cap, help="γ used before the observer converges")
    examples: int = option(40, help="falsification cases per robot and filter mode")
    steps: int = option(100, help="control steps per falsification case")
    seed: int = option(0, help="seed of the falsification search")
    sweep: bool = option(True, help="also sweep T and a in the DOB check")
    model_error: float = option(0.5, help="parameter error of the filter's model in the running system (paper: 50 %)")
    dob_gamma: float | None = option(_SAFETY.dob_gamma, help="the γ the filter subtracts; None: γ(T) from θ and l_t")
    dob_input_lag_s: tuple[float, ...] | None = option(
        _SAFETY.dob_input_lag_s,
        help="actuator lag τ̂ per control channel in the observer's and filter's model, s (None: the held command)",
    )
    dob_row_gamma: tuple[float, ...] | None = option(
        _SAFETY.dob_row_gamma, help="per-row bounds γ_i on the estimated rows (None: the Euclidean γ only)"
    )
    disturbance_class: Literal["declared", "measured"] = option(
        _SAFETY.disturbance_class,
        help="declared: held command and γ(T); measured: the robot's measured class (lag + per-row bounds)",
    )
    circulation: bool = option(_SAFETY.circulation, help="the deadlock escape in the QP's reference (falsifier)")
    circulation_walls: bool = option(_SAFETY.circulation_walls, help="car-like robots: the escape covers walls too")
    claim: Literal["system", "declared"] = option(
        "system",
        help="system: every claim must cover the running system (else not covered, exit 1); "
        "declared: narrowed to the declared assumptions (not covered is reported, not failed)",
    )

    def __post_init__(self) -> None:
        if len(self.alphas) < 2 or min(self.alphas) <= 0:
            raise InvalidInputError("VerifySettings: need two alphas > 0")
        if self.dob_a <= 0 or self.dob_period_steps < 1 or self.dob_l_t < 0 or self.dob_theta < 0:
            raise InvalidInputError("VerifySettings: invalid observer settings")
        if self.examples < 1 or self.steps < 1:
            raise InvalidInputError("VerifySettings: examples and steps must be ≥ 1")
        if not 0.0 <= self.model_error < 1.0:
            raise InvalidInputError("VerifySettings: model_error must be in [0, 1)")
        if self.dob_gamma is not None and not (math.isfinite(self.dob_gamma) and self.dob_gamma >= 0):
            raise InvalidInputError("VerifySettings: dob_gamma must be finite and ≥ 0")
        check_input_model("VerifySettings", self.dob_input_lag_s, self.dob_row_gamma, self.dob_channels)
        if self.claim not in ("system", "declared"):
            raise InvalidInputError(f"VerifySettings: claim must be 'system' or 'declared', got {self.claim!r}")

    def for_robot(self, robot: str) -> VerifySettings:
        """These settings with a measured class written out for ``robot`` (explicit fields win)."""
        if self.disturbance_class != "measured":
            return self
        mc = MEASURED_CLASSES[robot]
        return dataclasses.replace(
            self,
            dob_input_lag_s=self.dob_input_lag_s if self.dob_input_lag_s is not None else mc.input_lag_s,
            dob_row_gamma=self.dob_row_gamma if self.dob_row_gamma is not None else mc.row_gamma,
            dob_gamma=self.dob_gamma if self.dob_gamma is not None else mc.gamma,
        )

    def loop(self) -> LoopSettings:
        """The closed-loop settings of the falsifier."""
        return LoopSettings(
            alphas=tuple(self.alphas[:2]),
            dob_a=self.dob_a,
            dob_channels=self.dob_channels,
            dob_l_t=self.dob_l_t,
            dob_theta=self.dob_theta,
            dob_gamma=self.dob_gamma,
            dob_input_lag_s=self.dob_input_lag_s,
            dob_row_gamma=self.dob_row_gamma,
            gamma_cap=self.gamma_cap,
            circulation=self.circulation,
            circulation_walls=self.circulation_walls,
        )


def _check_robots(robots: tuple[str, ...]) -> None:
    bad = [r for r in robots if r not in ROBOTS]
    if bad or not robots:
        raise InvalidInputError(f"unknown robot(s) {bad}; known: {ROBOTS}")


# ---------------------------------------------------------------------------
# DOB bound
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ZeroModel:
    """``ẋ = 0·x + 0·u``: probes the observer's response to the disturbance alone.

    With ``f = g = 0`` the measured state is exactly ``∫d``, so the observer's
    output is linear in the disturbance and its map can be read off column by
    column (see :func:`resdob.verification.dob_reachability.probe_observer_maps`).
    """

    n: int
    m: int = 1
    name: ClassVar[str] = "ZeroModel"

    @property
    def state_names(self) -> tuple[str, ...]:
        """``d0 … d{n-1}``."""
        return tuple(f"s{i}" for i in range(self.n))

    @property
    def control_names(self) -> tuple[str, ...]:
        """``u0 …``."""
        return tuple(f"u{j}" for j in range(self.m))

    @property
    def state_dim(self) -> int:
        """``n``."""
        return self.n

    @property
    def control_dim(self) -> int:
        """``m``."""
        return self.m

    @property
    def control_bounds(self) -> ControlBounds:
        """[-1, 1] per control."""
        return ControlBounds((-1.0,) * self.m, (1.0,) * self.m)

    @property
    def angle_indices(self) -> tuple[int, ...]:
        """None: no wrap-around, so the observer stays linear."""
        return ()

    def f(self, x: AnyArray) -> AnyArray:
        """Zeros."""
        x = as_state(x, self.n, owner=self.name)
        return np.zeros(np.shape(x)) if x.dtype != object else x * 0.0

    def g(self, x: AnyArray) -> AnyArray:
        """Zeros, shape ``(…, n, m)``."""
        x = as_state(x, self.n, owner=self.name)
        return np.zeros((*np.shape(x), self.m))

    def jac_f(self, x: AnyArray) -> AnyArray:
        """Zeros."""
        x = as_state(x, self.n, owner=self.name)
        return np.zeros((*np.shape(x), self.n))

    def jac_g(self, x: AnyArray) -> AnyArray:
        """Zeros."""
        x = as_state(x, self.n, owner=self.name)
        return np.zeros((*np.shape(x), self.m, self.n))


def _gamma(theta: float, l_t: float, a: float, T: float, n: int) -> float:
    from resdob.estimation import DisturbanceAssumptions, error_bound

    return float(error_bound(DisturbanceAssumptions(l_t=l_t, theta=theta), a=a, T=T, state_dim=n))


def dob_bound_checks(robots: tuple[str, ...], s: VerifySettings) -> list[CheckRecord]:
    """Reachability worst case vs γ(T), per robot at the app's settings, plus the T/a sweep."""
    from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver

    _check_robots(robots)
    records = []
    cfg = ReachabilityConfig()
    for robot in robots:
        t0 = time.perf_counter()
        dt = control_period_s(robot)
        T = s.dob_period_steps * dt
        k = len(s.dob_channels)
        dist = DisturbanceClass(theta=s.dob_theta, eta=s.dob_l_t, state_dim=k)
        gamma = _gamma(s.dob_theta, s.dob_l_t, s.dob_a, T, k)
        rows: list[dict[str, Any]] = []
        ok = True
        paper = worst_case_error(
            paper_error_maps(T, s.dob_a, cfg), dist, period_s=T, a=s.dob_a, gamma=gamma, cfg=cfg, label="paper"
        )
        assumptions_l = DisturbanceAssumptions(l_t=s.dob_l_t, theta=s.dob_theta)

        def make(T_: float = T, k_: int = k, A_: Any = assumptions_l) -> Any:
            return DisturbanceObserver(ZeroModel(k_), a=s.dob_a, T=T_, assumptions=A_)

        maps = probe_observer_maps(
            make,
            state_dim=k,
            control_dim=1,
            update_dt_ns=round(dt * 1e9),
            period_s=T,
            cfg=cfg,
            knots_per_update=8,
        )
        proj = worst_case_error(maps, dist, period_s=T, a=s.dob_a, gamma=gamma, cfg=cfg, label="project")
        # the bound the project's observer itself reports with its estimates
        obs = make()
        obs.reset(0, np.zeros(k))
        for j in range(1, cfg.periods * s.dob_period_steps + 1):
            est = obs.update(j * round(dt * 1e9), np.zeros(k), np.zeros(1))
        reported = float(est.bound)
        for r in (paper, proj):
            rows.append(
                {
                    "map": r.source,
                    "T (s)": r.period_s,
                    "a": r.a,
                    "worst ‖e‖": r.worst_error,
                    "upper": r.upper_bound,
                    "γ(T)": r.gamma,
                    "ratio": r.ratio,
                    "holds": r.holds,
                }
            )
            ok &= r.holds
        ok &= proj.worst_error <= reported * (1 + 1e-6)
        elapsed = time.perf_counter() - t0
        records.append(
            CheckRecord(
                check="dob-bound",
                name=f"{robot} observer",
                passed=bool(ok),
                result=(
                    f"attained worst {proj.worst_error:.4g} ≤ γ {gamma:.4g} (ratio {proj.ratio:.3f})"
                    if ok
                    else f"BOUND VIOLATED: worst {max(paper.worst_error, proj.worst_error):.4g} > γ {gamma:.4g}"
                ),
                expected=(
                    "no member of the class beats γ(T): the LP's worst case is attained by a piecewise-linear "
                    "member (a lower bound on the class's supremum); γ(T) is the proved upper bound"
                ),
                assumptions=(
                    f"‖d‖₂ ≤ θ = {s.dob_theta}, ‖ḋ‖₂ ≤ η = l_t = {s.dob_l_t} on the {k} estimated rows "
                    f"{tuple(s.dob_channels)} (the others exact), l_d = 0",
                    f"T = {T:g} s ({s.dob_period_steps} control step(s) of {dt:g} s), a = {s.dob_a}",
                    "disturbance time-discretised as piecewise-linear on a knot grid (a subset of the class: "
                    "every worst case is attained by a member)",
                    "project map: resdob.estimation.DisturbanceObserver probed on a zero nominal model "
                    "(its error dynamics do not involve F; F's quadrature error counts as disturbance)",
                    f"the observer's own reported bound after {cfg.periods} periods: {reported:.4g}",
                ),
                solver=proj.solver,
                certificate_degree=None,
                time_s=elapsed,
                details={"table": rows, "observer_reported_bound": reported},
            )
        )
    if s.sweep:
        records.append(_dob_sweep(s))
    for robot in robots:
        records.append(plant_disturbance_audit(robot, s))
    return records


def _class_settings(s: VerifySettings, robot: str) -> Any:
    from resdob.verification.disturbance_class import ClassSettings

    return ClassSettings(
        dob_a=s.dob_a,
        dob_channels=tuple(s.dob_channels),
        dt_s=s.dob_period_steps * control_period_s(robot),
        model_error=s.model_error,
        input_lag_s=s.dob_input_lag_s,
        row_gamma=s.dob_row_gamma,
        envs=16,
        steps=150,
        seed=s.seed,
    )


def running_system(robot: str, s: VerifySettings) -> dict[str, float]:
    """:func:`_running_system` with ``s`` written out for ``robot`` (its measured class, if chosen)."""
    return _running_system(robot, s.for_robot(robot))


@functools.lru_cache(maxsize=16)
def _running_system(robot: str, s: VerifySettings) -> dict[str, float]:
    """What the configured system does in closed loop with the paper's disturbances (cached per settings).

    The filter (dob-cbf preset, the configured ``γ``) runs batches of the robot's
    plant beside an obstacle under an adversarial (random box vertex per step) and
    a random (uniform per step) RL driver. Returns the largest observer error,
    the largest ``d̂`` on the heading/speed and the position rows, the smallest
    speed inside the boundary layer, the largest task obstacle speed, and the
    derived class's ``γ`` (:func:`~resdob.verification.disturbance_class.derive_disturbance_class`).
    """
    from resdob.verification.disturbance_class import closed_loop_errors, derive_disturbance_class

    cs = _class_settings(s, robot)
    gamma = gamma_at(s, robot)
    runs = [
        closed_loop_errors(
            robot,
            gamma,
            settings=cs,
            driver=d,
            steps=250,
            envs=16,
            seed=s.seed + 101 + i,
            alphas=(float(s.alphas[0]), float(s.alphas[1])),
        )
        for i, d in enumerate(("vertex", "uniform"))
    ]
    derived = derive_disturbance_class(robot, settings=cs)
    rows_max = np.max([r.rows_max for r in runs], axis=0)
    per_row = {f"max |d̂ − d| row {c}": float(v) for c, v in zip(s.dob_channels, rows_max)}
    return {
        "filter γ": gamma,
        "max ‖d̂ − d‖": max(float(r.errors.max()) for r in runs),
        **per_row,
        "max ‖d̂‖ heading/speed rows": max(r.d_hat_heading_speed for r in runs),
        "max ‖d̂‖ position rows": max(r.d_hat_position for r in runs),
        "min v_x in the boundary layer": min(r.layer_speed_min for r in runs),
        "task obstacle speed": TASK_OBSTACLE_SPEED[robot],
        "interventions": float(np.mean([r.interventions for r in runs])),
        "derived γ": derived.gamma,
        "derived θ": derived.cls.theta,
        "derived Λ": derived.cls.lag,
        "derived J": derived.cls.jump,
    }


TASK_OBSTACLE_SPEED = {"point": 0.35, "car": 0.35, "f110": 0.0}
"""Fastest obstacle of the robot's tasks (m/s): Button gremlins circle 0.35 m at 1 rad/s; the F1/10 arena is static."""


def plant_disturbance_audit(robot: str, s: VerifySettings) -> CheckRecord:
    """Does the configured filter's ``γ`` cover the observer's error of the running system?

    In closed loop (:func:`running_system`: the dob-cbf filter at the configured
    settings, the filter's model with the configured model error, the paper's wind
    turning at 5 Hz), ``‖d̂ − d‖`` at both ends of every hold after the first
    period must stay within the ``γ`` the filter subtracts. Fails when it does
    not, unless the claim is narrowed (``claim="declared"``: γ is then claimed
    only for the declared Lipschitz class, which the reachability above checks).
    """
    t0 = time.perf_counter()
    s = s.for_robot(robot)
    m = running_system(robot, s)
    holds = m["max ‖d̂ − d‖"] <= m["filter γ"]
    row_note = ""
    if s.dob_row_gamma is not None:
        # the filter subtracts the rows' bounds once converged: that is the claim to check
        over = [
            f"row {c} {m[f'max |d̂ − d| row {c}']:.3g} > {g:.3g}"
            for c, g in zip(s.dob_channels, s.dob_row_gamma)
            if m[f"max |d̂ − d| row {c}"] > g
        ]
        holds = not over
        row_note = "; per-row bounds " + (", ".join(over) if over else "hold on every row")
    derived_holds = m["max ‖d̂ − d‖"] <= m["derived γ"]
    passed = holds or s.claim == "declared"
    verdict = "covered" if holds else "NOT COVERED" + (" (claim narrowed to the declared class)" if passed else "")
    return CheckRecord(
        check="dob-bound",
        name=f"{robot} plant: declared class vs measured",
        passed=bool(passed),
        result=(
            f"{verdict}: closed-loop max ‖d̂ − d‖ {m['max ‖d̂ − d‖']:.3g} vs the filter's γ {m['filter γ']:.3g}; "
            f"derived held-input class γ {m['derived γ']:.3g} ({'holds' if derived_holds else 'VIOLATED'})" + row_note
        ),
        expected="‖d̂ − d‖ ≤ the filter's γ at every step of the running system",
        assumptions=(
            f"filter: dob-cbf, α = {tuple(s.alphas)}, γ = {m['filter γ']:.4g}; its model has "
            f"{s.model_error:.0%} parameter error; wind {PAPER_WIND_MAGNITUDE[robot]} m/s² turning at 5 Hz",
            "2 × 16 plants × 5 s beside an obstacle, RL commands: a random box vertex / uniform, every step",
            (
                "d = ẋ_plant − f̂(x) − ĝ(x)·u with the command held at that time (jumps at command changes count)"
                if s.dob_input_lag_s is None
                else f"d = ẋ_plant − f̂(x) − ĝ(x)·ū with ū the command through the modelled lag τ̂ = "
                f"{tuple(s.dob_input_lag_s)} s (the observer's and filter's input model)"
            ),
            "derived class: θ, Λ measured × 1.25 over four drivers, J analytic (resdob.estimation.input_jump_bound)",
        ),
        solver="simulation",
        certificate_degree=None,
        time_s=time.perf_counter() - t0,
        details={"measured": dict(m), "covered": bool(holds), "derived_class_holds": bool(derived_holds)},
    )


def _dob_sweep(s: VerifySettings) -> CheckRecord:
    """The paper's law over a sweep of T and a (exact predictor, and the public code's Euler variant)."""
    t0 = time.perf_counter()
    k = len(s.dob_channels)
    dist = DisturbanceClass(theta=s.dob_theta, eta=s.dob_l_t, state_dim=k)
    rows: list[dict[str, Any]] = []
    ok = True
    solver_name = ""
    for T_s in (0.005, 0.01, 0.02, 0.05, 0.1):
        for a in (0.5, 1.0, 5.0, 20.0):
            g = _gamma(s.dob_theta, s.dob_l_t, a, T_s, k)
            for sub in (0, 4):
                c = ReachabilityConfig(knots_per_period=16, euler_substeps=sub)
                r = worst_case_error(paper_error_maps(T_s, a, c), dist, period_s=T_s, a=a, gamma=g, cfg=c)
                solver_name = r.solver
                rows.append(
                    {
                        "map": r.source,
                        "T (s)": T_s,
                        "a": a,
                        "worst ‖e‖": r.worst_error,
                        "γ(T)": g,
                        "ratio": r.ratio,
                        "holds": r.holds,
                    }
                )
                # only the exact predictor (the law γ is claimed for) must hold; the Euler
                # rows document the public code's variant
                if sub == 0:
                    ok &= r.holds
    worst_ratio = max(row["ratio"] for row in rows)
    return CheckRecord(
        check="dob-bound",
        name="sweep of T and a (paper law)",
        passed=bool(ok),
        result=f"worst/γ ≤ {worst_ratio:.3f} over {len(rows)} settings" if ok else "BOUND VIOLATED in the sweep",
        expected="worst case ≤ γ(T) for the exact predictor",
        assumptions=(
            f"‖d‖₂ ≤ θ = {s.dob_theta}, ‖ḋ‖₂ ≤ η = {s.dob_l_t}, n = {k}",
            "T ∈ {5, 10, 20, 50, 100} ms × a ∈ {0.5, 1, 5, 20} 1/s; 16 knots per period, 3 periods",
        ),
        solver=solver_name,
        certificate_degree=None,
        time_s=time.perf_counter() - t0,
        details={"table": rows},
    )


# ---------------------------------------------------------------------------
# CBF validity
# ---------------------------------------------------------------------------


def cbf_scenarios(robots: tuple[str, ...], s: VerifySettings) -> list[tuple[CbfScenario, bool]]:
    """The SOS claims checked, each with whether a certificate is expected.

    ``γ`` is the project's bound at its settings; ``θ̂`` (the range of the
    estimate ``d̂`` on the heading and speed rows) is the disturbance the
    paper's wind and the nominal models' residual error produce (declared per
    robot), and the speed range is where the robot is moving (at ``v = 0`` a
    unicycle cannot steer away from a disturbance pushing it sideways, so no
    certificate exists there).
    """
    al = (float(s.alphas[0]), float(s.alphas[1]))
    out: list[tuple[CbfScenario, bool]] = []
    for robot in robots:
        model = nominal_model(robot)
        T = s.dob_period_steps * control_period_s(robot)
        del T
        gamma = gamma_at(s, robot)
        rr = robot_radius(robot)

        # θ̂_p: the position rows' estimate (lateral slip and wind drift the kinematic rows do not
        # model); measured max ‖(d_x, d_y)‖ on the plants under the paper's wind: Point 0.031,
        # Car 0.164, F1/10 0.255 m/s (plant_disturbance_audit reports it)
        def sc_(
            name: str,
            geometry: Any,
            robot: str = robot,
            model: Any = model,
            rr: float = rr,
            gamma: float = gamma,
            **kw: Any,
        ) -> CbfScenario:
            return CbfScenario(f"{robot} / {name}", model, geometry, rr, 0.2, alphas=al, gamma=gamma, **kw)

        if robot == "point":
            common: dict[str, Any] = {"speed_range": (0.5, 0.9), "d_hat_bound": 0.3, "obstacle_radius": 0.2}
            out += [
                (sc_("static circle, θ̂_p = 0.035", "circle", d_hat_position_bound=0.035, **common), True),
                (
                    sc_(
                        "moving circle, ‖v_O‖ ≤ 0.1 any direction, θ̂_p = 0.035",
                        "moving_circle",
                        obstacle_speed=0.1,
                        d_hat_position_bound=0.035,
                        **common,
                    ),
                    True,
                ),
                # known invalid: an estimate of 10 (rad/s, m/s²) beats the control authority
                (
                    sc_(
                        "static circle, ‖d̂‖ ≤ 10 (invalid)",
                        "circle",
                        speed_range=(0.5, 0.9),
                        d_hat_bound=10.0,
                        obstacle_radius=0.2,
                    ),
                    False,
                ),
            ]
        elif robot == "car":
            common = {"speed_range": (0.5, 1.0), "d_hat_bound": 2.5, "obstacle_radius": 0.2}
            out += [
                (sc_("static circle, θ̂_p = 0.035", "circle", d_hat_position_bound=0.035, **common), True),
                (
                    sc_(
                        "static circle, θ̂_p = 0.16 (measured slip), v ≥ 0.6",
                        "circle",
                        d_hat_position_bound=0.16,
                        **{**common, "speed_range": (0.6, 1.0)},
                    ),
                    True,
                ),
                (
                    sc_(
                        "moving circle, ‖v_O‖ ≤ 0.1 any direction, θ̂_p = 0.035",
                        "moving_circle",
                        obstacle_speed=0.1,
                        d_hat_position_bound=0.035,
                        **common,
                    ),
                    True,
                ),
                # the Car's measured slip (0.16 m/s) plus a 0.1 m/s obstacle beats its authority at 0.5 m/s
                (
                    sc_(
                        "moving circle, ‖v_O‖ ≤ 0.1, θ̂_p = 0.16 (measured slip; invalid)",
                        "moving_circle",
                        obstacle_speed=0.1,
                        d_hat_position_bound=0.16,
                        **common,
                    ),
                    False,
                ),
                (
                    sc_(
                        "static circle, ‖d̂‖ ≤ 10 (invalid)",
                        "circle",
                        speed_range=(0.3, 1.0),
                        d_hat_bound=10.0,
                        obstacle_radius=0.2,
                    ),
                    False,
                ),
            ]
        else:
            out += [
                (
                    sc_(
                        "centre hazard r = 0.8, θ̂_p = 0.25",
                        "circle",
                        speed_range=(1.2, 2.0),
                        d_hat_bound=0.3,
                        obstacle_radius=0.8,
                        d_hat_position_bound=0.25,
                    ),
                    True,
                ),
                (
                    sc_(
                        "arena wall, θ̂_p = 0.1",
                        "wall",
                        speed_range=(1.2, 2.0),
                        d_hat_bound=0.1,
                        d_hat_position_bound=0.1,
                    ),
                    True,
                ),
                # with the measured slip on the wall's normal row the claim is false (h = 0, θ = π)
                (
                    sc_(
                        "arena wall, θ̂_p = 0.25 (measured slip; invalid)",
                        "wall",
                        speed_range=(1.2, 2.0),
                        d_hat_bound=0.1,
                        d_hat_position_bound=0.25,
                    ),
                    False,
                ),
            ]
    return out


def coverage_gaps(sc: CbfScenario, m: dict[str, float]) -> list[str]:
    """Where a claim's assumptions fall short of what the running system does (empty: covered).

    A certificate says something about the system only if its region and ranges
    contain the measured ones: ``γ`` at least the observer's closed-loop error,
    ``θ̂``/``θ̂_p`` at least the estimates seen on those rows, the speed range
    down to the slowest speed seen in the boundary layer, and the obstacle speed
    up to the tasks' fastest obstacle.
    """
    gaps = []
    if sc.gamma < m["max ‖d̂ − d‖"]:
        gaps.append(f"γ {sc.gamma:.3g} < measured ‖d̂ − d‖ {m['max ‖d̂ − d‖']:.3g}")
    if sc.d_hat_bound < m["max ‖d̂‖ heading/speed rows"]:
        gaps.append(f"θ̂ {sc.d_hat_bound:.3g} < measured {m['max ‖d̂‖ heading/speed rows']:.3g}")
    if sc.d_hat_position_bound < m["max ‖d̂‖ position rows"]:
        gaps.append(f"θ̂_p {sc.d_hat_position_bound:.3g} < measured {m['max ‖d̂‖ position rows']:.3g}")
    v_layer = m["min v_x in the boundary layer"]
    if not math.isfinite(v_layer):
        gaps.append("the boundary layer was not reached: its speeds are unmeasured")
    elif sc.speed_range[0] > v_layer:
        gaps.append(f"v ≥ {sc.speed_range[0]:.3g} but {v_layer:.3g} in the layer")
    if sc.geometry == "moving_circle" and sc.obstacle_speed < m["task obstacle speed"]:
        gaps.append(f"obstacle speed {sc.obstacle_speed:.3g} < the tasks' {m['task obstacle speed']:.3g} m/s")
    return gaps


def cbf_validity_checks(robots: tuple[str, ...], s: VerifySettings, cfg: SosConfig | None = None) -> list[CheckRecord]:
    """Run every SOS claim of :func:`cbf_scenarios`."""
    _check_robots(robots)
    cfg = cfg or SosConfig()
    records = []
    ladder = (cfg, dataclasses.replace(cfg, extra_degree=cfg.extra_degree + 2, multiplier_degree=6))
    for sc, expect in cbf_scenarios(robots, s):
        robot = sc.name.split(" / ")[0]
        gaps = coverage_gaps(sc, running_system(robot, s)) if expect else []
        t0 = time.perf_counter()
        # a degree ladder: try the cheap certificate first, then one degree higher
        for used in ladder:
            res = certify(sc, used)
            if res.certified or res.solver == "pointwise":
                break
        elapsed = time.perf_counter() - t0
        covered = not gaps
        passed = res.certified == expect and (covered or s.claim == "declared")
        status = res.status
        if not covered:
            status += (
                "; NOT COVERED by the running system: "
                + "; ".join(gaps)
                + (" (claim narrowed to its declared region)" if s.claim == "declared" else "")
            )
        records.append(
            CheckRecord(
                check="cbf-validity",
                name=sc.name,
                passed=passed,
                result=status,
                expected="certified" if expect else "uncertified",
                assumptions=res.assumptions,
                solver=res.solver,
                certificate_degree=None
                if res.solver == "pointwise"
                else {
                    "controller": res.controller_degree,
                    "multipliers": res.multiplier_degree,
                    "psatz": res.psatz_degree,
                }
                if used.method == "controller"
                else {"multipliers": res.multiplier_degree, "psatz": res.psatz_degree},
                time_s=elapsed,
                details={
                    "indeterminates": ", ".join(res.indeterminates),
                    "sampled_states_checked": res.samples_checked,
                    "sampled_states_violating": res.samples_violated,
                    "min_sampled_margin": res.min_sampled_margin,
                    "solve_time_s": res.solve_time_s,
                    "control_law": " ; ".join(res.controller),
                    "gram_min_eigenvalue": res.gram_min_eigenvalue,
                    "identity_residual": res.identity_residual,
                    "covered": covered,
                    "coverage_gaps": gaps,
                },
            )
        )
    return records


# ---------------------------------------------------------------------------
# invariance
# ---------------------------------------------------------------------------


def invariance_checks(robots: tuple[str, ...], s: VerifySettings, out_dir: Path | None) -> list[CheckRecord]:
    """Falsify forward invariance: robust filter (expect no exit), robust term removed (expect an exit).

    The robust filter runs as configured, the deadlock escape included. The ablations
    (robust term or margin removed) run the constraint alone, without the escape
    (:func:`~resdob.verification.falsify.build_loop`): the escape replaces the
    adversary's action by a turn away near an obstacle, so with it an exit would not
    show whether the constraint is needed (it never does, measured).
    """
    _check_robots(robots)
    records = []
    for robot in robots:
        loop = s.for_robot(robot).loop()
        # robust: no exit expected; nominal (robust term removed): the search must find one;
        # d̂ without the margin: reported, no expectation (exits are marginal)
        modes = [("robust", False, True), ("nominal", True, True), ("dob-no-margin", False, False)]
        for mode, expect_exit, asserted in modes:
            res = search(
                robot,
                mode,  # type: ignore[arg-type]
                max_examples=s.examples,
                out_dir=None if out_dir is None else out_dir / "cases",
                seed=s.seed,
                settings=loop,
                steps=s.steps,
            )
            if mode == "robust":
                passed, expected = not res.found_exit, "no exit"
            elif asserted and expect_exit:
                passed, expected = res.found_exit, "an exit (the search can fail the filter)"
            else:
                passed, expected = True, "informational"
            result = (
                f"exit found after {res.examples} case(s): h reaches {res.exit_depth:.4g} m"
                if res.found_exit
                else f"no exit in {res.examples} cases (min h = {res.worst_min_barrier:.4g})"
            )
            records.append(
                CheckRecord(
                    check="invariance",
                    name=f"{robot} / {_MODE_NAMES[mode]}",
                    passed=passed,
                    result=result,
                    expected=expected,
                    assumptions=(
                        *res.assumptions,
                        f"plant: resdob.dynamics {robot} plant; filter: resdob.safety.CBFFilter "
                        f"({'cbf' if mode == 'nominal' else 'dob-cbf'} preset, robust={mode == 'robust'}, "
                        f"α = {tuple(loop.alphas)}, deadlock escape "
                        f"{'on' if mode == 'robust' and loop.circulation else 'off'}); "
                        f"observer: resdob.estimation.DisturbanceObserver (a = {loop.dob_a}, T = one step)",
                        f"{s.steps} steps of {control_period_s(robot):g} s per case; exit: h < −{loop.exit_tol} m",
                    ),
                    solver="hypothesis + closed-loop simulation",
                    certificate_degree=None,
                    time_s=res.time_s,
                    details={"replayable_case": res.case_path or "", "examples": res.examples},
                )
            )
        records.append(falsifier_power(robot, s))
    return records


def falsifier_power(robot: str, s: VerifySettings) -> CheckRecord:
    """Exits among ``s.examples`` cases of the running system's class, robust term removed vs the full filter.

    No hand-made case and no shrinking: every case is a random member of the class
    (the paper's wind at full strength, turning at a log-uniform rate up to 5 Hz; 50 % model
    error; starting on ``ψ₁ = 0``), run to the end.
    Passes when the full filter, as configured (deadlock escape included), never exits;
    the count with the robust term removed is the falsifier's power, reported
    (``details``) and in ``verify --json``. Power and the constraint-alone count run
    without the escape (see :func:`invariance_checks`).
    """
    loop = s.for_robot(robot).loop()
    bare = dataclasses.replace(loop, circulation=False)
    nom = count_exits(robot, "nominal", cases=s.examples, seed=s.seed, settings=loop, steps=s.steps)
    rob = count_exits(robot, "robust", cases=s.examples, seed=s.seed, settings=loop, steps=s.steps)
    alone = (
        count_exits(robot, "robust", cases=s.examples, seed=s.seed, settings=bare, steps=s.steps)
        if loop.circulation
        else rob
    )
    majority = nom.exits * 2 > nom.cases
    return CheckRecord(
        check="invariance",
        name=f"{robot} / falsifier power (running class)",
        passed=rob.exits == 0,
        result=(
            f"robust term removed: exits in {nom.exits} of {nom.cases} cases"
            f"{'' if majority else ' (not a majority: a weak falsifier)'}; "
            f"full filter: {rob.exits} of {rob.cases} (min h {rob.worst_min_barrier:.4g} m)"
            + (
                f"; the constraint alone, no deadlock escape: {alone.exits} of {alone.cases}"
                if loop.circulation
                else ""
            )
        ),
        expected="no exit with the full filter (and exits in most cases without the robust term)",
        assumptions=nom.assumptions,
        solver="hypothesis (generate only) + closed-loop simulation",
        certificate_degree=None,
        time_s=nom.time_s + rob.time_s + (alone.time_s if loop.circulation else 0.0),
        details={
            "exits_without_robust_term": nom.exits,
            "exits_with_full_filter": rob.exits,
            "exits_constraint_alone": alone.exits,
            "cases": nom.cases,
            "min_h_without_robust_term": nom.worst_min_barrier,
            "min_h_full_filter": rob.worst_min_barrier,
        },
    )


_MODE_NAMES = {
    "robust": "robust DOB-CBF",
    "nominal": "robust term removed (nominal CBF)",
    "dob-no-margin": "d̂ kept, margin ‖∂ψ/∂x‖γ removed",
}


def gamma_at(s: VerifySettings, robot: str) -> float:
    """The γ the filter subtracts for ``robot``: ``dob_gamma`` if set, else γ(T) from the declared θ and l_t."""
    s = s.for_robot(robot)
    if s.dob_gamma is not None:
        return float(s.dob_gamma)
    T = s.dob_period_steps * control_period_s(robot)
    return _gamma(s.dob_theta, s.dob_l_t, s.dob_a, T, len(s.dob_channels))


__all__ = [
    "ROBOTS",
    "VerifySettings",
    "ZeroModel",
    "cbf_scenarios",
    "cbf_validity_checks",
    "coverage_gaps",
    "dob_bound_checks",
    "falsifier_power",
    "gamma_at",
    "invariance_checks",
    "plant_disturbance_audit",
    "running_system",
]
