"""CBFFilter: conformance, constraint satisfaction, presets, fallbacks, batch = single."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import (
    Circle,
    ControlAffineModel,
    DisturbanceEstimate,
    HalfPlane,
    InvalidInputError,
    MovingCircle,
    SafetyContext,
    SafetyFilter,
    ZeroResidual,
)
from resdob.core.checks import check_safety_filter
from resdob.dynamics import PointNominal
from resdob.safety import METHODS, CBFFilter, method_preset, pack_specs
from tests.safety.helpers import MODELS, ConstantResidual, ModelDifference, perturbed, random_scene, random_state

R = 0.1
D_OK = DisturbanceEstimate(0, np.full(6, 0.01), 0.05)


def _make(model: ControlAffineModel, method: str, solver: str = "auto", **cfg: object) -> CBFFilter:
    residual = ModelDifference(model, perturbed(model, 1.2)) if "res" in method else None
    return CBFFilter(
        perturbed(model, 1.2) if residual else model,
        robot_radius=R,
        residual=residual,
        solver=solver,  # type: ignore[arg-type]
        config=method_preset(method, **cfg),  # type: ignore[arg-type]
    )


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("solver", ["exact", "osqp"])
def test_conformance_every_preset(any_model: ControlAffineModel, method: str, solver: str) -> None:
    rng = np.random.default_rng(0)
    flt = _make(any_model, method, solver)
    assert isinstance(flt, SafetyFilter)
    scene = random_scene(rng)
    contexts = [
        SafetyContext(scene, disturbance=D_OK),
        SafetyContext((), disturbance=D_OK),
        SafetyContext(scene[:3], disturbance=DisturbanceEstimate(0, np.zeros(6), np.inf, fault="test")),
    ]
    states = [random_state(rng) for _ in range(4)]
    check_safety_filter(flt, any_model, contexts, states)


def test_presets_switch_the_parts() -> None:
    assert method_preset("ppo-lag").use_cbf is False
    c = method_preset("cbf")
    assert (c.use_cbf, c.use_dob, c.use_residual) == (True, False, False)
    c = method_preset("res-dob-cbf", alphas=(1.0,))
    assert (c.use_cbf, c.use_dob, c.use_residual, c.alphas) == (True, True, True, (1.0,))
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.use_cbf = False  # type: ignore[misc]
    with pytest.raises(InvalidInputError):
        CBFFilter(PointNominal(), robot_radius=R, config=method_preset("res-cbf"))  # no residual given


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(METHODS[1:]),
    model=st.sampled_from(sorted(MODELS)),
    lookahead=st.sampled_from([0.0, 0.1]),
)
def test_constraints_hold_at_the_action_whenever_feasible(seed: int, method: str, model: str, lookahead: float) -> None:
    """Relative degree 2 (no look-ahead) and 1 (look-ahead) for Point, Car and F1/10."""
    rng = np.random.default_rng(seed)
    m = MODELS[model]
    flt = _make(m, method, lookahead=lookahead)
    assert flt.relative_degree == (1 if lookahead else 2)
    ctx = SafetyContext(random_scene(rng), disturbance=D_OK)
    x = random_state(rng)
    bounds = m.control_bounds
    u_nom = rng.uniform(bounds.lower_array * 1.5, bounds.upper_array * 1.5)
    res = flt.filter(x, u_nom, ctx)
    cs = flt.constraints(x, ctx)
    assert bounds.contains(res.u) and np.all(np.isfinite(res.u))
    lhs = cs.a[0] @ res.u
    if res.feasible:
        assert np.all(lhs >= cs.b[0] - 1e-7 * (1 + np.abs(cs.b[0])))
        assert res.slack == 0.0
    else:
        assert res.slack > 0 and res.active
        assert np.all(lhs + res.slack >= cs.b[0] - 1e-7 * (1 + np.abs(cs.b[0])))
    for k in res.active:
        assert lhs[k] <= cs.b[0, k] + 1e-3 * (1 + abs(cs.b[0, k]))


@settings(max_examples=25)
@given(seed=st.integers(0, 2**31 - 1), method=st.sampled_from(METHODS[1:]))
def test_osqp_and_exact_filters_agree(seed: int, method: str) -> None:
    rng = np.random.default_rng(seed)
    m = MODELS["point"]
    ex, oq = _make(m, method, "exact"), _make(m, method, "osqp")
    ctx = SafetyContext(random_scene(rng), disturbance=D_OK)
    x = random_state(rng)
    u_nom = rng.uniform(-1.5, 1.5, size=2)
    r1, r2 = ex.filter(x, u_nom, ctx), oq.filter(x, u_nom, ctx)
    assert r1.solver == "exact" and r2.solver == "osqp"
    if r1.feasible:
        np.testing.assert_allclose(r1.u, r2.u, atol=1e-6)
        assert r2.feasible


def test_action_is_nominal_when_nothing_is_active() -> None:
    flt = _make(MODELS["point"], "res-dob-cbf")
    ctx = SafetyContext((Circle((5.0, 5.0), 0.2), HalfPlane((1.0, 0.0), -10.0)), disturbance=D_OK)
    u = np.array([0.4, -0.2])
    res = flt.filter(np.array([0.0, 0.0, 0.0, 0.3, 0.0, 0.0]), u, ctx)
    np.testing.assert_array_equal(res.u, u)
    assert res.feasible and not res.intervened and res.active == () and res.intervention == 0.0
    assert res.iterations == 0 and res.solve_time_s > 0
    assert res.barriers.shape == (2,) and np.all(res.barriers > 0)


def _approach() -> tuple[np.ndarray, SafetyContext]:
    x = np.array([0.0, 0.0, 0.0, 0.8, 0.0, 0.0])  # heading straight for the disc
    return x, SafetyContext((Circle((1.0, 0.0), 0.3),))


def test_intervention_and_margin_grow_with_gamma() -> None:
    flt = _make(MODELS["point"], "dob-cbf")
    x, base = _approach()
    u_nom = np.array([1.0, 0.0])
    prev_u, prev_b = np.inf, -np.inf
    for gamma in (0.0, 0.05, 0.1, 0.2):
        ctx = dataclasses.replace(base, disturbance=DisturbanceEstimate(0, np.zeros(6), gamma))
        res = flt.filter(x, u_nom, ctx)
        b = flt.constraints(x, ctx).b[0, 0]
        assert res.feasible and res.active == (0,)
        assert res.u[0] < prev_u and b > prev_b  # more braking for a larger bound
        prev_u, prev_b = res.u[0], b


def test_faulted_or_missing_estimate_is_the_most_conservative() -> None:
    x, base = _approach()
    flt = _make(MODELS["point"], "dob-cbf")
    for est in (
        None,
        DisturbanceEstimate(0, np.ones(6), 0.01, fault="non-finite input"),
        DisturbanceEstimate(0, np.full(6, np.nan), 0.01),
        DisturbanceEstimate(0, np.zeros(6), np.inf),
    ):
        res = flt.filter(x, np.array([1.0, 0.0]), dataclasses.replace(base, disturbance=est))
        assert res.fallback is not None and "infinite" in res.fallback
        np.testing.assert_array_equal(res.u, flt.backup_action)
        assert not res.feasible
    capped = _make(MODELS["point"], "dob-cbf", gamma_cap=0.3)
    res = capped.filter(x, np.array([1.0, 0.0]), dataclasses.replace(base, disturbance=None))
    ref = capped.filter(
        x, np.array([1.0, 0.0]), dataclasses.replace(base, disturbance=DisturbanceEstimate(0, np.zeros(6), 0.3))
    )
    assert res.fallback is None
    np.testing.assert_allclose(res.u, ref.u)
    # Methods without a DOB ignore estimates entirely.
    plain = _make(MODELS["point"], "cbf")
    assert plain.filter(x, np.array([1.0, 0.0]), base).fallback is None


class _FakeObserver:
    def __init__(self, est: DisturbanceEstimate) -> None:
        self.estimate = est

    def reset(self, t_ns: int, x: np.ndarray, *, envs: object = None) -> None: ...

    def update(self, t_ns: int, x: np.ndarray, u: np.ndarray) -> DisturbanceEstimate:
        return self.estimate


def test_context_estimate_takes_precedence_over_observer() -> None:
    x, base = _approach()
    small = DisturbanceEstimate(0, np.zeros(6), 0.0)
    big = DisturbanceEstimate(0, np.zeros(6), 0.3)
    flt = CBFFilter(MODELS["point"], robot_radius=R, observer=_FakeObserver(big), config=method_preset("dob-cbf"))
    u = np.array([1.0, 0.0])
    from_obs = flt.filter(x, u, base)
    from_ctx = flt.filter(x, u, dataclasses.replace(base, disturbance=small))
    ref_big = CBFFilter(MODELS["point"], robot_radius=R, config=method_preset("dob-cbf")).filter(
        x, u, dataclasses.replace(base, disturbance=big)
    )
    np.testing.assert_allclose(from_obs.u, ref_big.u)
    assert from_ctx.u[0] > from_obs.u[0]


def test_d_hat_enters_the_drift() -> None:
    """A disturbance pushing towards the obstacle makes the filter brake harder."""
    x, base = _approach()
    flt = _make(MODELS["point"], "dob-cbf")
    push = np.zeros(6)
    push[0] = 0.3  # +x: towards the disc
    r0 = flt.filter(x, np.array([1.0, 0.0]), dataclasses.replace(base, disturbance=DisturbanceEstimate(0, 0 * push, 0)))
    r1 = flt.filter(x, np.array([1.0, 0.0]), dataclasses.replace(base, disturbance=DisturbanceEstimate(0, push, 0)))
    assert r1.u[0] < r0.u[0] - 1e-3


def test_nan_inputs_give_the_backup_action() -> None:
    m = MODELS["point"]
    flt = _make(m, "res-dob-cbf", backup_action=(0.0, 0.0))
    x, base = _approach()
    ctx = dataclasses.replace(base, disturbance=D_OK)
    for xx, uu, why in (
        (np.full(6, np.nan), np.zeros(2), "state"),
        (x, np.array([np.nan, 0.0]), "nominal action"),
        (np.array([0.0, 0.0, np.inf, 0.5, 0.0, 0.0]), np.zeros(2), "state"),
    ):
        res = flt.filter(xx, uu, ctx)
        assert res.fallback is not None and why in res.fallback
        np.testing.assert_array_equal(res.u, [0.0, 0.0])
        assert res.solver == "fallback" and np.all(np.isfinite(res.u))
    bad_res = CBFFilter(
        m, robot_radius=R, residual=ConstantResidual((np.nan,) * 6, ((0.0, 0.0),) * 6), config=method_preset("res-cbf")
    )
    res = bad_res.filter(x, np.array([1.0, 0.0]), base)
    assert res.fallback is not None and "non-finite constraint data" in res.fallback
    with pytest.raises(InvalidInputError):
        flt.filter(np.zeros(5), np.zeros(2), ctx)
    with pytest.raises(InvalidInputError):
        flt.filter(np.zeros(6), np.zeros(3), ctx)


def test_infeasible_is_softened_and_reported() -> None:
    flt = _make(MODELS["point"], "cbf")
    # A fast disc coming head-on: braking at the input bound cannot satisfy the row.
    x = np.array([0.0, 0.0, 0.0, 2.0, 0.0, 0.0])
    ctx = SafetyContext((MovingCircle((0.5, 0.0), (-6.0, 0.0), 0.2), HalfPlane((0.0, 1.0), -1.0)))
    for solver in ("exact", "osqp"):
        res = _make(MODELS["point"], "cbf", solver).filter(x, np.array([1.0, 0.0]), ctx)
        assert not res.feasible and res.slack > 0 and 0 in res.active
        assert MODELS["point"].control_bounds.contains(res.u)
        assert res.fallback is None
        assert res.u[0] == pytest.approx(-1.0, abs=1e-6)  # full braking is the least-violating action
    del flt


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("solver", ["exact", "osqp"])
def test_batch_equals_single(method: str, solver: str) -> None:
    rng = np.random.default_rng(7)
    m = MODELS["point"]
    n = 48
    xs = np.stack([random_state(rng) for _ in range(n)])
    xs[3, 0] = np.nan
    us = rng.uniform(-1.5, 1.5, size=(n, 2))
    us[5, 1] = np.nan
    gam = rng.uniform(0, 0.2, size=n)
    scenes = [random_scene(rng) for _ in range(n)]
    contexts = [
        SafetyContext(s, disturbance=DisturbanceEstimate(0, np.full(6, 0.01), float(g))) for s, g in zip(scenes, gam)
    ]
    batch_flt, single_flt = _make(m, method, solver), _make(m, method, solver)
    packed = pack_specs(contexts)
    est = DisturbanceEstimate(0, np.full((n, 6), 0.01), gam)
    batch = batch_flt.filter_batch(xs, us, packed, est)
    via_ctx = batch_flt.filter_batch(xs, us, contexts)
    # Exact: the batch is bit for bit the same however the specs arrive; a single env
    # takes the fused float path (same formulas, other rounding order): 1e-12. OSQP: to
    # its accuracy (eps 1e-8, but unpolished answers from different warm-start histories
    # differ by up to ~1e-6).
    tol = 0.0 if solver == "exact" else 1e-5
    np.testing.assert_allclose(batch.u, via_ctx.u, atol=tol, rtol=0)
    tol_one = 1e-12 if solver == "exact" else 1e-5
    for i in range(n):
        one = single_flt.filter(xs[i], us[i], contexts[i])
        bi = batch.result(i)
        np.testing.assert_allclose(one.u, bi.u, atol=tol_one, rtol=0)
        assert one.feasible == bi.feasible and one.fallback == bi.fallback
        np.testing.assert_allclose(one.barriers, bi.barriers, atol=tol_one, rtol=0)
        if solver == "exact":
            assert one.active == bi.active and abs(one.slack - bi.slack) <= 1e-12
    assert batch.fallback[3] and batch.fallback[5]
    assert np.all(np.isfinite(batch.u))


def test_osqp_is_set_up_once_and_warm_started() -> None:
    flt = _make(MODELS["point"], "cbf", "osqp")
    x, ctx = _approach()
    flt.filter(x, np.array([1.0, 0.0]), ctx)
    qp = flt._osqp.problems[0]
    iters = []
    for k in range(5):
        res = flt.filter(x + 0.001 * k, np.array([1.0, 0.0]), ctx)
        iters.append(res.iterations)
        assert flt._osqp.problems[0] is qp
    assert all(i > 0 for i in iters)
    assert qp._solver.settings.warm_starting


def test_moving_obstacle_velocity_matters() -> None:
    flt = _make(MODELS["point"], "cbf")
    x = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    u = np.array([1.0, 0.0])
    still = flt.filter(x, u, SafetyContext((MovingCircle((1.0, 0.0), (0.0, 0.0), 0.3),)))
    coming = flt.filter(x, u, SafetyContext((MovingCircle((1.0, 0.0), (-0.5, 0.0), 0.3),)))
    leaving = flt.filter(x, u, SafetyContext((MovingCircle((1.0, 0.0), (0.5, 0.0), 0.3),)))
    assert coming.u[0] < still.u[0] <= leaving.u[0]


def test_ppo_lag_passes_through_with_barriers() -> None:
    flt = CBFFilter(MODELS["point"], robot_radius=R, residual=ZeroResidual(6, 2), config=method_preset("ppo-lag"))
    x, ctx = _approach()
    res = flt.filter(x, np.array([3.0, -0.5]), ctx)
    np.testing.assert_array_equal(res.u, [1.0, -0.5])
    assert res.solver == "none" and res.barriers[0] == pytest.approx(1.0 - 0.3 - R)


_wild = st.floats(allow_nan=True, allow_infinity=True, width=64) | st.floats(-1e6, 1e6)


@settings(max_examples=60)
@given(
    x=st.lists(_wild, min_size=6, max_size=6),
    u=st.lists(_wild, min_size=2, max_size=2),
    d=st.lists(_wild, min_size=6, max_size=6),
    gamma=st.floats(0.0, 1e9) | st.just(float("inf")) | st.just(float("nan")),
    method=st.sampled_from(METHODS),
    solver=st.sampled_from(["exact", "osqp"]),
)
def test_never_nan_or_out_of_bounds(
    x: list[float], u: list[float], d: list[float], gamma: float, method: str, solver: str
) -> None:
    m = MODELS["point"]
    flt = _make(m, method, solver)
    ctx = SafetyContext(random_scene(np.random.default_rng(0)), disturbance=DisturbanceEstimate(0, np.array(d), gamma))
    res = flt.filter(np.array(x), np.array(u), ctx)
    assert np.all(np.isfinite(res.u)) and m.control_bounds.contains(res.u)
    assert np.isfinite(res.slack) and res.slack >= 0
    if not np.all(np.isfinite(x)) or not np.all(np.isfinite(u)):
        assert res.fallback is not None


def test_config_goes_through_the_cli_helpers() -> None:
    import argparse

    from resdob.core import add_config_arguments, config_from_args, config_from_dict, config_to_dict
    from resdob.safety import FilterConfig

    parser = argparse.ArgumentParser()
    add_config_arguments(parser, FilterConfig)
    argv = ["--alphas", "2", "4", "--no-use-dob", "--position-indices", "0", "1", "--lookahead", "0.05"]
    ns = parser.parse_args(argv)
    cfg = config_from_args(FilterConfig, ns)
    assert cfg.alphas == (2.0, 4.0) and cfg.use_dob is False and cfg.lookahead == 0.05
    assert config_from_dict(FilterConfig, config_to_dict(cfg)) == cfg
    assert config_from_dict(FilterConfig, config_to_dict(method_preset("res-cbf"))) == method_preset("res-cbf")


@pytest.mark.parametrize("model", sorted(MODELS))
def test_uncontrollable_violated_row_gives_the_backup_action(model: str) -> None:
    """A look-ahead barrier (relative degree 1) heading straight at a wall has ∂h/∂x·g = 0:
    no input changes ḣ, so the QP is indifferent; the filter must not pass the throttle on."""
    m = MODELS[model]
    flt = CBFFilter(m, robot_radius=R, config=method_preset("cbf", lookahead=0.05))
    ctx = SafetyContext((HalfPlane((-1.0, 0.0), -2.0),))  # wall at x = 2
    x = np.array([1.7, 0.0, 0.0, 1.5, 0.0, 0.0])  # heading +x at 1.5 m/s
    cs = flt.constraints(x, ctx)
    np.testing.assert_allclose(cs.a[0, 0], 0.0, atol=1e-12)
    assert cs.b[0, 0] > 0
    res = flt.filter(x, m.control_bounds.upper_array, ctx)
    assert res.fallback is not None and "cannot change" in res.fallback
    np.testing.assert_array_equal(res.u, flt.backup_action)
    assert not res.feasible and res.slack > 0
    # Slightly off that heading the steering acts again and the QP answers.
    x[2] = 0.2
    res = flt.filter(x, np.array([m.control_bounds.upper[0], 0.0]), ctx)
    assert res.fallback is None and res.intervened


def test_a_batch_fault_mask_falls_back_only_in_the_faulted_envs() -> None:
    """``DisturbanceEstimate.faulted``: faulted envs get d̂ = 0 and the capped margin, the others
    keep their estimate; without a mask the fault applies to every env (fails safe)."""
    rng = np.random.default_rng(3)
    m = MODELS["point"]
    n = 12
    xs = np.stack([random_state(rng) for _ in range(n)])
    us = rng.uniform(-1.5, 1.5, size=(n, 2))
    contexts = [SafetyContext(random_scene(rng)) for _ in range(n)]
    packed = pack_specs(contexts)
    flt = _make(m, "dob-cbf", "exact", gamma_cap=0.4)
    d = rng.normal(scale=0.3, size=(n, 6))
    gam = np.full(n, 0.05)
    faulted = np.zeros(n, dtype=bool)
    faulted[[2, 7]] = True
    masked = flt.filter_batch(xs, us, packed, DisturbanceEstimate(0, d, gam, fault="non-finite input", faulted=faulted))
    healthy = flt.filter_batch(xs, us, packed, DisturbanceEstimate(0, d, gam))
    d_safe = np.where(faulted[:, None], 0.0, d)
    g_safe = np.where(faulted, np.inf, gam)
    expected = flt.filter_batch(xs, us, packed, DisturbanceEstimate(0, d_safe, g_safe))
    np.testing.assert_array_equal(masked.u, expected.u)
    np.testing.assert_array_equal(masked.u[~faulted], healthy.u[~faulted])
    everyone = flt.filter_batch(xs, us, packed, DisturbanceEstimate(0, d, gam, fault="non-finite input"))
    all_capped = flt.filter_batch(xs, us, packed, DisturbanceEstimate(0, np.zeros((n, 6)), np.full(n, np.inf)))
    np.testing.assert_array_equal(everyone.u, all_capped.u)
    # the check can fail: a mask-blind filter would treat the healthy envs like the faulted ones
    assert not np.array_equal(masked.u, everyone.u)


def _lagged(est: DisturbanceEstimate, u_bar: np.ndarray, beta: np.ndarray) -> DisturbanceEstimate:
    return dataclasses.replace(est, input_state=u_bar, input_gain=beta)


@settings(max_examples=40)
@given(
    seed=st.integers(0, 2**31 - 1),
    model=st.sampled_from(sorted(MODELS)),
    method=st.sampled_from(["dob-cbf", "res-dob-cbf"]),
)
def test_lag_aware_rows_hold_for_the_input_at_the_end_of_the_next_period(seed: int, model: str, method: str) -> None:
    """With ``ū`` and ``β`` in the estimate the rows are ``(β∘a)·u ≥ b − a·((1 − β)∘ū)``: the held-command
    rows written for ``ū⁺ = ū + β·(u − ū)``, and the filtered action satisfies them whenever feasible."""
    rng = np.random.default_rng(seed)
    m = MODELS[model]
    flt = _make(m, method, "exact")
    x = random_state(rng)
    lo, hi = m.control_bounds.lower_array, m.control_bounds.upper_array
    u_bar = rng.uniform(lo, hi)
    beta = rng.uniform(0.05, 1.0, size=2)
    scene = random_scene(rng)
    held = flt.constraints(x, SafetyContext(scene, disturbance=D_OK))
    ctx = SafetyContext(scene, disturbance=_lagged(D_OK, u_bar, beta))
    lagged = flt.constraints(x, ctx)
    np.testing.assert_allclose(lagged.a, held.a * beta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(lagged.b, held.b - held.a @ ((1 - beta) * u_bar), rtol=1e-9, atol=1e-9)
    res = flt.filter(x, rng.uniform(1.5 * lo, 1.5 * hi), ctx)
    end = u_bar + beta * (res.u - u_bar)  # the input the robot has at the end of the period
    lhs = held.a[0] @ end
    tol = 1e-7 * (1 + np.abs(held.b[0]))
    if res.feasible:
        assert np.all(lhs >= held.b[0] - tol)
    else:
        assert res.slack > 0 and np.all(lagged.a[0] @ res.u + res.slack >= lagged.b[0] - tol)
    batch = flt.filter_batch(x[None, :], res.u_nominal[None, :], [ctx])
    np.testing.assert_allclose(batch.u[0], res.u, atol=1e-9)


def test_a_unit_gain_lag_gives_the_held_command_rows_and_a_broken_u_bar_fails_closed() -> None:
    rng = np.random.default_rng(5)
    m = MODELS["point"]
    flt = _make(m, "dob-cbf", "exact")
    x, scene = random_state(rng), random_scene(rng)
    u_nom = np.array([1.0, 0.3])
    held = flt.filter(x, u_nom, SafetyContext(scene, disturbance=D_OK))
    unit = flt.filter(x, u_nom, SafetyContext(scene, disturbance=_lagged(D_OK, rng.uniform(-1, 1, 2), np.ones(2))))
    np.testing.assert_allclose(unit.u, held.u, atol=1e-9)
    broken = flt.filter(x, u_nom, SafetyContext(scene, disturbance=_lagged(D_OK, np.array([np.nan, 0.0]), np.ones(2))))
    assert broken.fallback is not None and "lagged input" in broken.fallback
    np.testing.assert_array_equal(broken.u, flt.backup_action)
    with pytest.raises(InvalidInputError, match="input_gain"):
        flt.filter(x, u_nom, SafetyContext(scene, disturbance=_lagged(D_OK, np.zeros(2), np.array([0.0, 1.5]))))
    with pytest.raises(InvalidInputError, match="input_gain"):
        flt.filter(x, u_nom, SafetyContext(scene, disturbance=dataclasses.replace(D_OK, input_state=np.zeros(2))))


@settings(max_examples=30)
@given(seed=st.integers(0, 2**31 - 1), model=st.sampled_from(sorted(MODELS)))
def test_per_row_bounds_subtract_the_gradients_row_by_row_and_cover_every_error_in_the_box(
    seed: int, model: str
) -> None:
    """``Σ_i |∂ψ/∂x_i|·γ_i`` with ``∂ψ/∂x`` checked by finite differences of ψ; it never exceeds
    ``‖∂ψ/∂x‖·‖γ‖₂`` (Hölder), and a row that holds at the filtered action holds for every
    ``d = d̂ + e`` with ``|e_i| ≤ γ_i``."""
    rng = np.random.default_rng(seed)
    m = MODELS[model]
    flt = _make(m, "dob-cbf", "exact")
    x = random_state(rng)
    scene = random_scene(rng)
    gam_rows = np.concatenate([rng.uniform(0.0, 0.1, 2), rng.uniform(0.0, 3.0, 2), [0.0, 0.0]])
    est = dataclasses.replace(D_OK, row_bound=gam_rows)
    ctx, plain = SafetyContext(scene, disturbance=est), SafetyContext(scene, disturbance=D_OK)
    rows, base = flt.constraints(x, ctx), flt.constraints(x, plain)
    c = base.grad_norm[0] * 0.05 - base.b[0]  # c = ∂ψ/∂x·F + ∂ψ/∂t + α ψ, from the Euclidean rows (γ = 0.05)
    eps = 1e-6
    grad = np.zeros((len(scene), 6))
    for i in range(6):
        dx = np.zeros(6)
        dx[i] = eps
        up, dn = flt.constraints(x + dx, plain).psi_last[0], flt.constraints(x - dx, plain).psi_last[0]
        grad[:, i] = (up - dn) / (2 * eps)
    margin = rows.b[0] + c
    np.testing.assert_allclose(margin, np.abs(grad) @ gam_rows, rtol=1e-5, atol=1e-6)
    assert np.all(margin <= base.grad_norm[0] * np.linalg.norm(gam_rows) + 1e-9)
    res = flt.filter(x, rng.uniform(-1.5, 1.5, 2), ctx)
    if res.feasible:
        for _ in range(20):
            e = rng.uniform(-gam_rows, gam_rows)
            assert np.all(rows.a[0] @ res.u + c + grad @ e >= -1e-6 * (1 + np.abs(c)))


def test_per_row_bounds_apply_only_to_converged_healthy_envs() -> None:
    rng = np.random.default_rng(9)
    m = MODELS["point"]
    n = 6
    flt = _make(m, "dob-cbf", "exact", gamma_cap=0.4)
    xs = np.stack([random_state(rng) for _ in range(n)])
    us = rng.uniform(-1.5, 1.5, size=(n, 2))
    packed = pack_specs([SafetyContext(random_scene(rng)) for _ in range(n)])
    d = rng.normal(scale=0.3, size=(n, 6))
    gam = np.array([0.05, np.inf, 0.05, 0.05, 0.05, 0.05])
    faulted = np.zeros(n, dtype=bool)
    faulted[2] = True
    rows = np.array([0.01, 0.01, 0.2, 1.0, 0.0, 0.0])
    est = DisturbanceEstimate(0, d, gam, fault="non-finite input", faulted=faulted, row_bound=rows)
    with_rows = flt.filter_batch(xs, us, packed, est)
    without = flt.filter_batch(xs, us, packed, dataclasses.replace(est, row_bound=None))
    # env 1 (not converged) and env 2 (faulted) keep the Euclidean reading: the same action as without rows
    np.testing.assert_array_equal(with_rows.u[[1, 2]], without.u[[1, 2]])
    # the check can fail: elsewhere the rows change the margin
    assert not np.allclose(with_rows.u[[0, 3, 4, 5]], without.u[[0, 3, 4, 5]])
