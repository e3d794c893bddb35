"""The fused single-env path equals the vectorised reference path (and OSQP) on random problems."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from resdob.core import (
    Circle,
    DisturbanceEstimate,
    FilterResult,
    HalfPlane,
    InvalidInputError,
    MovingCircle,
    SafetyContext,
)
from resdob.dynamics import PointNominal
from resdob.safety import CBFFilter, OsqpQP, method_preset, normalise_rows, solve_exact, solve_exact_2d
from tests.safety.helpers import MODELS, ModelDifference, TripleIntegrator, perturbed, random_scene, random_state

R = 0.1
LO = np.array([-1.0, -2.0])
HI = np.array([1.0, 2.0])


def _pair(model_name: str, method: str, solver: str = "auto", **cfg: object) -> tuple[CBFFilter, CBFFilter]:
    """(fast, reference) filters that differ only in ``fast_path``."""
    model = MODELS[model_name]
    residual = ModelDifference(model, perturbed(model, 1.2)) if "res" in method else None
    nominal = perturbed(model, 1.2) if residual else model

    def make(fast: bool) -> CBFFilter:
        return CBFFilter(
            nominal,
            robot_radius=R,
            residual=residual,
            solver=solver,  # type: ignore[arg-type]
            config=method_preset(method, fast_path=fast, **cfg),  # type: ignore[arg-type]
        )

    return make(True), make(False)


def _assert_same(fast: FilterResult, ref: FilterResult, flt: CBFFilter, x: np.ndarray, ctx: SafetyContext) -> None:
    np.testing.assert_allclose(fast.u, ref.u, rtol=0, atol=1e-9)
    assert fast.feasible == ref.feasible and fast.fallback == ref.fallback and fast.solver == ref.solver
    assert math.isclose(fast.slack, ref.slack, rel_tol=1e-9, abs_tol=1e-9)
    assert fast.iterations == ref.iterations
    np.testing.assert_allclose(fast.barriers, ref.barriers, rtol=1e-12, atol=1e-12)
    assert fast.barriers.shape == ref.barriers.shape == (len(ctx.specs),)
    if fast.active != ref.active:
        # Only a row within rounding of the activity threshold may differ.
        cs = flt.constraints(x, ctx)
        an, bn, _ = normalise_rows(cs.a, cs.b, flt._weights)
        resid = an[0] @ ref.u - bn[0]
        for i in set(fast.active) ^ set(ref.active):
            assert abs(resid[i] - flt.config.active_tol) < 1e-9
    assert fast.solve_time_s >= 0 and np.all(np.isfinite(fast.u))
    assert np.isfinite(fast.intervention)


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf"]),
    model=st.sampled_from(sorted(MODELS)),
    lookahead=st.sampled_from([0.0, 0.0, 0.15]),
    n_moving=st.integers(0, 8),
    weights=st.sampled_from([(), (1.0, 1.0), (2.0, 0.5)]),
    gamma=st.sampled_from([0.0, 0.05, 0.5, math.inf]),
)
def test_fast_path_equals_reference_path(
    seed: int, method: str, model: str, lookahead: float, n_moving: int, weights: tuple[float, ...], gamma: float
) -> None:
    """Same action to 1e-9, same feasibility/slack/active/barriers/fallback, for every model and preset.

    Covers relative degree 2 and 1 (look-ahead), static and moving discs, walls,
    weighted QPs, infeasible steps and infinite bounds (the last two are handed to
    the reference path by the fast one: they must still come out identical).
    """
    rng = np.random.default_rng(seed)
    fast, ref = _pair(model, method, lookahead=lookahead, weights=weights, gamma_cap=1.0)
    scene = random_scene(rng, n_moving=n_moving)
    if rng.uniform() < 0.5:
        scene = (*scene, Circle((float(rng.uniform(-2, 2)), float(rng.uniform(-2, 2))), 0.2))
    est = DisturbanceEstimate(0, rng.normal(scale=0.05, size=6), gamma)
    ctx = SafetyContext(tuple(scene[i] for i in rng.permutation(len(scene))), 0, est)  # any spec order
    x = random_state(rng)
    b = MODELS[model].control_bounds
    u_nom = rng.uniform(b.lower_array * 1.5, b.upper_array * 1.5)
    r_fast, r_ref = fast.filter(x, u_nom, ctx), ref.filter(x, u_nom, ctx)
    _assert_same(r_fast, r_ref, ref, x, ctx)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), method=st.sampled_from(["cbf", "dob-cbf", "res-dob-cbf"]))
def test_fast_path_agrees_with_osqp(seed: int, method: str) -> None:
    rng = np.random.default_rng(seed)
    fast, _ = _pair("point", method)
    oq, _ = _pair("point", method, "osqp")
    ctx = SafetyContext(random_scene(rng), 0, DisturbanceEstimate(0, np.full(6, 0.01), 0.05))
    x = random_state(rng)
    u_nom = rng.uniform(-1.5, 1.5, size=2)
    r1, r2 = fast.filter(x, u_nom, ctx), oq.filter(x, u_nom, ctx)
    assert r2.solver == "osqp"
    if r1.feasible and r2.feasible:
        np.testing.assert_allclose(r1.u, r2.u, atol=1e-6)


def _osqp(weights: np.ndarray) -> OsqpQP:
    return OsqpQP(
        weights, LO, HI, capacity=16, slack_weight=100.0, eps_abs=1e-9, eps_rel=1e-9, max_iter=50000, polish=True
    )


@settings(max_examples=150, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    k=st.integers(0, 16),
    scale=st.floats(0.05, 1.5),
    unit=st.booleans(),
)
def test_float_solver_equals_vectorised_solver_and_osqp(seed: int, k: int, scale: float, unit: bool) -> None:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(1, k, 2))
    b = rng.normal(size=(1, k)) * scale
    u0 = rng.uniform(-2.5, 2.5, size=(1, 2))
    w = np.ones(2) if unit else rng.uniform(0.2, 3.0, size=2)
    an, bn, _ = normalise_rows(a, b, w)
    ref = solve_exact(u0, an, bn, w, LO, HI)
    sq = np.sqrt(w)
    got = solve_exact_2d(
        (float(u0[0, 0]), float(u0[0, 1])),
        an[0, :, 0].tolist(),
        an[0, :, 1].tolist(),
        bn[0].tolist(),
        (float(sq[0]), float(sq[1])),
        (float(LO[0]), float(LO[1])),
        (float(HI[0]), float(HI[1])),
        1e-9,
    )
    if not ref.feasible[0]:
        assert got is None  # the slack is the vectorised solver's job
        return
    assert got is not None
    np.testing.assert_allclose(got[:2], ref.u[0], rtol=0, atol=1e-9)
    assert got[2] == ref.stage[0]
    u, _, status, _ = _osqp(w).solve(u0[0], an[0], bn[0])
    assume(status == "solved")  # OSQP can stall on slivers (see test_qp.py)
    np.testing.assert_allclose(got[:2], u, atol=1e-6)


def test_fast_path_is_taken_and_hands_hard_steps_to_the_reference() -> None:
    """Ordinary steps never touch the packed reference path; NaN and infeasible ones do."""
    flt = CBFFilter(PointNominal(), robot_radius=R, config=method_preset("dob-cbf"))
    assert flt._fused is not None
    calls = []
    core = flt._core

    def spy(*args: object) -> object:
        calls.append(1)
        return core(*args)  # type: ignore[arg-type]

    flt._core = spy  # type: ignore[method-assign]
    est = DisturbanceEstimate(0, np.zeros(6), 0.05)
    ctx = SafetyContext((MovingCircle((1.0, 0.0), (-0.2, 0.0), 0.3), HalfPlane((0.0, 1.0), -2.0)), 0, est)
    res = flt.filter(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0]), np.array([1.0, 0.0]), ctx)
    assert not calls and res.solver == "exact" and res.feasible and res.active
    res = flt.filter(np.array([np.nan, 0.0, 0.0, 0.5, 0.0, 0.0]), np.array([1.0, 0.0]), ctx)
    assert calls and res.fallback is not None and np.all(res.u == flt.backup_action)
    calls.clear()
    # 5 cm from a disc at 3 m/s with γ = 1: no admissible action keeps the robust row.
    close = SafetyContext((Circle((0.0, 0.0), 0.5),), 0, DisturbanceEstimate(0, np.zeros(6), 1.0))
    res = flt.filter(np.array([-0.65, 0.0, 0.0, 3.0, 0.0, 0.0]), np.array([1.0, 0.0]), close)
    assert calls and not res.feasible and res.slack > 0
    calls.clear()
    faulted = SafetyContext(ctx.specs, 0, DisturbanceEstimate(0, np.zeros(6), np.inf, fault="test"))
    res = flt.filter(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0]), np.array([1.0, 0.0]), faulted)
    assert calls and res.fallback is not None


@pytest.mark.parametrize("method", ["cbf", "res-dob-cbf"])
def test_osqp_and_relative_degree_three_never_take_the_fast_path(method: str) -> None:
    assert CBFFilter(PointNominal(), robot_radius=R, solver="osqp", config=method_preset("cbf"))._fused is None
    assert CBFFilter(TripleIntegrator(), robot_radius=R, config=method_preset("cbf"))._fused is None
    assert CBFFilter(PointNominal(), robot_radius=R, config=method_preset("cbf", fast_path=False))._fused is None
    fast, _ = _pair("point", method)
    assert fast._fused is not None and fast.solver == "exact"


@dataclass(frozen=True)
class _Pillar(Circle):
    """A user subclass of a core spec: not the fused path's business, but it must still work."""


