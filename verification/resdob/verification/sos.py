"""CBF validity under input bounds, certified by sum-of-squares programming.

Claim certified for a :class:`CbfScenario`: on a declared boundary-layer
region ``R`` of the safe set (``0 ≤ h ≤ ε``, ``ψ₁ ≥ 0``, a speed range, any
heading, any estimate ``d̂`` in a ball, any obstacle velocity up to a bound)
there is an admissible ``u ∈ [u_lo, u_hi]`` satisfying the project filter's
robust HOCBF row

    ``a(x)·u + c(x, d̂) − ‖∂ψ₁/∂x‖·γ ≥ 0``,

``a = ∂ψ₁/∂x·ĝ``, ``c = ∂ψ₁/∂x·(f̂ + d̂) + ∂ψ₁/∂t + α₂ψ₁`` (``ψ₁`` from
:class:`resdob.safety.SymbolicHOCBF`, ``d̂`` in the chain as the filter does),
so the QP is feasible without slack on ``R``.

Certificate (``method="controller"``): a polynomial control law ``u(z)`` and
Positivstellensatz multipliers such that, with ``R`` written as polynomial
inequalities ``g_i ≥ 0`` and equalities ``e_j = 0`` (``c² + s² = 1`` for the
heading, ``σ² = q`` for each square root),

    ``p(z) − ε₀ − Σ σ_i g_i − Σ λ_j e_j`` is SOS, with every ``σ_i`` SOS,

for ``p`` = the condition (times a positive monomial denominator) and for each
box side ``u_hi − u_j(z)``, ``u_j(z) − u_lo``. ``method="vertex"`` instead
certifies ``max_{u ∈ box} a·u − b ≥ ε₀`` directly, one certificate per sign
pattern of ``a``. Norms are bounded by AM-GM, ``‖w‖ ≤ (‖w‖² + κ²)/(2κ)``
(sound for any κ > 0), and ``d̂`` rows that do not reach ``ψ₁`` are eliminated
by their closed-form worst case.

Before the solve, sampled states of ``R`` (a quarter of them on its faces)
are checked pointwise with the filter's own rows (``CBFFilter.constraints``):
a state where no admissible ``u`` exists is a counterexample and the claim is
reported uncertified. After a solve, the solution is re-checked the same way,
so a solver "success" on a numerically invalid certificate is caught.

The position rows of ``d̂`` (bounded by ``θ̂_p`` on their own) and the obstacle
velocity enter the chain only through ``w = d̂_p − v_O`` (``h`` depends on
``p − c − v_O·t``), so a moving circle in any direction is the static problem
with two indeterminates ``w``, ``‖w‖ ≤ θ̂_p + V`` (the difference of two balls is
exactly that ball). To keep the program small: ``ℓ = v·s`` replaces every
product ``v·s`` (``ℓ − v·s = 0``), ``μ = 1/ρ`` (``ρμ = 1``) replaces the ``ρ``
denominators, every indeterminate is scaled to ``[−1, 1]`` and its range added
as redundant linear inequalities — exact rewrites that bring the condition to
degree 4 (a Psatz degree of 4 instead of 6).

Symmetry: the chain is evaluated on symbolic states, then the robot is placed
on the ``−X`` axis of a circle at the origin (the wall is ``y = 0``, normal
``+Y``): circles and walls are invariant under rigid motions of the world that
also rotate the heading (and the position rows of ``d̂``), and the control
bounds do not depend on position. The sampled re-checks apply random rigid
motions, so the assumption is tested against the filter itself.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from resdob.core import ControlAffineModel, InvalidInputError, option
from resdob.verification.polynomial import const_poly, var_poly
from resdob.verification.reduction import Reduced, as_expr, reduce_scenario

Geometry = Literal["circle", "moving_circle", "wall"]


@dataclass(frozen=True)
class SosConfig:
    """SOS program settings."""

    method: str = option(
        "controller", help="vertex: max over the box per sign pattern of a; controller: polynomial u(z)"
    )
    controller_degree: int = option(1, help="degree of the polynomial control law u(z) (method=controller)")
    multiplier_degree: int = option(4, help="degree cap of the SOS multipliers σ_i of the region's inequalities")
    solver: str = option("clarabel", help="SDP solver: clarabel, scs or csdp (Mosek is not available)")
    extra_degree: int = option(0, help="raise the Positivstellensatz degree by this (even) amount")
    cone: str = option("sos", help="sos (SDP), sdsos (SOCP, cheaper, more conservative) or dsos (LP)")
    strict_margin: float = option(1e-4, help="ε₀: the condition must hold with this margin (numerical safety)")
    samples: int = option(4000, help="states of R re-checked with float arithmetic after a solve")
    gram_tol: float = option(1e-6, help="Gram check: eigenvalues ≥ −tol and identity residual ≤ tol, else uncertified")
    scale: bool = option(True, help="scale each indeterminate with a known range to [-1, 1] before the solve")
    lift: bool = option(True, help="replace v·s by an indeterminate ℓ (ℓ = v·s): lowers the condition's degree")
    range_constraints: bool = option(True, help="add each indeterminate's range as (redundant) linear inequalities")
    inverse_radius: bool = option(True, help="write the condition in ρ and μ = 1/ρ (ρμ = 1) instead of ×ρᵏ")
    seed: int = option(0, help="seed of the sampled re-check")

    def __post_init__(self) -> None:
        if self.controller_degree < 0 or self.multiplier_degree < 0 or self.multiplier_degree % 2:
            raise InvalidInputError("SosConfig: controller_degree ≥ 0 and an even multiplier_degree ≥ 0")
        if self.extra_degree < 0 or self.extra_degree % 2:
            raise InvalidInputError("SosConfig: extra_degree must be even and ≥ 0")
        if self.cone not in ("sos", "sdsos", "dsos"):
            raise InvalidInputError(f"SosConfig: unknown cone {self.cone!r}")
        if self.method not in ("vertex", "controller"):
            raise InvalidInputError(f"SosConfig: unknown method {self.method!r}")
        if self.solver not in ("clarabel", "scs", "csdp"):
            raise InvalidInputError(f"SosConfig: unknown solver {self.solver!r}")
        if not (self.gram_tol > 0):
            raise InvalidInputError("SosConfig: gram_tol must be > 0")
        if self.strict_margin < 0 or self.samples < 0:
            raise InvalidInputError("SosConfig: strict_margin ≥ 0 and samples ≥ 0")


BarrierFn = Callable[[np.ndarray], Any]
"""``h(x)`` for a state array (float or symbolic); the obstacle is fixed by the scenario."""


@dataclass(frozen=True)
class CbfScenario:
    """One CBF-validity claim about the project's filter on a nominal model.

    Attributes:
        name: Label for the report.
        model: The nominal model (scalar-generic ``f``/``g``), layout ``[x, y, θ, v_x, …]``.
        geometry: ``circle`` (static disc), ``moving_circle`` (disc moving at any
            constant velocity up to ``obstacle_speed``) or ``wall`` (half-plane).
        robot_radius: ``r_p`` (m), as given to the filter.
        obstacle_radius: Disc radius (m), circles only.
        layer: ``ε``: the region is ``0 ≤ h ≤ ε`` (m).
        speed_range: ``(v_lo, v_hi)`` of ``v_x`` on the region (m/s).
        alphas: HOCBF class-K gains ``(α₁, α₂)`` (1/s), as given to the filter.
        gamma: DOB error bound ``γ`` the filter subtracts (``‖∂ψ₁/∂x‖·γ``).
        d_hat_bound: ``θ̂``: the estimate ranges over ``‖d̂‖ ≤ θ̂`` …
        d_hat_channels: … in these state rows (the others are 0).
        obstacle_speed: Bound on the obstacle's speed (moving circle), m/s.
        psi_layer: When set, the region also has ``ψ₁ ≤ psi_layer``.
        radial_motion: Moving circle only: the obstacle moves along the line of
            centres (towards or away from the robot) instead of in any direction.
        d_hat_position_bound: ``θ̂_p``: the estimate on the position rows ranges
            over ``‖(d̂_x, d̂_y)‖ ≤ θ̂_p``, independently of the other rows (the
            robot's lateral slip and wind drift that the kinematic rows do not model).
    """

    name: str
    model: ControlAffineModel
    geometry: Geometry
    robot_radius: float
    layer: float
    speed_range: tuple[float, float]
    alphas: tuple[float, float]
    gamma: float
    d_hat_bound: float = 0.0
    d_hat_channels: tuple[int, ...] = (2, 3)
    obstacle_radius: float = 0.0
    obstacle_speed: float = 0.0
    psi_layer: float | None = None
    radial_motion: bool = False
    d_hat_position_bound: float = 0.0

    def __post_init__(self) -> None:
        lo, hi = self.speed_range
        vals = (
            self.robot_radius,
            self.layer,
            *self.alphas,
            self.gamma,
            self.d_hat_bound,
            lo,
            hi,
            self.obstacle_speed,
            self.d_hat_position_bound,
        )
        if not all(math.isfinite(v) for v in vals) or self.layer <= 0 or lo > hi:
            raise InvalidInputError(f"CbfScenario {self.name}: invalid numbers")
        if len(self.alphas) != 2 or min(self.alphas) <= 0 or self.gamma < 0 or self.d_hat_bound < 0:
            raise InvalidInputError(f"CbfScenario {self.name}: need two α > 0, γ ≥ 0, θ̂ ≥ 0")
        if self.geometry not in ("circle", "moving_circle", "wall"):
            raise InvalidInputError(f"CbfScenario {self.name}: unknown geometry {self.geometry!r}")
        if self.geometry != "wall" and not (self.obstacle_radius > 0):
            raise InvalidInputError(f"CbfScenario {self.name}: circles need obstacle_radius > 0")
        if self.robot_radius < 0 or self.obstacle_speed < 0:
            raise InvalidInputError(f"CbfScenario {self.name}: robot_radius and obstacle_speed must be ≥ 0")
        n = self.model.state_dim
        if any(not 0 <= i < n for i in self.d_hat_channels):
            raise InvalidInputError(f"CbfScenario {self.name}: d_hat_channels outside the state")
        if self.d_hat_position_bound < 0:
            raise InvalidInputError(f"CbfScenario {self.name}: d_hat_position_bound must be ≥ 0")
        if self.d_hat_position_bound > 0 and {0, 1} & set(self.d_hat_channels):
            raise InvalidInputError(
                f"CbfScenario {self.name}: position rows are bounded by d_hat_position_bound, not d_hat_channels"
            )
        if self.radial_motion and (self.geometry != "moving_circle" or self.d_hat_position_bound > 0):
            raise InvalidInputError(
                f"CbfScenario {self.name}: radial_motion is for a moving circle without position-row d̂"
            )

    @property
    def clearance(self) -> float:
        """Centre distance (circle) or wall distance at which ``h = 0``."""
        return self.robot_radius + (self.obstacle_radius if self.geometry != "wall" else 0.0)

    @property
    def relative_velocity_bound(self) -> float:
        """``W`` with ``‖d̂_p − v_O‖ ≤ W``: ``θ̂_p + V`` (any direction), else ``θ̂_p``.

        The position rows of ``d̂`` and the obstacle velocity enter the chain only
        through their difference (``h`` depends on ``p − c − v_O·t``, so
        ``∂/∂t = −v_O·∂/∂p``), and the set of differences of two balls is the
        ball of the summed radii: the region over ``w = d̂_p − v_O`` is exact.
        """
        moving = self.geometry == "moving_circle" and not self.radial_motion
        return self.d_hat_position_bound + (self.obstacle_speed if moving else 0.0)

    def make_filter(self) -> Any:
        """The project's filter as the checks use it: DOB-CBF preset, no residual, these gains."""
        from resdob.safety import CBFFilter, method_preset

        cfg = method_preset("dob-cbf", alphas=tuple(self.alphas))
        return CBFFilter(self.model, robot_radius=self.robot_radius, robust=True, config=cfg)


@dataclass(frozen=True)
class SosResult:
    """Outcome of one CBF-validity check."""

    name: str
    certified: bool
    status: str
    solver: str
    controller_degree: int
    multiplier_degree: int
    solve_time_s: float
    build_time_s: float
    indeterminates: tuple[str, ...]
    assumptions: tuple[str, ...]
    samples_checked: int
    samples_violated: int
    min_sampled_margin: float
    controller: tuple[str, ...] = field(default=())
    psatz_degree: int = 0
    gram_min_eigenvalue: float = math.nan
    """Smallest eigenvalue over every Gram matrix of the solution (checked in code, ≥ −gram_tol)."""
    identity_residual: float = math.nan
    """Largest coefficient of ``p − mᵀQm`` over the SOS constraints (checked in code, ≤ gram_tol)."""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {
            "name": self.name,
            "certified": self.certified,
            "status": self.status,
            "solver": self.solver,
            "certificate_degree": {
                "controller": self.controller_degree,
                "multipliers": self.multiplier_degree,
                "psatz": self.psatz_degree,
            },
            "solve_time_s": self.solve_time_s,
            "build_time_s": self.build_time_s,
            "indeterminates": list(self.indeterminates),
            "assumptions": list(self.assumptions),
            "samples_checked": self.samples_checked,
            "samples_violated": self.samples_violated,
            "min_sampled_margin": self.min_sampled_margin,
            "controller": list(self.controller),
            "gram_min_eigenvalue": self.gram_min_eigenvalue,
            "identity_residual": self.identity_residual,
        }


# ---------------------------------------------------------------------------
# symbolic HOCBF terms
# ---------------------------------------------------------------------------


@dataclass
class HocbfTerms:
    """Symbolic terms of one robust HOCBF constraint ``a·u + b₀ + w·d̂ − ‖w‖γ ≥ 0``."""

    h: Any
    psi1: Any
    a: np.ndarray
    b0: Any
    w: np.ndarray


def _jac(expr: Any, xs: np.ndarray) -> np.ndarray:
    e = as_expr(expr)
    return np.array([e.Differentiate(v) for v in xs], dtype=object)


def hocbf_terms(
    model: ControlAffineModel,
    barrier: BarrierFn,
    xs: np.ndarray,
    *,
    lambda1: float,
    lambda2: float,
    drift_offset: np.ndarray | None = None,
    margin_gradient: str = "psi",
) -> HocbfTerms:
    """Relative-degree-2 HOCBF terms of ``barrier`` on ``model``, symbolically.

    ``drift_offset`` is added to ``f`` (``−v_O`` on the position rows for a moving
    obstacle, whose relative position then evolves as ``ṗ − v_O``).
    """

    f = np.asarray(model.f(xs), dtype=object)
    g = np.asarray(model.g(xs), dtype=object)
    if drift_offset is not None:
        f = f + drift_offset
    h = as_expr(barrier(xs))
    dh = _jac(h, xs)
    lgh = dh @ g
    rng = np.random.default_rng(0)
    for j, e in enumerate(lgh):
        e = as_expr(e)
        probe = [
            e.Evaluate(
                {v: float(val) for v, val in zip(e.GetVariables(), rng.uniform(0.3, 1.7, len(e.GetVariables())))}
            )
            for _ in range(5)
        ]
        if not np.allclose(probe, 0.0, atol=1e-12):
            raise InvalidInputError(f"hocbf_terms: L_g h[{j}] = {e} ≠ 0: the barrier is not relative degree 2")
    lfh = dh @ f
    psi1 = lfh + lambda1 * h
    dpsi = _jac(psi1, xs)
    a = dpsi @ g
    b0 = dpsi @ f + lambda2 * psi1
    w = dpsi if margin_gradient == "psi" else _jac(lfh, xs)
    return HocbfTerms(h=h, psi1=psi1, a=a, b0=b0, w=w)


# ---------------------------------------------------------------------------
# the certificate program
# ---------------------------------------------------------------------------


def _normalised(p: Any) -> Any:
    """``p`` scaled so its largest coefficient has magnitude 1 (same sign, better conditioning)."""
    coefs = [abs(float(c.Evaluate())) for c in p.monomial_to_coefficient_map().values() if c.GetVariables().size() == 0]
    big = max(coefs, default=0.0)
    return p * const_poly(1.0 / big) if big > 0 else p


def _make_solver(name: str) -> Any:
    from pydrake.solvers import ClarabelSolver, CsdpSolver, ScsSolver

    return {"clarabel": ClarabelSolver, "scs": ScsSolver, "csdp": CsdpSolver}[name]()


def _even_up(d: int) -> int:
    return d + (d % 2)


_NO_X = np.zeros(0, dtype=object)


def _eval_reduced(e: Any, vals: dict[str, np.ndarray]) -> np.ndarray:
    n = len(next(iter(vals.values())))
    return _eval_many(e, _NO_X, np.zeros((n, 0)), vals)


def _sign_part(p: Any, positive_ids: set[int]) -> Any:
    """``p`` divided by the largest monomial of positive variables dividing every term (same sign on R)."""
    import pydrake.symbolic as sym

    terms = p.monomial_to_coefficient_map()
    if not terms:
        return p
    common: dict[int, int] | None = None
    for mono in terms:
        pw = {v.get_id(): int(k) for v, k in mono.get_powers().items() if v.get_id() in positive_ids}
        common = pw if common is None else {vid: min(k, pw.get(vid, 0)) for vid, k in common.items()}
    common = {vid: k for vid, k in (common or {}).items() if k > 0}
    if not common:
        return p
    out = const_poly(0.0)
    for mono, coef in terms.items():
        m = sym.Monomial()
        for var, k in mono.get_powers().items():
            e = int(k) - common.get(var.get_id(), 0)
            if e:
                m = m * sym.Monomial(var, e)
        out = out + sym.Polynomial({m: coef})
    return out


_NUMPY_NS = {"pow": np.power, "sqrt": np.sqrt, "cos": np.cos, "sin": np.sin, "abs": np.abs, "exp": np.exp}
_COMPILED: dict[str, Any] = {}


def _eval_many(e: Any, xs: np.ndarray, X: np.ndarray, vals: dict[str, np.ndarray]) -> np.ndarray:
    """Evaluate a symbolic expression on many states (and obstacle-velocity samples), vectorised.

    The expression's text form uses only ``pow, sqrt, cos, sin, abs`` and
    variable names, so it is compiled once into a numpy expression; anything
    else falls back to Drake's own ``Evaluate`` per sample.
    """
    e = as_expr(e)
    fvars = list(e.GetVariables())
    N = len(X)
    if not fvars:
        return np.full(N, float(e.Evaluate()))
    idx = {xs[i].get_name(): i for i in range(len(xs))}
    env = {}
    for var in fvars:
        nm = var.get_name()
        env[nm] = X[:, idx[nm]] if nm in idx else np.asarray(vals[nm], dtype=np.float64)[:N]
    text = e.to_string()
    code = _COMPILED.get(text)
    if code is None and all(nm.isidentifier() for nm in env):
        try:
            code = compile(text, "<drake-expression>", "eval")
        except SyntaxError:
            code = None
        _COMPILED[text] = code
    if code is not None:
        out = eval(code, {"__builtins__": {}, **_NUMPY_NS}, env)
        return np.broadcast_to(np.asarray(out, dtype=np.float64), (N,)).copy()
    res = np.empty(N)
    for k in range(N):
        res[k] = e.Evaluate({var: float(env[var.get_name()][k]) for var in fvars})
    return res


def certify(sc: CbfScenario, cfg: SosConfig | None = None) -> SosResult:
    """Search for an SOS certificate of QP feasibility on the scenario's region."""
    import pydrake.symbolic as sym
    from pydrake.solvers import MathematicalProgram

    cfg = cfg or SosConfig()
    t0 = time.perf_counter()
    red: Reduced = reduce_scenario(sc, inverse=cfg.inverse_radius, lift=cfg.lift)
    pre = red.sample(np.random.default_rng(cfg.seed + 1), cfg.samples)
    names = tuple(v.get_name() for v in red.z)
    if len(pre["v"]):
        slack = red.pointwise(pre)
        k = int(np.argmin(slack))
        if slack[k] < 0:
            where = ", ".join(f"{key}={pre[key][k]:.4g}" for key in sorted(pre) if not key.startswith("_"))
            return SosResult(
                sc.name,
                False,
                f"no certificate: QP infeasible at a sampled state of R ({where}; max a·u − b = {slack[k]:.4g})",
                "pointwise",
                cfg.controller_degree,
                cfg.multiplier_degree,
                0.0,
                time.perf_counter() - t0,
                names,
                tuple(red.assumptions),
                len(pre["v"]),
                int(np.sum(slack < 0)),
                float(slack[k]),
            )
    # scale every indeterminate with a known range to [−1, 1] (z = mid + half·ẑ): an exact
    # change of variables that keeps the SDP's coefficients O(1)
    z_hat, fwd, back = [], {}, {}
    for v in red.z:
        lo_z, hi_z = red.ranges.get(v.get_name(), (0.0, 0.0))
        if cfg.scale and hi_z > lo_z:
            mid, half = 0.5 * (lo_z + hi_z), 0.5 * (hi_z - lo_z)
            vh = sym.Variable(v.get_name() + "_n")
            fwd[v] = mid + half * sym.Expression(vh)
            back[vh] = (sym.Expression(v) - mid) / half
            z_hat.append(vh)
        else:
            z_hat.append(v)
    zvars = sym.Variables(np.array(z_hat, dtype=object))

    def scaled(p: Any) -> Any:
        return sym.Polynomial(p.ToExpression().Substitute(fwd), zvars) if fwd else p

    # the indeterminates' ranges as (redundant) linear inequalities: implied by R, but they give
    # the low-degree multipliers more to work with
    box_sides = []
    for v in red.z:
        lo_z, hi_z = red.ranges.get(v.get_name(), (0.0, 0.0))
        if cfg.range_constraints and hi_z > lo_z:
            box_sides += [var_poly(v) - const_poly(lo_z), const_poly(hi_z) - var_poly(v)]
    seen_g = {str(gi) for gi in red.region_ineq}
    region_ineq = [scaled(gi) for gi in [*red.region_ineq, *(b for b in box_sides if str(b) not in seen_g)]]
    region_eq = [scaled(ej) for ej in red.region_eq]
    conditions = [([scaled(aj) for aj in a_nums], scaled(b_num)) for a_nums, b_num in red.conditions]
    # the sign of each a_j on R, with positive monomial factors (ρᵏ) divided out: lower degree
    positive_ids = {v.get_id() for v in red.polys.positive}
    a_signs = [[scaled(_sign_part(aj, positive_ids)) for aj in a_nums] for a_nums, _ in red.conditions]
    prog = MathematicalProgram()
    prog.AddIndeterminates(np.array(z_hat, dtype=object))
    m = sc.model.control_dim
    lo, hi = sc.model.control_bounds.lower_array, sc.model.control_bounds.upper_array
    aux = {v.get_id() for v in red.polys.new_vars}
    uvars = sym.Variables(np.array([v for v in z_hat if v.get_id() not in aux], dtype=object))
    eps = const_poly(cfg.strict_margin)
    NP = MathematicalProgram.NonnegativePolynomial
    kind = {"sos": NP.kSos, "sdsos": NP.kSdsos, "dsos": NP.kDsos}[cfg.cone]

    degrees = [0]
    grams: list[Any] = []  # every Gram matrix, checked after the solve

    def psatz(p: Any, margin: Any, extra: tuple[Any, ...] = ()) -> None:
        ineqs = [_normalised(gi) for gi in [*region_ineq, *extra]]
        deg = _even_up(max(p.TotalDegree(), *(gi.TotalDegree() for gi in [*ineqs, *region_eq]))) + cfg.extra_degree
        degrees.append(deg)
        rhs = p - margin
        for gi in ineqs:
            dm = min(deg - gi.TotalDegree(), cfg.multiplier_degree)
            dm -= dm % 2
            if dm < 0:
                continue
            if dm == 0:
                sigma = prog.NewContinuousVariables(1, "k")[0]
                prog.AddBoundingBoxConstraint(0.0, np.inf, sigma)
                rhs = rhs - gi * sym.Polynomial({sym.Monomial(): as_expr(sigma)})
                continue
            sigma, q_sigma = prog.NewSosPolynomial(zvars, dm, kind)
            grams.append(q_sigma)
            rhs = rhs - sigma * gi
        for ej in map(_normalised, region_eq):
            dm = max(deg - ej.TotalDegree(), 0)
            lam = prog.NewFreePolynomial(zvars, dm)
            rhs = rhs - lam * ej
        q_rhs, _ = prog.AddSosConstraint(rhs, kind)
        grams.append(q_rhs)

    U: list[Any] = []
    if cfg.method == "controller":
        U = [prog.NewFreePolynomial(uvars, cfg.controller_degree, f"u{j}") for j in range(m)]
        for j in range(m):
            psatz(const_poly(hi[j]) - U[j], const_poly(0.0))
            psatz(U[j] - const_poly(lo[j]), const_poly(0.0))
        for a_nums, b_num in conditions:
            p = b_num
            for j in range(m):
                p = p + a_nums[j] * U[j]
            psatz(p, eps)
    else:
        # max over the box of a·u is attained at a vertex chosen by the signs of a:
        # one certificate per sign pattern, on the part of R where a has those signs.
        for (a_nums, b_num), a_sg in zip(conditions, a_signs):
            for signs in itertools.product((1, -1), repeat=m):
                p = b_num
                extra = []
                for j, sg in enumerate(signs):
                    if a_nums[j].monomial_to_coefficient_map():
                        p = p + a_nums[j] * const_poly(hi[j] if sg > 0 else lo[j])
                        extra.append(a_sg[j] * const_poly(float(sg)))
                    elif sg < 0:
                        break  # a_j ≡ 0: one pattern suffices
                else:
                    psatz(_normalised(p), eps, tuple(extra))
    build = time.perf_counter() - t0
    solver = _make_solver(cfg.solver)
    t1 = time.perf_counter()
    res = solver.Solve(prog)
    solve_time = time.perf_counter() - t1
    status = str(res.get_solution_result()).split(".")[-1]
    if not res.is_success():
        return SosResult(
            sc.name,
            False,
            f"no certificate ({status})",
            solver.solver_id().name(),
            cfg.controller_degree,
            cfg.multiplier_degree,
            solve_time,
            build,
            names,
            tuple(red.assumptions),
            0,
            0,
            math.nan,
            psatz_degree=max(degrees),
        )
    min_eig, resid = _check_grams(prog, res, grams)
    gram_ok = min_eig >= -cfg.gram_tol and resid <= cfg.gram_tol
    # float re-check on sampled states of R, with the project's filter rows
    vals = red.sample(np.random.default_rng(cfg.seed), cfg.samples)
    N = len(vals["v"])
    z_vars = sym.Variables(np.array(red.z, dtype=object))
    u_sol = [sym.Polynomial(res.GetSolution(Uj.ToExpression()).Substitute(back), z_vars) for Uj in U]
    if cfg.method == "controller":
        Us = np.stack([_eval_reduced(p.ToExpression(), vals) for p in u_sol], axis=1) if N else np.zeros((0, m))
        margin = red.float_check(vals, Us) if N else np.zeros(0)
    else:
        margin = red.pointwise(vals) if N else np.zeros(0)
        Us = np.zeros((N, m))
    in_box = np.all((Us >= lo - 1e-6) & (Us <= hi + 1e-6), axis=1)
    bad = int(np.sum((margin < -1e-6) | ~in_box))
    certified = bad == 0 and N > 0 and gram_ok
    status_txt = (
        "certified"
        if certified
        else f"solver success but the Gram check fails (min eigenvalue {min_eig:.3g}, identity residual {resid:.3g})"
        if not gram_ok
        else f"solver success but {bad}/{N} sampled states violate"
    )
    return SosResult(
        sc.name,
        certified,
        status_txt,
        solver.solver_id().name(),
        cfg.controller_degree,
        cfg.multiplier_degree,
        solve_time,
        build,
        names,
        tuple(red.assumptions),
        N,
        bad,
        float(np.min(margin)) if N else math.nan,
        tuple(str(p.RemoveTermsWithSmallCoefficients(1e-8)) for p in u_sol),
        psatz_degree=max(degrees),
        gram_min_eigenvalue=min_eig,
        identity_residual=resid,
    )


def _check_grams(prog: Any, res: Any, grams: list[Any]) -> tuple[float, float]:
    """``(smallest Gram eigenvalue, largest coefficient residual of p = mᵀQm)`` of a solved program.

    Independent of the solver's own report: each Gram matrix is read back and its
    eigenvalues computed with numpy; the identities ``p = mᵀQm`` are the program's
    linear equality constraints (one per coefficient), evaluated at the solution.
    """
    min_eig, resid = math.inf, 0.0
    for q in grams:
        qv = np.asarray(res.GetSolution(q), dtype=np.float64)
        if qv.size:
            min_eig = min(min_eig, float(np.linalg.eigvalsh(0.5 * (qv + qv.T))[0]))
    for b in prog.linear_equality_constraints():
        ev = b.evaluator()
        r = ev.GetDenseA() @ res.GetSolution(b.variables()) - ev.lower_bound()
        if r.size:
            resid = max(resid, float(np.max(np.abs(r))))
    return (min_eig if math.isfinite(min_eig) else 0.0), resid
