"""A :class:`~resdob.verification.sos.CbfScenario` reduced to the polynomial program that :mod:`.sos` certifies.

:func:`reduce_scenario` builds the project's HOCBF chain symbolically
(:class:`resdob.safety.SymbolicHOCBF`) and reduces it in named steps:

1. :func:`_symmetry_frame` — the robot on the ``−X`` axis of a circle at the
   origin (or above the wall ``y = 0``), heading ``(c, s)``, speed ``v``, the
   estimate's rows as indeterminates;
2. :func:`_condition_terms` — ``h``, ``ψ₁``, ``a``, ``c`` and ``‖∂ψ₁/∂x‖²`` in
   that frame, with the ``d̂`` rows that only enter ``∂ψ₁/∂x·d̂`` eliminated;
3. :func:`_region` — the region ``R`` as polynomial inequalities, and the range
   of each indeterminate;
4. :func:`_conditions` — the condition's numerators over one positive
   denominator, the norm bounded by AM-GM with ``κ`` from states sampled by
5. :class:`_Sampler` — states of ``R`` drawn in reduced coordinates and
   re-checked, in world coordinates under random rigid motions, with the
   project's filter;
6. :func:`_lift_products` and :func:`_inverse_constraints` — the exact
   rewrites ``ℓ = v·s`` and ``μ = 1/ρ``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from resdob.core import InvalidInputError
from resdob.verification.polynomial import Polynomializer, common_denominator, const_poly, var_poly

if TYPE_CHECKING:
    from resdob.core import SafetyContext
    from resdob.verification.sos import CbfScenario

__all__ = ["Reduced", "as_expr", "reduce_scenario"]


def as_expr(e: Any) -> Any:
    """Any scalar (float, Variable, Expression, 0-d array) as a Drake ``Expression``."""
    import pydrake.symbolic as sym

    if isinstance(e, np.ndarray):
        e = e.reshape(()).item()
    if isinstance(e, sym.Expression):
        return e
    if isinstance(e, sym.Variable):
        return sym.Expression(e)
    return sym.Expression(float(e))


@dataclass
class Reduced:
    """The scenario after symmetry reduction and polynomialisation."""

    polys: Polynomializer
    z: list[Any]
    region_ineq: list[Any]
    region_eq: list[Any]
    conditions: list[tuple[list[Any], Any]]  # (a_j numerators, c − γ‖w‖ numerator) over one positive denominator
    sample: Callable[[np.random.Generator, int], dict[str, np.ndarray]]
    float_check: Callable[[dict[str, np.ndarray], np.ndarray], np.ndarray]
    pointwise: Callable[[dict[str, np.ndarray]], np.ndarray]
    assumptions: list[str]
    ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Known range of each indeterminate on R (used to scale them to [−1, 1])."""


def reduce_scenario(sc: CbfScenario, *, inverse: bool = False, lift: bool = True) -> Reduced:
    """Build the project's HOCBF chain symbolically and reduce it by symmetry.

    ``inverse`` adds ``μ = 1/ρ`` (``ρμ = 1``) and writes the condition as a Laurent
    polynomial in ``ρ``; ``lift`` replaces every product ``v·s`` by an indeterminate
    ``ℓ = v·s`` (the robot's velocity across the line of centres, ``ℓ − v·s = 0``),
    which lowers the condition's degree (``‖∂ψ₁/∂p‖²`` carries ``(v·s)²/ρ²``).
    """
    chain, flt = _project_chain(sc)
    frame = _symmetry_frame(sc, chain)
    terms = _condition_terms(sc, chain, frame)
    polys = Polynomializer(trig={chain.x[2]: (frame.c, frame.s)}, positive=set(frame.positive))
    region_ineq, ranges, inverses = _region(sc, frame, terms, polys, inverse)
    sampler = _Sampler(sc, chain, flt, terms.kept, terms.eliminated)
    conditions = _conditions(sc, frame, terms, polys, inverses, sampler)
    region_ineq.extend(polys.inequalities)
    seen: set[str] = set()
    region_ineq = [p for p in region_ineq if not (str(p) in seen or seen.add(str(p)))]  # type: ignore[func-returns-value]
    region_eq = list(polys.equalities)
    if lift:
        region_ineq, conditions = _lift_products(sc, frame, region_ineq, region_eq, conditions, ranges)
    _inverse_constraints(frame, inverses, ranges, region_ineq, region_eq)
    nums = [*conditions[0][0], conditions[0][1]]
    zs: dict[str, Any] = {}
    for p in [*region_ineq, *region_eq, *nums]:
        for var in p.indeterminates():
            zs[var.get_name()] = var
    z = [zs[k] for k in sorted(zs)]
    state_names = {chain.x[i].get_name() for i in range(sc.model.state_dim)}
    if any(var.get_name() in state_names for var in z):
        raise InvalidInputError(f"{sc.name}: unreduced state variables remain in the constraint")
    frame.assumptions.extend(f"aux: {note}" for note in polys.notes)
    return Reduced(
        polys,
        z,
        region_ineq,
        region_eq,
        conditions,
        sampler.sample,
        sampler.float_check,
        sampler.pointwise,
        frame.assumptions,
        ranges,
    )