@pytest.mark.parametrize("method", ["ppo-lag", "res-dob-cbf"])
def test_spec_subclasses_and_unknown_specs(method: str) -> None:
    fast, ref = _pair("point", method)
    est = DisturbanceEstimate(0, np.zeros(6), 0.05)
    ctx = SafetyContext((_Pillar((0.8, 0.0), 0.3), HalfPlane((-1.0, 0.0), -2.0)), 0, est)
    x = np.array([0.0, 0.0, 0.0, 0.8, 0.0, 0.0])
    u = np.array([1.0, 0.0])
    _assert_same(fast.filter(x, u, ctx), ref.filter(x, u, ctx), ref, x, ctx)
    with pytest.raises(InvalidInputError):
        fast.filter(x, u, SafetyContext(("not a spec",), 0, est))  # type: ignore[arg-type]


@pytest.mark.parametrize("u", [[0.3, -0.2], [3.0, -5.0]])
def test_no_specs_clips_like_the_reference(u: list[float]) -> None:
    fast, ref = _pair("f110", "res-dob-cbf")
    ctx = SafetyContext((), 0, DisturbanceEstimate(0, np.zeros(6), 0.05))
    x = np.array([0.0, 0.0, 0.3, 1.0, 0.0, 0.0])
    r1, r2 = fast.filter(x, np.array(u), ctx), ref.filter(x, np.array(u), ctx)
    _assert_same(r1, r2, ref, x, ctx)
    assert r1.active == () and r1.barriers.shape == (0,)
