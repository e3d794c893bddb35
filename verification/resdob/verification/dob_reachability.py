"""Worst-case DOB estimation error by reachability over a disturbance class.

The piecewise-constant (PC) disturbance observer of the paper (eqs. dob1/dob2)
has error dynamics that are *linear* in the lumped disturbance: with
``x̃ = x̂ − x`` the predictor gives ``x̃' = d̂ − d − a·x̃``, and ``d̂`` is a linear
function of ``x̃`` sampled every ``T``. So the estimation error ``e(t) = d̂(t) − d(t)``
at any time is a linear functional of the disturbance trajectory on ``[0, t]``.

We discretise the disturbance class ``{d : ‖d(t)‖₂ ≤ θ, ‖ḋ(t)‖₂ ≤ η}`` by
piecewise-linear trajectories on a knot grid (a subset of the class, so every
worst case found is a *real* member: a counterexample if it beats ``γ(T)``),
build the linear map from knots to error, and maximise it with a Drake
``MathematicalProgram``:

* when the map acts on every channel alike (``E = w ⊗ I``), the vector worst
  case equals a scalar LP (for any unit ``c``, ``c·d_k`` is a scalar trajectory
  of the class, and every scalar one lifts back along ``c``);
* otherwise one SOCP per direction (``‖d_k‖ ≤ θ`` and ``‖d_{k+1} − d_k‖ ≤ η·h`` as
  Lorentz cones) gives an attained worst case, and per-channel maxima give a
  certified upper bound ``‖(max_i |e_i|)_i‖₂``.

Because ``e(t)`` is affine in ``t`` between knots for a fixed trajectory, the
supremum over a hold interval is attained at a knot, so evaluating at every
knot of the last hold interval is exact for the discretised class.

The map comes either from the paper's equations (exact predictor integration,
:func:`paper_error_maps`, or the explicit-Euler predictor of the public DOB-CBF
code) or from probing the project's own observer (:func:`probe_observer_maps`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from resdob.core import InvalidInputError, option

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True)
class DisturbanceClass:
    """The declared disturbance class the bound is claimed for.

    Attributes:
        theta: ``θ``, bound on ``‖d(t)‖₂`` (state-derivative units).
        eta: ``η``, bound on ``‖ḋ(t)‖₂`` (per second).
        state_dim: ``n``.
    """

    theta: float
    eta: float
    state_dim: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.theta) and self.theta >= 0 and math.isfinite(self.eta) and self.eta >= 0):
            raise InvalidInputError(f"DisturbanceClass: θ, η must be finite and ≥ 0, got {self.theta}, {self.eta}")
        if self.state_dim < 1:
            raise InvalidInputError(f"DisturbanceClass: state_dim must be ≥ 1, got {self.state_dim}")


@dataclass(frozen=True)
class ReachabilityConfig:
    """Discretisation of the reachability program."""

    knots_per_period: int = option(24, help="disturbance knots per sampling period T (finer → tighter worst case)")
    periods: int = option(3, help="sampling periods simulated from the observer's reset; error taken in the last")
    euler_substeps: int = option(0, help="0: exact predictor (paper); k>0: explicit Euler with k substeps per period")
    solver: str = option("clp", help="LP/SOCP solver: clp (LP only), clarabel or scs")
    directions: int = option(8, help="extra random directions tried for non-isotropic maps (SOCP)")
    rel_tol: float = option(1e-6, help="relative tolerance when comparing the worst case with γ(T)")

    def __post_init__(self) -> None:
        if self.knots_per_period < 1 or self.periods < 2:
            raise InvalidInputError("ReachabilityConfig: need knots_per_period ≥ 1 and periods ≥ 2")
        if self.euler_substeps < 0 or (self.euler_substeps and self.knots_per_period % self.euler_substeps):
            raise InvalidInputError("ReachabilityConfig: euler_substeps must divide knots_per_period")
        if self.solver not in ("clp", "clarabel", "scs"):
            raise InvalidInputError(f"ReachabilityConfig: unknown solver {self.solver!r}")
        if self.directions < 0 or not (0 <= self.rel_tol < 1):
            raise InvalidInputError("ReachabilityConfig: directions ≥ 0 and 0 ≤ rel_tol < 1")


@dataclass(frozen=True)
class ErrorMaps:
    """Linear maps from disturbance knots to estimation error.

    Attributes:
        knot_times_s: Knot times ``t_k`` (s), shape ``(K,)``, spacing ``h``.
        eval_times_s: Times the error is evaluated at, shape ``(E,)``.
        maps: ``maps[e] @ D.reshape(-1)`` is the error at ``eval_times_s[e]`` for
            knot values ``D`` of shape ``(K, n)``; shape ``(E, n, K·n)``.
        isotropic: When every map is ``w ⊗ I_n`` (channels alike and decoupled),
            ``weights[e]`` holds ``w`` (shape ``(E, K)``).
        source: Where the maps come from (for the report).
    """

    knot_times_s: np.ndarray
    eval_times_s: np.ndarray
    maps: np.ndarray
    isotropic: bool
    weights: np.ndarray | None
    source: str

    @property
    def step_s(self) -> float:
        """Knot spacing ``h``."""
        return float(self.knot_times_s[1] - self.knot_times_s[0])


@dataclass(frozen=True)
class DobReachResult:
    """Worst case of the DOB error over the discretised class vs. the analytic ``γ(T)``."""

    label: str
    state_dim: int
    period_s: float
    a: float
    theta: float
    eta: float
    gamma: float
    worst_error: float
    upper_bound: float
    worst_time_s: float
    holds: bool
    source: str
    solver: str
    solve_time_s: float
    knots: int
    worst_trajectory: np.ndarray = field(repr=False)

    @property
    def ratio(self) -> float:
        """``worst / γ``: 1 means the bound is tight, small means conservative."""
        return self.worst_error / self.gamma if self.gamma > 0 else (0.0 if self.worst_error == 0 else math.inf)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the worst trajectory is left out: see replay files)."""
        return {
            "label": self.label,
            "n": self.state_dim,
            "T_s": self.period_s,
            "a": self.a,
            "theta": self.theta,
            "eta": self.eta,
            "gamma": self.gamma,
            "worst": self.worst_error,
            "upper": self.upper_bound,
            "ratio": self.ratio,
            "worst_time_s": self.worst_time_s,
            "holds": self.holds,
            "source": self.source,
            "solver": self.solver,
            "solve_time_s": self.solve_time_s,
            "knots": self.knots,
        }


