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

Settings come in through :class:`VerifySettings` (the CLI fills it from the
app's ``SafetySettings``, which this package may not import).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from resdob.core import AnyArray, ControlBounds, InvalidInputError, as_state, option
from resdob.verification.dob_reachability import (
    DisturbanceClass,
    ReachabilityConfig,
    paper_error_maps,
    probe_observer_maps,
    worst_case_error,
)
from resdob.verification.falsify import LoopSettings, control_period_s, nominal_model, robot_radius, search
from resdob.verification.report import CheckRecord
from resdob.verification.sos import CbfScenario, SosConfig, certify

ROBOTS = ("point", "car", "f110")


@dataclass(frozen=True)
class VerifySettings:
    """What the checks verify (defaults mirror ``resdob.app.methods.SafetySettings``)."""

    alphas: tuple[float, ...] = option((3.0, 3.0), help="HOCBF class-K gains α₁, α₂ (1/s)")
    dob_a: float = option(1.0, help="observer gain a (1/s)")
    dob_period_steps: int = option(1, help="observer period T in control steps")
    dob_channels: tuple[int, ...] = option((0, 1, 2, 3), help="state rows the observer estimates")
    dob_l_t: float = option(2.0, help="declared Lipschitz constant of d in time (η when l_d = 0)")
    dob_theta: float = option(5.0, help="declared bound θ on ‖d‖")
    gamma_cap: float = option(0.5, help="γ used before the observer converges")
    examples: int = option(40, help="falsification cases per robot and filter mode")
    steps: int = option(100, help="control steps per falsification case")
    seed: int = option(0, help="seed of the falsification search")
    sweep: bool = option(True, help="also sweep T and a in the DOB check")

    def __post_init__(self) -> None:
        if len(self.alphas) < 2 or min(self.alphas) <= 0:
            raise InvalidInputError("VerifySettings: need two alphas > 0")
        if self.dob_a <= 0 or self.dob_period_steps < 1 or self.dob_l_t < 0 or self.dob_theta < 0:
            raise InvalidInputError("VerifySettings: invalid observer settings")
        if self.examples < 1 or self.steps < 1:
            raise InvalidInputError("VerifySettings: examples and steps must be ≥ 1")

    def loop(self) -> LoopSettings:
        """The closed-loop settings of the falsifier."""
        return LoopSettings(
            alphas=tuple(self.alphas[:2]),
            dob_a=self.dob_a,
            dob_channels=self.dob_channels,
            dob_l_t=self.dob_l_t,
            dob_theta=self.dob_theta,
            gamma_cap=self.gamma_cap,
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
                    f"worst {proj.worst_error:.4g} ≤ γ {gamma:.4g} (ratio {proj.ratio:.3f})"
                    if ok
                    else f"BOUND VIOLATED: worst {max(paper.worst_error, proj.worst_error):.4g} > γ {gamma:.4g}"
                ),
                expected="worst case ≤ γ(T) everywhere (exact predictor)",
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


def plant_disturbance_audit(robot: str, s: VerifySettings, *, seconds: float = 4.0, seed: int = 0) -> CheckRecord:
    """Does the plant's real lumped disturbance stay in the declared class, and the observer within γ?

    Runs the ``resdob.dynamics`` plant under random piecewise-constant commands
    (0.2 s segments) and two winds — one inside the declared Lipschitz class
    (``|a|·r = l_t``) and the paper's 5 Hz rotation — and measures, on the
    estimated rows, ``‖d‖``, the finite-difference rate ``‖Δd‖/Δt`` and the
    project observer's error ``‖d̂ − d‖`` (for ``t ≥ T``) against ``θ``, ``l_t``
    and ``γ``. Informational: it audits the assumptions, it does not prove them.
    """
    from resdob.dynamics import PLANTS, Wind, lumped_disturbance
    from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver

    t0 = time.perf_counter()
    model = nominal_model(robot)
    n = model.state_dim
    rows_idx = list(s.dob_channels)
    dt = control_period_s(robot)
    dt_ns = round(dt * 1e9)
    T = s.dob_period_steps * dt
    gamma = _gamma(s.dob_theta, s.dob_l_t, s.dob_a, T, len(rows_idx))
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    mag = {"point": 0.25, "car": 2.5, "f110": 1.0}[robot]
    table: list[dict[str, Any]] = []
    for label, rate in (("declared class (|a|·r = l_t)", s.dob_l_t / mag), ("paper 5 Hz rotation", 2 * math.pi * 5)):
        rng = np.random.default_rng(seed)
        plant = PLANTS[robot](wind=Wind(magnitude=mag, rate_rad_s=rate, phase_rad=0.0))
        obs = DisturbanceObserver(
            model,
            a=s.dob_a,
            T=T,
            assumptions=DisturbanceAssumptions(l_t=s.dob_l_t, theta=s.dob_theta),
            mask=[i in s.dob_channels for i in range(n)],
        )
        x0 = np.zeros(n)
        plant.reset(x0, 0)
        obs.reset(0, np.asarray(plant.state))
        steps = round(seconds / dt)
        seg = max(1, round(0.2 / dt))
        u = rng.uniform(lo, hi)
        d_prev = None
        d_norm, d_rate, err, d_pos = [], [], [], []
        for k in range(steps):
            if k % seg == 0:
                u = rng.uniform(lo, hi)
            d_full = np.asarray(lumped_disturbance(model, plant, u))
            d_pos.append(float(np.linalg.norm(d_full[0:2])))  # the position rows (θ̂_p of the SOS claims)
            d = d_full[rows_idx]
            est = obs.estimate
            if k * dt >= T and est.fault is None:
                err.append(float(np.linalg.norm(np.asarray(est.d_hat)[rows_idx] - d)))
            d_norm.append(float(np.linalg.norm(d)))
            if d_prev is not None:
                d_rate.append(float(np.linalg.norm(d - d_prev)) / dt)
            d_prev = d
            x = np.asarray(plant.step(u, dt_ns))
            obs.update((k + 1) * dt_ns, x, u)
        table.append(
            {
                "wind": f"{label}: {mag} m/s², {rate:.3g} rad/s",
                "max ‖d‖": max(d_norm),
                "max ‖d_xy‖": max(d_pos),
                "θ": s.dob_theta,
                "p95 ‖Δd‖/Δt": float(np.percentile(d_rate, 95)),
                "max ‖Δd‖/Δt": max(d_rate),
                "l_t": s.dob_l_t,
                "max ‖d̂ − d‖": max(err),
                "γ": gamma,
                "steps with ‖d̂ − d‖ > γ": int(np.sum(np.asarray(err) > gamma)),
            }
        )
    inside = all(r["max ‖d‖"] <= s.dob_theta and r["max ‖Δd‖/Δt"] <= s.dob_l_t for r in table[:1])
    over = sum(r["steps with ‖d̂ − d‖ > γ"] for r in table)
    return CheckRecord(
        check="dob-bound",
        name=f"{robot} plant: declared class vs measured",
        passed=True,
        result=(
            f"declared-class wind: max ‖d‖ {table[0]['max ‖d‖']:.3g} (θ {s.dob_theta}), max ‖ḋ‖ "
            f"{table[0]['max ‖Δd‖/Δt']:.3g} (l_t {s.dob_l_t}) — {'inside' if inside else 'OUTSIDE'} the class; "
            f"observer error above γ on {over} step(s) in both runs"
        ),
        expected="informational (assumption audit)",
        assumptions=(
            f"{seconds:g} s from rest under random piecewise-constant commands (0.2 s segments), seed {seed}",
            "d = ẋ_plant − f̂(x) − ĝ(x)u (resdob.dynamics.lumped_disturbance) at each control step, "
            f"on rows {tuple(rows_idx)}; ‖ḋ‖ as a finite difference over one step (command switches count)",
        ),
        solver="simulation",
        certificate_degree=None,
        time_s=time.perf_counter() - t0,
        details={"table": table},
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
        gamma = _gamma(s.dob_theta, s.dob_l_t, s.dob_a, T, len(s.dob_channels))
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


def cbf_validity_checks(robots: tuple[str, ...], s: VerifySettings, cfg: SosConfig | None = None) -> list[CheckRecord]:
    """Run every SOS claim of :func:`cbf_scenarios`."""
    _check_robots(robots)
    cfg = cfg or SosConfig()
    records = []
    ladder = (cfg, dataclasses.replace(cfg, extra_degree=cfg.extra_degree + 2, multiplier_degree=6))
    for sc, expect in cbf_scenarios(robots, s):
        t0 = time.perf_counter()
        # a degree ladder: try the cheap certificate first, then one degree higher
        for used in ladder:
            res = certify(sc, used)
            if res.certified or res.solver == "pointwise":
                break
        elapsed = time.perf_counter() - t0
        records.append(
            CheckRecord(
                check="cbf-validity",
                name=sc.name,
                passed=res.certified == expect,
                result=res.status,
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
                },
            )
        )
    return records


# ---------------------------------------------------------------------------
# invariance
# ---------------------------------------------------------------------------


def invariance_checks(robots: tuple[str, ...], s: VerifySettings, out_dir: Path | None) -> list[CheckRecord]:
    """Falsify forward invariance: robust filter (expect no exit), robust term removed (car: expect an exit)."""
    _check_robots(robots)
    records = []
    loop = s.loop()
    for robot in robots:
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
                        f"α = {tuple(loop.alphas)}); "
                        f"observer: resdob.estimation.DisturbanceObserver (a = {loop.dob_a}, T = one step)",
                        f"{s.steps} steps of {control_period_s(robot):g} s per case; exit: h < −{loop.exit_tol} m",
                    ),
                    solver="hypothesis + closed-loop simulation",
                    certificate_degree=None,
                    time_s=res.time_s,
                    details={"replayable_case": res.case_path or "", "examples": res.examples},
                )
            )
    return records


_MODE_NAMES = {
    "robust": "robust DOB-CBF",
    "nominal": "robust term removed (nominal CBF)",
    "dob-no-margin": "d̂ kept, margin ‖∂ψ/∂x‖γ removed",
}


def gamma_at(s: VerifySettings, robot: str) -> float:
    """The project's γ at its settings for ``robot`` (for the report header)."""
    T = s.dob_period_steps * control_period_s(robot)
    return _gamma(s.dob_theta, s.dob_l_t, s.dob_a, T, len(s.dob_channels))


__all__ = [
    "ROBOTS",
    "VerifySettings",
    "ZeroModel",
    "cbf_scenarios",
    "cbf_validity_checks",
    "dob_bound_checks",
    "gamma_at",
    "invariance_checks",
]