def _project_chain(sc: CbfScenario) -> tuple[Any, Any]:
    """The project's relative-degree-2 chain for the scenario's geometry, and its filter."""
    from resdob.safety import SymbolicHOCBF, detect_relative_degree

    model = sc.model
    if model.state_dim < 4 or tuple(model.state_names[:4]) != ("x", "y", "theta", "v_x"):
        raise InvalidInputError(f"{sc.name}: expected the [x, y, theta, v_x, ...] layout, got {model.state_names}")
    order = detect_relative_degree(model)
    if order != 2:
        raise InvalidInputError(f"{sc.name}: the certificate handles relative degree 2, the model has {order}")
    flt = sc.make_filter()
    kind = "plane" if sc.geometry == "wall" else "circle"
    with np.errstate(all="ignore"):
        chain = SymbolicHOCBF(model, kind, 2, sc.alphas, sc.robot_radius)
    return chain, flt


@dataclass
class _Frame:
    """The symmetry frame: what each chain variable is replaced by, and the reduced indeterminates."""

    subs: dict[Any, Any]
    c: Any
    s: Any
    v: Any
    dvars: dict[int, Any]  # d̂ rows kept as indeterminates
    wvars: dict[int, Any]  # w = d̂_p − v_O, by position row
    extra: dict[str, Any]  # rho or dist, and vox
    positive: list[Any]
    assumptions: list[str]