def _segment_weights(a: float, t_end: float, s0: float, s1: float) -> tuple[float, float]:
    """``∫_{s0}^{s1} e^{-a(t_end - s)} ℓ(s) ds`` for the two linear hats of the segment."""
    mid, half = 0.5 * (s0 + s1), 0.5 * (s1 - s0)
    s = mid + half * _GL_NODES
    ker = np.exp(-a * (t_end - s)) * _GL_WEIGHTS * half
    tau = (s - s0) / (s1 - s0)
    return float(np.sum(ker * (1.0 - tau))), float(np.sum(ker * tau))


def paper_error_maps(period_s: float, a: float, cfg: ReachabilityConfig) -> ErrorMaps:
    """Error maps of the paper's PC observer, one channel (all channels are alike).

    Exact predictor (``cfg.euler_substeps == 0``): per period ``i``,
    ``x̃_{i+1} = e^{-aT} x̃_i + Φ d̂_i − ∫_0^T e^{-a(T-s)} d(iT+s) ds`` with
    ``Φ = (1 − e^{-aT})/a`` and ``d̂_{i+1} = −a/(e^{aT} − 1)·x̃_{i+1}``. Euler
    predictor: ``x̃ ← (1 − a·h_s) x̃ + h_s d̂ − ∫_{substep} d`` per substep.
    The observer starts with ``x̃ = 0, d̂ = 0`` at ``t = 0``.
    """
    if not (period_s > 0 and a > 0 and math.isfinite(period_s) and math.isfinite(a)):
        raise InvalidInputError(f"paper_error_maps: need T > 0 and a > 0, got {period_s}, {a}")
    npp, P = cfg.knots_per_period, cfg.periods
    h = period_s / npp
    K = P * npp + 1
    knots = np.arange(K) * h
    gain = a / math.expm1(a * period_s)
    x_t = np.zeros(K)  # coefficients of x̃ on the knot values
    d_hat = np.zeros(K)
    d_hats = [d_hat.copy()]
    if cfg.euler_substeps == 0:
        decay, phi = math.exp(-a * period_s), -math.expm1(-a * period_s) / a
        for i in range(P):
            integral = np.zeros(K)
            t_end = (i + 1) * period_s
            for j in range(i * npp, (i + 1) * npp):
                w0, w1 = _segment_weights(a, t_end, knots[j], knots[j + 1])
                integral[j] += w0
                integral[j + 1] += w1
            x_t = decay * x_t + phi * d_hat - integral
            d_hat = -gain * x_t
            d_hats.append(d_hat.copy())
    else:
        sub = cfg.euler_substeps
        hs = period_s / sub
        per_sub = npp // sub
        for i in range(P):
            for q in range(sub):
                integral = np.zeros(K)
                j0 = i * npp + q * per_sub
                for j in range(j0, j0 + per_sub):
                    integral[j] += 0.5 * h
                    integral[j + 1] += 0.5 * h
                x_t = (1.0 - a * hs) * x_t + hs * d_hat - integral
            d_hat = -gain * x_t
            d_hats.append(d_hat.copy())
    held = d_hats[P - 1]  # estimate held on [(P-1)T, PT)
    eval_idx = np.arange((P - 1) * npp, P * npp + 1)
    weights = np.tile(held, (len(eval_idx), 1))
    weights[np.arange(len(eval_idx)), eval_idx] -= 1.0
    src = "paper PC law, exact predictor" if cfg.euler_substeps == 0 else f"paper PC law, Euler ×{cfg.euler_substeps}"
    return ErrorMaps(knots, knots[eval_idx], np.empty((len(eval_idx), 0, 0)), True, weights, src)


