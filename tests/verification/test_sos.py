"""SOS certificates of robust-HOCBF QP feasibility on the boundary layer."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pydrake")
import pydrake.symbolic as sym

from resdob.core import Circle, InvalidInputError
from resdob.dynamics import F110Nominal, PointNominal
from resdob.safety import SymbolicHOCBF
from resdob.verification import CbfScenario, SosConfig, certify, hocbf_terms
from resdob.verification.sos import as_expr

GAMMA = 0.358  # the project's γ at its settings (a = 1, T = 20 ms, l_t = 2, θ = 5, 4 rows)


def _point(**kw) -> CbfScenario:
    base = {
        "name": "point / circle",
        "model": PointNominal(),
        "geometry": "circle",
        "robot_radius": 0.1,
        "layer": 0.2,
        "speed_range": (0.5, 0.9),
        "alphas": (3.0, 3.0),
        "gamma": GAMMA,
        "d_hat_bound": 0.3,
        "obstacle_radius": 0.2,
    }
    base.update(kw)
    return CbfScenario(**base)


def test_local_paper_equations_agree_with_the_project_chain() -> None:
    # the paper's Point model + h = ‖p‖ − r written out here, vs resdob.safety's symbolic chain
    xs = np.array([sym.Variable(n) for n in ("x", "y", "theta", "v_x", "v_y", "omega")], dtype=object)
    kv1, kv2, kw = 0.9, 7.0, 2.5

    class PaperPoint:
        def f(self, x):  # eq. (point_model) with v_p = v_x
            return np.array([x[3] * np.cos(x[2]), x[3] * np.sin(x[2]), 0.0 * x[0], -kv2 * x[3], 0.0 * x[0], 0.0 * x[0]])

        def g(self, x):
            z = 0.0 * x[0]
            return np.array([[z, z], [z, z], [z, z + kw], [z + kv2 * kv1, z], [z, z], [z, z]], dtype=object)

    with np.errstate(all="ignore"):
        mine = hocbf_terms(
            PaperPoint(), lambda x: np.sqrt(x[0] * x[0] + x[1] * x[1]) - 0.5, xs, lambda1=2.0, lambda2=3.0
        )
        chain = SymbolicHOCBF(PointNominal(k_v1=kv1, k_v2=kv2, k_omega=kw), "circle", 2, (2.0, 3.0), 0.1)
    rng = np.random.default_rng(0)
    for _ in range(10):
        x = np.array([rng.uniform(0.6, 2), rng.uniform(-2, 2), rng.uniform(-3, 3), rng.uniform(-1, 1), 0, 0])
        env = {v: float(val) for v, val in zip(xs, x)}
        psi, grad, _ = chain.evaluate(x, Circle((0.0, 0.0), 0.4))
        assert float(as_expr(mine.psi1).Evaluate(env)) == pytest.approx(psi[1], abs=1e-12)
        got = np.array([float(as_expr(w).Evaluate(env)) for w in mine.w])
        np.testing.assert_allclose(got, grad, atol=1e-12)


def test_point_static_circle_is_certified() -> None:
    res = certify(_point(), SosConfig(samples=300))
    assert res.certified, res.status
    assert res.samples_checked > 100 and res.samples_violated == 0 and res.min_sampled_margin >= 0
    assert res.solver == "Clarabel" and res.controller_degree == 1
    assert any("symmetry" in a for a in res.assumptions)
    # the Gram matrices and the identities p = mᵀQm are checked in code, not taken from the solver
    assert -1e-6 <= res.gram_min_eigenvalue < 1e-3 and 0.0 <= res.identity_residual <= 1e-6
    # a tolerance below what the solver delivers turns the same solve into "uncertified"
    strict = certify(_point(), SosConfig(samples=300, gram_tol=1e-300))
    assert not strict.certified and "Gram check fails" in strict.status


def test_disturbance_beyond_control_authority_is_uncertified() -> None:
    res = certify(_point(d_hat_bound=10.0, name="invalid"), SosConfig(samples=300))
    assert not res.certified
    assert "infeasible" in res.status and res.min_sampled_margin < 0


def test_stopped_robot_has_no_certificate() -> None:
    # at v = 0 beside the obstacle a unicycle cannot steer away: the claim is false there
    res = certify(_point(speed_range=(0.0, 0.9), name="v from 0"), SosConfig(samples=600))
    assert not res.certified


def test_f110_wall_is_certified() -> None:
    sc = CbfScenario(
        name="f110 / wall",
        model=F110Nominal(),
        geometry="wall",
        robot_radius=0.29,
        layer=0.2,
        speed_range=(1.5, 2.0),
        alphas=(3.0, 3.0),
        gamma=GAMMA,
        d_hat_bound=0.1,
    )
    res = certify(sc, SosConfig(samples=300))
    assert res.certified, res.status
    assert res.psatz_degree == 4  # ℓ = v·s and the [−1, 1] scaling: no degree step needed
    # and at 1.2 m/s the steering authority (k_ω v² tan δ_max ≈ 1.04 at the servo's 0.263 rad) is below
    # the margin: a counterexample
    slow = certify(CbfScenario(**{**sc.__dict__, "speed_range": (1.2, 2.0), "name": "slow"}), SosConfig(samples=300))
    assert not slow.certified and slow.solver == "pointwise"


def test_scenario_validation() -> None:
    with pytest.raises(InvalidInputError):
        _point(layer=0.0)
    with pytest.raises(InvalidInputError):
        _point(obstacle_radius=0.0)
    with pytest.raises(InvalidInputError):
        _point(d_hat_channels=(9,))
    with pytest.raises(InvalidInputError):
        _point(d_hat_position_bound=-0.1)
    with pytest.raises(InvalidInputError):
        _point(d_hat_position_bound=0.1, d_hat_channels=(0, 1, 2, 3))
    with pytest.raises(InvalidInputError):
        _point(radial_motion=True)  # radial motion needs a moving circle
    with pytest.raises(InvalidInputError):
        SosConfig(solver="mosek")
    with pytest.raises(InvalidInputError):
        SosConfig(extra_degree=1)
    assert math.isclose(_point().clearance, 0.3)
    sc = _point(geometry="moving_circle", obstacle_speed=0.1, d_hat_position_bound=0.05)
    assert math.isclose(sc.relative_velocity_bound, 0.15)
    assert math.isclose(_point(d_hat_position_bound=0.05).relative_velocity_bound, 0.05)


# ---------------------------------------------------------------------------
# moving circle in any direction, position rows of d̂
# ---------------------------------------------------------------------------


def test_position_dhat_and_obstacle_velocity_enter_the_filter_only_as_their_difference() -> None:
    # the reduction's w = d̂_p − v_O is exact: the project filter's row at (d̂_p, v_O) equals
    # its row at (d̂_p − v_O, 0), at random states, obstacles and headings
    from resdob.core import DisturbanceEstimate, MovingCircle, SafetyContext
    from resdob.dynamics import CarNominal

    rng = np.random.default_rng(1)
    for model in (PointNominal(), CarNominal()):
        flt = _point(model=model).make_filter()
        for _ in range(20):
            x = np.zeros(model.state_dim)
            x[0:2] = rng.uniform(-2, 2, 2)
            x[2], x[3] = rng.uniform(-np.pi, np.pi), rng.uniform(0.2, 1.0)
            d = np.zeros(model.state_dim)
            d[0:4] = rng.normal(scale=0.3, size=4)
            v_O = rng.normal(scale=0.3, size=2)
            centre = (float(x[0] + rng.uniform(0.5, 1.0)), float(x[1] + rng.uniform(-0.5, 0.5)))
            d2 = d.copy()
            d2[0:2] = d[0:2] - v_O

            def row(dd: np.ndarray, vo: np.ndarray, c=centre, x=x, flt=flt) -> tuple[np.ndarray, float, float]:
                ctx = SafetyContext(
                    specs=(MovingCircle(c, (float(vo[0]), float(vo[1])), 0.2),),
                    disturbance=DisturbanceEstimate(t_ns=0, d_hat=dd, bound=GAMMA),
                )
                cs = flt.constraints(x, ctx)
                return cs.a[0, 0], float(cs.b[0, 0]), float(cs.psi_last[0, 0])

            a1, b1, p1 = row(d, v_O)
            a2, b2, p2 = row(d2, np.zeros(2))
            np.testing.assert_allclose(a1, a2, atol=1e-9)
            assert b1 == pytest.approx(b2, abs=1e-9) and p1 == pytest.approx(p2, abs=1e-9)
            # and v_O does matter (the comparison is not vacuous)
            assert abs(row(d, np.zeros(2))[2] - p1) > 1e-6


def _moving(**kw) -> CbfScenario:
    base = {
        "name": "point / moving circle, any direction",
        "geometry": "moving_circle",
        "obstacle_speed": 0.1,
        "d_hat_position_bound": 0.035,
    }
    base.update(kw)
    return _point(**base)


def test_moving_circle_in_any_direction_with_position_dhat_is_certified() -> None:
    sc = _moving()
    res = certify(sc, SosConfig(samples=400))
    assert res.certified, res.status
    assert {"wx", "wy"} <= set(res.indeterminates) and res.psatz_degree == 4
    assert res.samples_checked > 200 and res.samples_violated == 0
    assert any("w = d̂_p − v_O" in a for a in res.assumptions)
    # the re-check draws obstacle velocities in every direction and position-row estimates
    from resdob.verification.reduction import reduce_scenario as _reduce

    vals = _reduce(sc).sample(np.random.default_rng(0), 300)
    speed = np.hypot(vals["vox"], vals["voy"])
    assert speed.max() == pytest.approx(0.1) and np.ptp(np.arctan2(vals["voy"], vals["vox"])) > 5.5
    assert np.hypot(vals["dpx"], vals["dpy"]).max() == pytest.approx(0.035)


def test_measured_car_slip_with_a_moving_obstacle_is_a_counterexample() -> None:
    from resdob.dynamics import CarNominal

    sc = _moving(
        model=CarNominal(), robot_radius=0.16, speed_range=(0.5, 1.0), d_hat_bound=2.5, d_hat_position_bound=0.16
    )
    res = certify(sc, SosConfig(samples=4000))
    assert not res.certified and res.solver == "pointwise" and res.min_sampled_margin < 0


def test_wall_position_dhat_only_its_normal_row_is_an_indeterminate() -> None:
    sc = CbfScenario(
        name="f110 / wall",
        model=F110Nominal(),
        geometry="wall",
        robot_radius=0.29,
        layer=0.2,
        speed_range=(1.7, 2.0),
        alphas=(3.0, 3.0),
        gamma=GAMMA,
        d_hat_bound=0.1,
        d_hat_position_bound=0.1,
    )
    res = certify(sc, SosConfig(samples=300))
    assert res.certified, res.status
    assert "wy" in res.indeterminates and "wx" not in res.indeterminates


def test_polynomial_rewrites_are_exact() -> None:
    from resdob.verification.polynomial import var_poly
    from resdob.verification.reduction import _lift, _times_inverse_power
    from resdob.verification.sos import _sign_part

    a, b, r, mu, ab = (sym.Variable(n) for n in ("a", "b", "r", "mu", "ab"))
    A, B, R = var_poly(a), var_poly(b), var_poly(r)
    p = A * A * B * B * R + A * B * B - R * R * R * A + B
    den = R * R
    lifted = _lift(p, a, b, ab)
    inv = _times_inverse_power(p, den, {r.get_id(): mu})
    sign = _sign_part(R * R * A - R * R * R * B, {r.get_id()})
    rng = np.random.default_rng(0)
    for _ in range(10):
        va, vb, vr = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(0.3, 2)
        env = {a: va, b: vb, r: vr, ab: va * vb, mu: 1 / vr}
        exact = p.Evaluate(env)
        assert lifted.Evaluate(env) == pytest.approx(exact)
        assert inv.Evaluate(env) == pytest.approx(exact / vr**2)
        assert sign.Evaluate(env) == pytest.approx(va - vr * vb)
    assert lifted.TotalDegree() < p.TotalDegree() and sign.TotalDegree() == 2


def test_radial_motion_is_still_certified() -> None:
    sc = _point(name="radial", geometry="moving_circle", obstacle_speed=0.1, radial_motion=True)
    res = certify(sc, SosConfig(samples=300))
    assert res.certified, res.status
    assert "vox" in res.indeterminates and "wx" not in res.indeterminates