def _symmetry_frame(sc: CbfScenario, chain: Any) -> _Frame:
    """Place the robot and the obstacle in the symmetry frame (module docstring, step 1)."""
    import pydrake.symbolic as sym

    model = sc.model
    n = model.state_dim
    xs = np.asarray(chain.x, dtype=object)
    c, s, v = sym.Variable("c"), sym.Variable("s"), sym.Variable("v")
    dvars = {i: sym.Variable(f"d{i}") for i in sc.d_hat_channels}
    subs: dict[Any, Any] = {xs[3]: sym.Expression(v), chain.t: sym.Expression(0.0)}
    for i in range(4, n):
        subs[xs[i]] = sym.Expression(0.0)
    for i in range(n):
        subs[chain.offset[i]] = sym.Expression(dvars[i]) if i in dvars else sym.Expression(0.0)
    positive: list[Any] = []
    extra: dict[str, Any] = {}
    lo, hi = sc.speed_range
    assumptions = [
        f"model {model.name}; filter = project's CBFFilter (dob-cbf preset, α = {tuple(sc.alphas)}), "
        "chain from resdob.safety.SymbolicHOCBF",
        f"region: 0 ≤ h ≤ {sc.layer} m, ψ₁ ≥ 0"
        + (f", ψ₁ ≤ {sc.psi_layer}" if sc.psi_layer is not None else "")
        + f", v_x ∈ [{lo}, {hi}] m/s, any heading (c² + s² = 1)",
        f"DOB: γ = {sc.gamma:.4g}; d̂ anywhere in ‖d̂‖ ≤ {sc.d_hat_bound:.4g} on rows {tuple(sc.d_hat_channels)}",
        f"control box {model.control_bounds.lower} … {model.control_bounds.upper}",
    ]
    if sc.geometry in ("circle", "moving_circle"):
        rho = sym.Variable("rho")
        positive.append(rho)
        extra["rho"] = rho
        subs[xs[0]] = -sym.Expression(rho)
        subs[xs[1]] = sym.Expression(0.0)
        cx, cy, cvx, cvy, cr = chain.params
        subs[cx] = sym.Expression(0.0)
        subs[cy] = sym.Expression(0.0)
        subs[cr] = sym.Expression(sc.obstacle_radius)
        if sc.geometry == "moving_circle" and sc.radial_motion:
            vox = sym.Variable("vox")
            extra["vox"] = vox
            subs[cvx], subs[cvy] = sym.Expression(vox), sym.Expression(0.0)
            assumptions.append(
                f"obstacle velocity constant over the step, ‖v_O‖ ≤ {sc.obstacle_speed} m/s along the line of centres"
            )
        else:
            # any direction: v_O enters only through w = d̂_p − v_O (see relative_velocity_bound)
            subs[cvx] = subs[cvy] = sym.Expression(0.0)
            if sc.geometry == "moving_circle":
                assumptions.append(
                    f"obstacle velocity constant over the step, ‖v_O‖ ≤ {sc.obstacle_speed} m/s, any direction"
                )
        assumptions.append(
            "symmetry: robot on the −X axis of the circle (the claim is invariant under rigid motions of the "
            "world; the sampled re-check applies random ones)"
        )
    else:
        dist = sym.Variable("dist")
        extra["dist"] = dist
        subs[xs[0]] = sym.Expression(0.0)
        subs[xs[1]] = sym.Expression(dist)
        nx_, ny_, off = chain.params
        subs[nx_], subs[ny_], subs[off] = sym.Expression(0.0), sym.Expression(1.0), sym.Expression(0.0)
        assumptions.append("symmetry: wall y = 0, safe side y ≥ 0 (re-checked under random rigid motions)")

    W = sc.relative_velocity_bound
    wvars: dict[int, Any] = {}
    if W > 0:
        # position rows of d̂ (and the obstacle velocity) as w = d̂_p − v_O, ‖w‖ ≤ W
        wvars = {0: sym.Variable("wx"), 1: sym.Variable("wy")}
        for i, wv in wvars.items():
            subs[chain.offset[i]] = sym.Expression(wv)
        assumptions.append(
            f"position rows of d̂: ‖(d̂_x, d̂_y)‖ ≤ {sc.d_hat_position_bound:.4g} m/s"
            + (
                f"; with v_O they enter the chain only as w = d̂_p − v_O, ‖w‖ ≤ θ̂_p + V = {W:.4g} "
                "(exact: h depends on p − c − v_O·t)"
                if sc.geometry == "moving_circle"
                else f" (indeterminates w, ‖w‖ ≤ {W:.4g})"
            )
        )
    return _Frame(subs, c, s, v, dvars, wvars, extra, positive, assumptions)


@dataclass
class _Terms:
    """The condition's parts in the symmetry frame (``_r``), and which ``d̂`` rows were eliminated."""

    h_r: Any
    psi_r: Any
    c_r: Any
    q_r: Any  # ‖∂ψ₁/∂x‖²
    qd_r: Any  # ‖(∂ψ₁/∂x)_eliminated‖²
    a_r: list[Any]
    qd_e: Any  # the same before the substitution (evaluated on world states)
    eliminated: tuple[int, ...]
    kept: tuple[int, ...]


def _condition_terms(sc: CbfScenario, chain: Any, frame: _Frame) -> _Terms:
    """``h``, ``ψ₁``, ``a``, ``c`` and the norms in the frame; eliminated ``d̂`` rows leave ``frame``."""
    import pydrake.symbolic as sym

    model = sc.model
    with np.errstate(all="ignore"):
        xs = np.asarray(chain.x, dtype=object)
        f = np.asarray(model.f(xs), dtype=object)
        g = np.asarray(model.g(xs), dtype=object)
    h_e, psi_e = chain.psi[0], chain.psi[1]
    grad = np.asarray(chain.grad_last, dtype=object)
    with np.errstate(all="ignore"):
        a_e = grad @ g
        c_e = grad @ (f + np.asarray(chain.offset, dtype=object)) + chain.dt_last + sc.alphas[1] * psi_e
        q_e = grad @ grad
    # d̂ rows that do not reach ψ₁ or ∂ψ₁/∂x enter the condition only through
    # ∂ψ₁/∂x·d̂ in c: their worst case over the ball is −θ̂·‖(∂ψ₁/∂x)_D‖, bounded like
    # the margin below; the other d̂ rows stay indeterminates of the program.
    chain_vars = set()
    for e in (h_e, psi_e, *grad):
        chain_vars |= {v.get_name() for v in as_expr(e).GetVariables()}
    eliminated = tuple(i for i in sc.d_hat_channels if chain.offset[i].get_name() not in chain_vars)
    kept = tuple(i for i in sc.d_hat_channels if i not in eliminated)
    subs = frame.subs
    if eliminated:
        for i in eliminated:
            subs[chain.offset[i]] = sym.Expression(0.0)
        frame.dvars = {i: frame.dvars[i] for i in kept}
        frame.assumptions.append(
            f"d̂ rows {eliminated} enter only ∂ψ₁/∂x·d̂: worst case −θ̂·‖(∂ψ₁/∂x)_rows‖ taken in closed form"
        )
    with np.errstate(all="ignore"):
        qd_e = np.sum([grad[i] * grad[i] for i in eliminated]) if eliminated else sym.Expression(0.0)

    def sub(e: Any) -> Any:
        return as_expr(e).Substitute(subs)

    return _Terms(
        h_r=sub(h_e),
        psi_r=sub(psi_e),
        c_r=sub(c_e),
        q_r=sub(q_e),
        qd_r=sub(qd_e),
        a_r=[sub(aj) for aj in a_e],
        qd_e=qd_e,
        eliminated=eliminated,
        kept=kept,
    )