def _pl_integral(d_knots: np.ndarray, h: float) -> np.ndarray:
    """Cumulative ``∫_0^{t_k} d`` of a piecewise-linear trajectory at every knot, shape ``(K, n)``."""
    inc = 0.5 * h * (d_knots[1:] + d_knots[:-1])
    return np.vstack([np.zeros((1, d_knots.shape[1])), np.cumsum(inc, axis=0)])


def probe_observer_maps(
    make_observer: Callable[[], Any],
    *,
    state_dim: int,
    control_dim: int,
    update_dt_ns: int,
    period_s: float,
    cfg: ReachabilityConfig,
    knots_per_update: int = 2,
) -> ErrorMaps:
    """Error maps of a real :class:`~resdob.core.DisturbanceObserver`, by probing.

    ``make_observer()`` must build an observer on a *zero* nominal model
    (``f = 0, g = 0``), so that the measured state is ``x(t) = ∫_0^t d`` exactly and
    the observer's output is linear in the knot values: one run per knot and
    channel gives one column. The error is read after every update of the last
    period, and between updates at the intermediate knots (the estimate is held).
    """
    if update_dt_ns <= 0 or knots_per_update < 1:
        raise InvalidInputError("probe_observer_maps: update_dt_ns > 0 and knots_per_update ≥ 1 required")
    dt_s = update_dt_ns * 1e-9
    updates_per_period = round(period_s / dt_s)
    if updates_per_period < 1 or abs(updates_per_period * dt_s - period_s) > 1e-9:
        raise InvalidInputError(f"probe_observer_maps: T={period_s} s is not a multiple of the update step {dt_s} s")
    P = cfg.periods
    n_updates = P * updates_per_period
    K = n_updates * knots_per_update + 1
    h = dt_s / knots_per_update
    knots = np.arange(K) * h
    window = np.arange((P - 1) * updates_per_period * knots_per_update, K)
    # At an update knot the estimate changes: the supremum over the hold interval
    # that ends there is reached from the left (old estimate), the next one starts
    # with the new estimate; evaluate both ("left" and "at" values).
    E = 2 * len(window)
    maps = np.zeros((E, state_dim, K * state_dim))
    u0 = np.zeros(control_dim)
    for k in range(K):
        for i in range(state_dim):
            d = np.zeros((K, state_dim))
            d[k, i] = 1.0
            x = _pl_integral(d, h)
            obs = make_observer()
            obs.reset(0, np.zeros(state_dim))
            left = np.zeros((K, state_dim))
            at = np.zeros((K, state_dim))
            held = np.zeros(state_dim)
            for kk in range(K):
                left[kk] = held
                if kk > 0 and kk % knots_per_update == 0:
                    est = obs.update((kk // knots_per_update) * update_dt_ns, x[kk], u0)
                    if est.fault is not None:
                        raise InvalidInputError(f"probe_observer_maps: observer faulted while probing: {est.fault}")
                    held = np.asarray(est.d_hat, dtype=np.float64)
                at[kk] = held
            col = k * state_dim + i
            maps[: len(window), :, col] = left[window] - d[window]
            maps[len(window) :, :, col] = at[window] - d[window]
    iso, w = _isotropic_weights(maps, state_dim)
    eval_times = np.concatenate([knots[window], knots[window]])
    return ErrorMaps(knots, eval_times, maps, iso, w, "project observer (probed)")


def _isotropic_weights(maps: np.ndarray, n: int, tol: float = 1e-9) -> tuple[bool, np.ndarray | None]:
    E, _, Kn = maps.shape
    K = Kn // n
    blocks = maps.reshape(E, n, K, n)  # [e, out, knot, in]
    w = blocks[:, 0, :, 0]
    ident = np.einsum("ek,ij->eikj", w, np.eye(n))
    scale = max(1.0, float(np.max(np.abs(maps))))
    if np.max(np.abs(blocks - ident)) <= tol * scale:
        return True, w
    return False, None


def _make_solver(name: str) -> Any:
    from pydrake.solvers import ClarabelSolver, ClpSolver, ScsSolver

    return {"clp": ClpSolver, "clarabel": ClarabelSolver, "scs": ScsSolver}[name]()


def _new_program() -> Any:
    """A fresh Drake ``MathematicalProgram`` (typed ``Any``: pydrake's stubs reject plain float arrays)."""
    from pydrake.solvers import MathematicalProgram

    return MathematicalProgram()


class _ScalarLP:
    """``max w·δ  s.t. |δ_k| ≤ θ, |δ_{k+1} − δ_k| ≤ η·h``, built once, cost updated per call."""

    def __init__(self, K: int, theta: float, eta_h: float, solver_name: str) -> None:
        self.prog: Any = _new_program()
        self.d: Any = self.prog.NewContinuousVariables(K, "d")
        self.prog.AddBoundingBoxConstraint(-theta, theta, self.d)
        if K > 1:
            A = np.zeros((K - 1, K))
            A[np.arange(K - 1), np.arange(K - 1)] = -1.0
            A[np.arange(K - 1), np.arange(1, K)] = 1.0
            self.prog.AddLinearConstraint(A, -eta_h * np.ones(K - 1), eta_h * np.ones(K - 1), self.d)
        self.cost = self.prog.AddLinearCost(np.zeros(K), 0.0, self.d)
        self.solver = _make_solver("clp" if solver_name == "clp" else solver_name)

    def solve(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        self.cost.evaluator().UpdateCoefficients(-w, 0.0)
        res = self.solver.Solve(self.prog)
        if not res.is_success():
            raise InvalidInputError(f"DOB reachability LP failed: {res.get_solution_result()}")
        d = np.asarray(res.GetSolution(self.d))
        return float(w @ d), d


class _VectorSOCP:
    """``max c·(M vec D)  s.t. ‖D_k‖ ≤ θ, ‖D_{k+1} − D_k‖ ≤ η·h`` (Lorentz cones)."""

    def __init__(self, K: int, n: int, theta: float, eta_h: float, solver_name: str) -> None:
        self.prog: Any = _new_program()
        self.D: Any = self.prog.NewContinuousVariables(K, n, "D")
        for k in range(K):
            self.prog.AddLorentzConeConstraint(np.r_[theta, self.D[k]])
        for k in range(K - 1):
            diff = self.D[k + 1] - self.D[k]
            self.prog.AddLorentzConeConstraint(np.r_[eta_h, diff])
        self.vec = self.D.reshape(-1)
        self.cost = self.prog.AddLinearCost(np.zeros(K * n), 0.0, self.vec)
        self.solver = _make_solver("clarabel" if solver_name == "clp" else solver_name)

    def solve(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        self.cost.evaluator().UpdateCoefficients(-w, 0.0)
        res = self.solver.Solve(self.prog)
        if not res.is_success():
            raise InvalidInputError(f"DOB reachability SOCP failed: {res.get_solution_result()}")
        D = np.asarray(res.GetSolution(self.D)).reshape(self.D.shape)
        return float(w @ D.reshape(-1)), D


def worst_case_error(
    maps: ErrorMaps,
    dist: DisturbanceClass,
    *,
    period_s: float,
    a: float,
    gamma: float,
    cfg: ReachabilityConfig,
    label: str = "",
    seed: int = 0,
) -> DobReachResult:
    """Maximise ``‖e(t)‖₂`` over the discretised class at every evaluation time.

    Returns the attained worst case (a trajectory of the class achieves it, kept
    in ``worst_trajectory`` with shape ``(K, n)``), a certified upper bound over
    the discretised class, and whether both stay within ``γ(T)``.
    """
    n, K = dist.state_dim, len(maps.knot_times_s)
    eta_h = dist.eta * maps.step_s
    t0 = time.perf_counter()
    best, best_t, best_traj = -math.inf, 0.0, np.zeros((K, n))
    upper = 0.0
    if maps.isotropic:
        assert maps.weights is not None
        lp = _ScalarLP(K, dist.theta, eta_h, cfg.solver)
        solver = lp.solver.solver_id().name()
        direction = np.zeros(n)
        direction[0] = 1.0
        for e, w in enumerate(maps.weights):
            # |w·δ|: the class is symmetric (δ → −δ), so max w·δ is max |w·δ|
            val, d = lp.solve(w)
            if val > best:
                best, best_t, best_traj = val, float(maps.eval_times_s[e]), np.outer(d, direction)
        upper = best
    else:
        socp = _VectorSOCP(K, n, dist.theta, eta_h, cfg.solver)
        solver = socp.solver.solver_id().name()
        rng = np.random.default_rng(seed)
        dirs = [np.eye(n)[i] for i in range(n)] + [v / np.linalg.norm(v) for v in rng.normal(size=(cfg.directions, n))]
        for e, M in enumerate(maps.maps):
            chan = np.zeros(n)
            for i in range(n):
                chan[i], _ = socp.solve(M[i])
            upper = max(upper, float(np.linalg.norm(chan)))
            for c in dirs:
                val, D = socp.solve(c @ M)
                if val > best:
                    best, best_t, best_traj = val, float(maps.eval_times_s[e]), D
    elapsed = time.perf_counter() - t0
    holds = best <= gamma * (1 + cfg.rel_tol) + 1e-12
    return DobReachResult(
        label=label,
        state_dim=n,
        period_s=period_s,
        a=a,
        theta=dist.theta,
        eta=dist.eta,
        gamma=gamma,
        worst_error=max(best, 0.0),
        upper_bound=max(upper, 0.0),
        worst_time_s=best_t,
        holds=bool(holds),
        source=maps.source,
        solver=solver,
        solve_time_s=elapsed,
        knots=K,
        worst_trajectory=best_traj,
    )


def analytic_gamma(period_s: float, a: float, theta: float, eta: float, state_dim: int) -> float:
    """The bound of Cheng et al. (NOTES §1): ``2√n·η·T + √n·(1 − e^{-aT})·θ``.

    Used only to cross-check :func:`resdob.estimation.error_bound`; the checks
    compare against the project's own function.
    """
    rn = math.sqrt(state_dim)
    return 2 * rn * eta * period_s + rn * (-math.expm1(-a * period_s)) * theta
