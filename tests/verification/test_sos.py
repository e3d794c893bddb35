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


def test_disturbance_beyond_control_authority_is_uncertified() -> None:
    res = certify(_point(d_hat_bound=10.0, name="invalid"), SosConfig(samples=300))
    assert not res.certified
    assert "infeasible" in res.status and res.min_sampled_margin < 0


def test_stopped_robot_has_no_certificate() -> None:
    # at v = 0 beside the obstacle a unicycle cannot steer away: the claim is false there
    res = certify(_point(speed_range=(0.0, 0.9), name="v from 0"), SosConfig(samples=600))
    assert not res.certified


def test_f110_wall_is_certified_one_degree_up() -> None:
    sc = CbfScenario(
        name="f110 / wall",
        model=F110Nominal(),
        geometry="wall",
        robot_radius=0.29,
        layer=0.2,
        speed_range=(1.2, 2.0),
        alphas=(3.0, 3.0),
        gamma=GAMMA,
        d_hat_bound=0.1,
    )
    res = certify(sc, SosConfig(samples=300, extra_degree=2, multiplier_degree=6))
    assert res.certified, res.status
    # and at 1 m/s the steering authority (k_ω v² tan δ_max ≈ 1.13) is below the margin: a counterexample
    slow = certify(CbfScenario(**{**sc.__dict__, "speed_range": (1.0, 2.0), "name": "slow"}), SosConfig(samples=300))
    assert not slow.certified and slow.solver == "pointwise"


def test_scenario_validation() -> None:
    with pytest.raises(InvalidInputError):
        _point(layer=0.0)
    with pytest.raises(InvalidInputError):
        _point(obstacle_radius=0.0)
    with pytest.raises(InvalidInputError):
        _point(d_hat_channels=(9,))
    with pytest.raises(InvalidInputError):
        SosConfig(solver="mosek")
    with pytest.raises(InvalidInputError):
        SosConfig(extra_degree=1)
    assert math.isclose(_point().clearance, 0.3)