def _region(
    sc: CbfScenario, frame: _Frame, terms: _Terms, polys: Polynomializer, inverse: bool
) -> tuple[list[Any], dict[str, tuple[float, float]], dict[int, Any]]:
    """``R`` as polynomial inequalities, each indeterminate's range, and the inverses ``μ = 1/ρ`` to use."""
    import pydrake.symbolic as sym

    lo, hi = sc.speed_range
    W = sc.relative_velocity_bound
    extra, wvars, dvars = frame.extra, frame.wvars, frame.dvars
    region_ineq: list[Any] = []
    # μ = 1/ρ as an indeterminate (ρμ = 1): the condition's ρ-denominators become powers of μ
    inverses: dict[int, Any] = {}
    ranges: dict[str, tuple[float, float]] = {"c": (-1.0, 1.0), "s": (-1.0, 1.0), "v": (lo, hi)}
    if "rho" in extra and inverse:
        rho_v, mu_v = extra["rho"], sym.Variable("mu")
        inverses[rho_v.get_id()] = mu_v
        r_lo, r_hi = sc.clearance, sc.clearance + sc.layer
        ranges["rho"], ranges["mu"] = (r_lo, r_hi), (1.0 / r_hi, 1.0 / r_lo)
    if "dist" in extra:
        ranges["dist"] = (sc.robot_radius, sc.robot_radius + sc.layer)
    if "vox" in extra:
        ranges["vox"] = (-sc.obstacle_speed, sc.obstacle_speed)
    for wv in wvars.values():
        ranges[wv.get_name()] = (-W, W)
    for dv in dvars.values():
        ranges[dv.get_name()] = (-sc.d_hat_bound, sc.d_hat_bound)
    h_frac = polys.fraction(terms.h_r)  # positive denominator: the numerator has the sign of h
    region_ineq += [h_frac.num, const_poly(sc.layer) * h_frac.den - h_frac.num]
    psi_frac = polys.fraction(terms.psi_r)
    region_ineq.append(psi_frac.num)
    if sc.psi_layer is not None:
        region_ineq.append(const_poly(sc.psi_layer) * psi_frac.den - psi_frac.num)
    region_ineq += [var_poly(frame.v) - const_poly(lo), const_poly(hi) - var_poly(frame.v)]
    if dvars:
        ball = const_poly(sc.d_hat_bound**2)
        for dv in dvars.values():
            ball = ball - var_poly(dv) * var_poly(dv)
        region_ineq.append(ball)
    if sc.geometry == "moving_circle" and sc.radial_motion:
        region_ineq.append(const_poly(sc.obstacle_speed**2) - var_poly(extra["vox"]) * var_poly(extra["vox"]))
    if wvars:
        # the components of w that reach the condition (a wall's tangential one does not: the
        # ball's projection on the others is the same ball, so dropping it is exact)
        used = set()
        for e in (terms.h_r, terms.psi_r, terms.c_r, terms.q_r, terms.qd_r, *terms.a_r):
            used |= {var.get_name() for var in as_expr(e).GetVariables()}
        reaching = {i: wv for i, wv in wvars.items() if wv.get_name() in used}
        if reaching:
            ball_w = const_poly(W**2)
            for wv in reaching.values():
                ball_w = ball_w - var_poly(wv) * var_poly(wv)
            region_ineq.append(ball_w)
    if "rho" in extra:
        region_ineq.append(var_poly(extra["rho"]) - const_poly(sc.clearance))
    return region_ineq, ranges, inverses


def _conditions(
    sc: CbfScenario,
    frame: _Frame,
    terms: _Terms,
    polys: Polynomializer,
    inverses: dict[int, Any],
    sampler: _Sampler,
) -> list[tuple[list[Any], Any]]:
    """The HOCBF condition ``a·u + c − γ‖w‖ ≥ 0`` as numerators over one positive denominator.

    ``‖w‖ ≤ (‖w‖² + κ²)/(2κ)`` for any ``κ > 0``, tight at ``‖w‖ = κ``; ``κ`` =
    geometric mean of the extreme ``‖w‖`` sampled on ``R``, which minimises the
    worst-case loss ``(‖w‖ − κ)²/(2κ)``.
    """
    probe = sampler.sample(np.random.default_rng(12345), 300)
    if len(probe["v"]) == 0:
        raise InvalidInputError(f"{sc.name}: the declared region is empty (no sampled state satisfies it)")
    *_, GN = sampler.rows(probe)
    kappa = float(np.sqrt(max(GN.min(), 1e-6) * max(GN.max(), 1e-6)))
    margin = sc.gamma * (terms.q_r + kappa**2) / (2 * kappa)
    if terms.eliminated and sc.d_hat_bound > 0:
        qd = np.sqrt(np.maximum(sampler.eval_probe(terms.qd_e, probe), 0.0))
        kd = float(np.sqrt(max(qd.min(), 1e-6) * max(qd.max(), 1e-6)))
        margin = margin + sc.d_hat_bound * (terms.qd_r + kd**2) / (2 * kd)
        frame.assumptions.append(f"‖(∂ψ₁/∂x)_rows‖ bounded the same way, κ_d = {kd:.4g}")
    fr_a = [polys.fraction(aj) for aj in terms.a_r]
    fr_b = polys.fraction(terms.c_r - margin)
    nums, den = common_denominator([*fr_a, fr_b])
    if inverses:
        # N/ρᵏ = N·μᵏ with ρμ = 1: a Laurent polynomial in ρ, of lower degree than N
        nums = [_times_inverse_power(p, den, inverses) for p in nums]
    if sc.gamma > 0:
        frame.assumptions.append(f"margin bound ‖∂ψ₁/∂x‖ ≤ (‖·‖² + κ²)/(2κ), κ = {kappa:.4g} (sound; tight at κ)")
    return [(nums[:-1], nums[-1])]


def _lift_products(
    sc: CbfScenario,
    frame: _Frame,
    region_ineq: list[Any],
    region_eq: list[Any],
    conditions: list[tuple[list[Any], Any]],
    ranges: dict[str, tuple[float, float]],
) -> tuple[list[Any], list[tuple[list[Any], Any]]]:
    """``ℓ = v·s`` in the region and the condition; the region keeps ``ℓ`` only where it appears."""
    import pydrake.symbolic as sym

    v, s = frame.v, frame.s
    ell = sym.Variable("ell")
    lifted = [_lift(p, v, s, ell) for p in region_ineq]
    conditions = [([_lift(p, v, s, ell) for p in a_nums], _lift(b_num, v, s, ell)) for a_nums, b_num in conditions]
    nums = [*conditions[0][0], conditions[0][1]]
    if any(ell.get_name() in {x.get_name() for x in p.indeterminates()} for p in [*lifted, *nums]):
        region_ineq = lifted
        region_eq.append(var_poly(ell) - var_poly(v) * var_poly(s))
        lo, hi = sc.speed_range
        v_max = max(abs(lo), abs(hi))  # |ℓ| = |v·s| ≤ max |v|
        ranges["ell"] = (-v_max, v_max)
        region_ineq.append(const_poly(v_max * v_max) - var_poly(ell) * var_poly(ell))
        frame.assumptions.append("ℓ = v·s as an indeterminate (ℓ − v·s = 0; |ℓ| ≤ max |v|)")
    return region_ineq, conditions


def _inverse_constraints(
    frame: _Frame,
    inverses: dict[int, Any],
    ranges: dict[str, tuple[float, float]],
    region_ineq: list[Any],
    region_eq: list[Any],
) -> None:
    """``ρμ = 1`` and ``μ``'s range, for each inverse in use (appended in place)."""
    for rid, mu_v in inverses.items():
        rho_v = next(var for var in frame.extra.values() if var.get_id() == rid)
        (m_lo, m_hi) = ranges[mu_v.get_name()]
        region_eq.append(var_poly(rho_v) * var_poly(mu_v) - const_poly(1.0))
        region_ineq += [var_poly(mu_v) - const_poly(m_lo), const_poly(m_hi) - var_poly(mu_v)]
        frame.assumptions.append(f"μ = 1/{rho_v.get_name()} as an indeterminate ({rho_v.get_name()}·μ = 1)")


class _Sampler:
    """States of ``R`` in reduced coordinates, re-checked with the project's filter in world coordinates.

    Each draw carries a random rigid motion of the world (``_rot``, ``_tx``,
    ``_ty``), so the re-check exercises the symmetry assumption against the
    filter itself.
    """

    def __init__(
        self, sc: CbfScenario, chain: Any, flt: Any, kept: tuple[int, ...], eliminated: tuple[int, ...]
    ) -> None:
        self._sc = sc
        self._chain = chain
        self._flt = flt
        self._n = sc.model.state_dim
        self._kept = kept
        self._eliminated = eliminated
        self._names_d = [f"d{i}" for i in kept]
        self._lo_u = sc.model.control_bounds.lower_array
        self._hi_u = sc.model.control_bounds.upper_array

    def draw(self, rng: np.random.Generator, M: int) -> dict[str, np.ndarray]:
        """``M`` raw draws (not yet restricted to ``R``), weighted towards its faces and corner."""
        sc = self._sc
        lo, hi = sc.speed_range
        W = sc.relative_velocity_bound
        spec_kind = sc.geometry
        names_d = self._names_d
        vals: dict[str, np.ndarray] = {}
        ang = rng.uniform(-np.pi, np.pi, M)
        vals["c"], vals["s"] = np.cos(ang), np.sin(ang)
        vals["v"] = rng.uniform(lo, hi, M)
        key = "dist" if spec_kind == "wall" else "rho"
        vals[key] = sc.clearance + rng.uniform(0.0, sc.layer, M)
        # a quarter of the draws on the region's faces, where counterexamples live:
        # h = 0, the slowest speed, headings along/across the boundary
        face = rng.uniform(size=M) < 0.25
        vals[key][face] = sc.clearance
        vals["v"][rng.uniform(size=M) < 0.25] = lo
        axis = rng.uniform(size=M) < 0.15
        ang_axis = rng.integers(0, 4, M) * (np.pi / 2)
        vals["c"][axis], vals["s"][axis] = np.cos(ang_axis[axis]), np.sin(ang_axis[axis])
        if names_d:
            u = rng.normal(size=(M, len(names_d)))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            r = sc.d_hat_bound * rng.uniform(0, 1, M) ** (1.0 / len(names_d))
            for k, nm in enumerate(names_d):
                vals[nm] = u[:, k] * r
        vals["vox"], vals["voy"] = np.zeros(M), np.zeros(M)
        if spec_kind == "moving_circle":
            if sc.radial_motion:
                vals["vox"] = rng.uniform(-sc.obstacle_speed, sc.obstacle_speed, M)
            else:
                vals["vox"], vals["voy"] = _disc(rng, M, sc.obstacle_speed)
        vals["dpx"], vals["dpy"] = (
            _disc(rng, M, sc.d_hat_position_bound) if sc.d_hat_position_bound > 0 else (0 * ang, 0 * ang)
        )
        if W > 0:
            # a tenth at R's corner: h = 0, v = v_lo, d̂_p and −v_O aligned on their rims (‖w‖ = θ̂_p + V)
            corner = rng.uniform(size=M) < 0.1
            b = rng.uniform(-np.pi, np.pi, M)[corner]
            vals[key][corner], vals["v"][corner] = sc.clearance, lo
            on_axis = corner & (rng.uniform(size=M) < 0.5)  # and half of those along/across the boundary
            vals["c"][on_axis], vals["s"][on_axis] = np.cos(ang_axis[on_axis]), np.sin(ang_axis[on_axis])
            vals["dpx"][corner] = sc.d_hat_position_bound * np.cos(b)
            vals["dpy"][corner] = sc.d_hat_position_bound * np.sin(b)
            if spec_kind == "moving_circle":
                vals["vox"][corner] = -sc.obstacle_speed * np.cos(b)
                vals["voy"][corner] = -sc.obstacle_speed * np.sin(b)
        # the reduced coordinates of the program: w = d̂_p − v_O in the symmetry frame, μ = 1/ρ
        vals["wx"], vals["wy"] = vals["dpx"] - vals["vox"], vals["dpy"] - vals["voy"]
        if key == "rho":
            vals["mu"] = 1.0 / vals["rho"]
        vals["ell"] = vals["v"] * vals["s"]
        # a random rigid motion of the world, to exercise the symmetry assumption
        vals["_rot"] = rng.uniform(-np.pi, np.pi, M)
        vals["_tx"] = rng.uniform(-2.0, 2.0, M)
        vals["_ty"] = rng.uniform(-2.0, 2.0, M)
        return vals

    def world(self, vals: dict[str, np.ndarray], k: int) -> tuple[np.ndarray, SafetyContext]:
        """Draw ``k`` as a world state and a context (spec and estimate) for the project's filter."""
        from resdob.core import Circle, DisturbanceEstimate, HalfPlane, MovingCircle, SafetyContext

        sc = self._sc
        spec_kind = sc.geometry
        n = self._n
        al = float(vals["_rot"][k])
        R = np.array([[math.cos(al), -math.sin(al)], [math.sin(al), math.cos(al)]])
        t = np.array([vals["_tx"][k], vals["_ty"][k]])
        x = np.zeros(n)
        p = np.array([-vals["rho"][k], 0.0]) if spec_kind != "wall" else np.array([0.0, vals["dist"][k]])
        x[0:2] = R @ p + t
        x[2] = math.atan2(vals["s"][k], vals["c"][k]) + al
        x[3] = vals["v"][k]
        d = np.zeros(n)
        for i, nm in zip(self._kept, self._names_d):
            d[i] = vals[nm][k]
        if sc.d_hat_position_bound > 0:
            d[0:2] = np.array([vals["dpx"][k], vals["dpy"][k]])
        d[0:2] = R @ d[0:2]  # position rows rotate with the world; heading/speed rows do not
        spec: Any
        if spec_kind == "wall":
            nrm = R @ np.array([0.0, 1.0])
            spec = HalfPlane((float(nrm[0]), float(nrm[1])), float(nrm @ t))
        elif spec_kind == "moving_circle":
            vo = R @ np.array([vals["vox"][k], vals["voy"][k]])
            spec = MovingCircle((float(t[0]), float(t[1])), (float(vo[0]), float(vo[1])), sc.obstacle_radius)
        else:
            spec = Circle((float(t[0]), float(t[1])), sc.obstacle_radius)
        eliminated = self._eliminated
        if eliminated and sc.d_hat_bound > 0:
            # worst case over ‖d̂_E‖ ≤ θ̂ of ∂ψ₁/∂x·d̂ (these rows do not change the gradient)
            _, grad_k, _ = self._chain.evaluate(x, spec, d)
            gE = grad_k[list(eliminated)]
            nE = float(np.linalg.norm(gE))
            if nE > 0:
                d[list(eliminated)] = -sc.d_hat_bound * gE / nE
        est = DisturbanceEstimate(t_ns=0, d_hat=d, bound=sc.gamma)
        return x, SafetyContext(specs=(spec,), disturbance=est)

    def rows(self, vals: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
        """``(a, b, h, ψ₁, ‖∂ψ₁/∂x‖)`` of the project filter's row at each draw."""
        N = len(vals["v"])
        A = np.zeros((N, self._sc.model.control_dim))
        B, H, PSI, GN = (np.zeros(N) for _ in range(4))
        for k in range(N):
            x, ctx = self.world(vals, k)
            cs = self._flt.constraints(x, ctx)
            A[k], B[k], H[k], PSI[k], GN[k] = (
                cs.a[0, 0],
                cs.b[0, 0],
                cs.barriers[0, 0],
                cs.psi_last[0, 0],
                cs.grad_norm[0, 0],
            )
        return A, B, H, PSI, GN

    def eval_probe(self, e: Any, vals: dict[str, np.ndarray]) -> np.ndarray:
        """Evaluate a chain expression (state, offset, parameters) at sampled world states."""
        chain = self._chain
        e = as_expr(e)
        out = np.empty(len(vals["v"]))
        for k in range(len(out)):
            x, ctx = self.world(vals, k)
            spec = ctx.specs[0]
            env: dict[str, float] = {chain.t.get_name(): 0.0}
            for var, val in zip(chain.x, x):
                env[var.get_name()] = float(val)
            d = np.asarray(ctx.disturbance.d_hat) if ctx.disturbance is not None else np.zeros(self._n)
            for var, val in zip(chain.offset, d):
                env[var.get_name()] = float(val)
            for var, val in zip(chain.params, chain.spec_params(spec)):
                env[var.get_name()] = float(val)
            fv = list(e.GetVariables())
            out[k] = e.Evaluate({var: env[var.get_name()] for var in fv}) if fv else float(e.Evaluate())
        return out

    def sample(self, rng: np.random.Generator, N: int) -> dict[str, np.ndarray]:
        """Rejection-sample ``N`` states of R (reduced coordinates + the rigid motion)."""
        sc = self._sc
        chosen: dict[str, list[np.ndarray]] = {}
        got = 0
        for _ in range(40):
            if got >= N:
                break
            vals = self.draw(rng, 2 * N)
            _, _, H, PSI, _ = self.rows(vals)
            keep = (H >= 0) & (sc.layer >= H) & (PSI >= 0)
            if sc.psi_layer is not None:
                keep &= sc.psi_layer >= PSI
            for key, arr in vals.items():
                chosen.setdefault(key, []).append(arr[keep])
            got += int(keep.sum())
        return {key: np.concatenate(arrs)[:N] for key, arrs in chosen.items()}

    def float_check(self, vals: dict[str, np.ndarray], U: np.ndarray) -> np.ndarray:
        """``a·u − b`` of the project's filter row at each sampled state for control ``U``."""
        A, B, *_ = self.rows(vals)
        return np.sum(A * U, axis=1) - B

    def pointwise(self, vals: dict[str, np.ndarray]) -> np.ndarray:
        """``max_{u ∈ box} a·u − b`` per sampled state: < 0 means the QP is infeasible there."""
        A, B, *_ = self.rows(vals)
        return np.sum(np.maximum(A * self._lo_u, A * self._hi_u), axis=1) - B


def _disc(rng: np.random.Generator, M: int, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """``M`` points uniform in the disc, a quarter on its rim (the worst cases are there)."""
    r = radius * np.sqrt(rng.uniform(0, 1, M))
    r[rng.uniform(size=M) < 0.25] = radius
    b = rng.uniform(-np.pi, np.pi, M)
    return r * np.cos(b), r * np.sin(b)


def _lift(p: Any, a: Any, b: Any, ab: Any) -> Any:
    """``p`` with each ``aⁱbʲ`` written ``ab^min(i,j)·a^(i−k)·b^(j−k)``: exact where ``ab = a·b``."""
    import pydrake.symbolic as sym

    out = const_poly(0.0)
    for mono, coef in p.monomial_to_coefficient_map().items():
        pw = {v.get_id(): (v, int(k)) for v, k in mono.get_powers().items()}
        i = pw.get(a.get_id(), (a, 0))[1]
        j = pw.get(b.get_id(), (b, 0))[1]
        k = min(i, j)
        m = sym.Monomial()
        for vid, (var, e) in pw.items():
            if vid in (a.get_id(), b.get_id()):
                e -= k
            if e:
                m = m * sym.Monomial(var, e)
        if k:
            m = m * sym.Monomial(ab, k)
        out = out + sym.Polynomial({m: coef})
    return out


def _times_inverse_power(p: Any, den: Any, inverses: dict[int, Any]) -> Any:
    """``p / den`` for a monomial ``den`` of variables with inverses ``μ = 1/ρ``, as a polynomial.

    Each ``ρⁱ / ρᵏ`` becomes ``ρ^(i−k)`` or ``μ^(k−i)``: exact on the region, where ``ρμ = 1``.
    """
    import pydrake.symbolic as sym

    ((dmono, dcoef),) = den.monomial_to_coefficient_map().items()
    scale = 1.0 / float(dcoef.Evaluate())
    dpow = {v.get_id(): (v, int(k)) for v, k in dmono.get_powers().items()}
    if any(vid not in inverses for vid in dpow):
        raise InvalidInputError(f"denominator {den} has a variable without an inverse")
    out = const_poly(0.0)
    for mono, coef in p.monomial_to_coefficient_map().items():
        pw = {v.get_id(): (v, int(k)) for v, k in mono.get_powers().items()}
        m = sym.Monomial()
        for vid, (v, k) in pw.items():
            if vid not in dpow:
                m = m * sym.Monomial(v, k)
        for vid, (v, kd) in dpow.items():
            i = pw[vid][1] if vid in pw else 0
            if i > kd:
                m = m * sym.Monomial(v, i - kd)
            elif kd > i:
                m = m * sym.Monomial(inverses[vid], kd - i)
        out = out + sym.Polynomial({m: coef * scale})
    return out
