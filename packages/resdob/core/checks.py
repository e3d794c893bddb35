"""Conformance checks run on every implementation of a core interface.

Like Gymnasium's ``check_env``: each ``check_*`` raises ``AssertionError`` with
a specific message on the first broken promise, so every implementation is
held to the same contract by the same code. Tests call these directly.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

from resdob.core.estimation import DisturbanceEstimate, DisturbanceObserver, ResidualModel, TransitionBatch
from resdob.core.model import ControlAffineModel
from resdob.core.safety import BatchSafetyFilter, FilterResult, SafetyContext, SafetyFilter
from resdob.core.types import InvalidInputError


def _sample_states(model: ControlAffineModel, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.7, size=(n, model.state_dim))


def _expect_invalid(fn: Callable[[], Any], what: str) -> None:
    try:
        fn()
    except InvalidInputError as err:
        if not str(err):
            raise AssertionError(f"{what}: InvalidInputError without a message") from err
        return
    raise AssertionError(f"{what}: expected InvalidInputError")


def check_model(
    model: ControlAffineModel,
    *,
    seed: int = 0,
    samples: int = 6,
    fd_tol: float = 1e-5,
    scalar_types: tuple[str, ...] = ("float", "autodiff", "symbolic"),
) -> None:
    """Check a :class:`ControlAffineModel` against the interface contract.

    Checks: frozen dataclass; names match dimensions; bounds are sane;
    ``f, g, jac_f, jac_g`` shapes for one state and a batch, with the batch
    equal to stacked single calls; Jacobians equal central finite differences;
    NaN or wrongly shaped states raise :class:`InvalidInputError`; and, for
    the requested ``scalar_types``, AutoDiff and symbolic evaluations agree with
    floats (needs pydrake).
    """
    assert dataclasses.is_dataclass(type(model)), f"{model!r}: a model must be a dataclass"
    params = type(model).__dataclass_params__  # type: ignore[attr-defined]
    assert params.frozen, f"{type(model).__name__} must be a frozen dataclass"
    n, m = model.state_dim, model.control_dim
    assert len(model.state_names) == n, "state_names length != state_dim"
    assert len(model.control_names) == m, "control_names length != control_dim"
    assert model.control_bounds.dim == m, "control_bounds dimension != control_dim"
    assert all(0 <= i < n for i in model.angle_indices), "angle_indices out of range"

    xs = _sample_states(model, samples, seed)
    fb, gb, jfb, jgb = model.f(xs), model.g(xs), model.jac_f(xs), model.jac_g(xs)
    assert np.shape(fb) == (samples, n), f"batched f shape {np.shape(fb)}"
    assert np.shape(gb) == (samples, n, m), f"batched g shape {np.shape(gb)}"
    assert np.shape(jfb) == (samples, n, n), f"batched jac_f shape {np.shape(jfb)}"
    assert np.shape(jgb) == (samples, n, m, n), f"batched jac_g shape {np.shape(jgb)}"
    eps = 1e-6
    for k, x in enumerate(xs):
        f, g, jf, jg = model.f(x), model.g(x), model.jac_f(x), model.jac_g(x)
        assert np.shape(f) == (n,) and np.shape(g) == (n, m), "single-state f/g shapes"
        np.testing.assert_allclose(f, fb[k], atol=1e-12, err_msg="batched f != single f")
        np.testing.assert_allclose(g, gb[k], atol=1e-12, err_msg="batched g != single g")
        fd_f = np.empty((n, n))
        fd_g = np.empty((n, m, n))
        for i in range(n):
            dx = np.zeros(n)
            dx[i] = eps
            fd_f[:, i] = (model.f(x + dx) - model.f(x - dx)) / (2 * eps)
            fd_g[:, :, i] = (model.g(x + dx) - model.g(x - dx)) / (2 * eps)
        np.testing.assert_allclose(jf, fd_f, atol=fd_tol, err_msg="jac_f != finite differences")
        np.testing.assert_allclose(jg, fd_g, atol=fd_tol, err_msg="jac_g != finite differences")

    bad = np.full(n, np.nan)
    _expect_invalid(lambda: model.f(bad), "f(NaN state)")
    _expect_invalid(lambda: model.g(np.zeros(n + 1)), "g(wrongly shaped state)")

    if "autodiff" in scalar_types or "symbolic" in scalar_types:
        _check_scalar_generic(model, xs[0], scalar_types)


def _check_scalar_generic(model: ControlAffineModel, x: np.ndarray, scalar_types: tuple[str, ...]) -> None:
    import pydrake.autodiffutils as ad
    import pydrake.symbolic as sym

    ExtractGradient: Any = ad.ExtractGradient
    ExtractValue: Any = ad.ExtractValue
    InitializeAutoDiff: Any = ad.InitializeAutoDiff
    Evaluate: Any = sym.Evaluate
    MakeVectorContinuousVariable: Any = sym.MakeVectorContinuousVariable

    n = model.state_dim
    if "autodiff" in scalar_types:
        xa = InitializeAutoDiff(x).reshape(-1)
        fa = model.f(xa)
        np.testing.assert_allclose(ExtractValue(fa).reshape(-1), model.f(x), atol=1e-12, err_msg="AutoDiff f")
        np.testing.assert_allclose(ExtractGradient(fa), model.jac_f(x), atol=1e-9, err_msg="AutoDiff ∂f/∂x")
        ga = np.asarray(model.g(xa))
        for j in range(model.control_dim):
            col = ga[:, j]
            np.testing.assert_allclose(
                ExtractGradient(col), model.jac_g(x)[:, j, :], atol=1e-9, err_msg="AutoDiff ∂g/∂x"
            )
    if "symbolic" in scalar_types:
        xs = MakeVectorContinuousVariable(n, "x")
        env = {xs[i]: float(x[i]) for i in range(n)}
        fs = np.asarray(model.f(xs))
        gs = np.asarray(model.g(xs))
        np.testing.assert_allclose(
            Evaluate(fs.reshape(-1, 1), env).reshape(-1), model.f(x), atol=1e-12, err_msg="symbolic f"
        )
        np.testing.assert_allclose(Evaluate(gs, env), model.g(x), atol=1e-12, err_msg="symbolic g")


def check_observer(make: Callable[[], DisturbanceObserver], state_dim: int, control_dim: int) -> None:
    """Check a :class:`DisturbanceObserver` (``make`` builds a fresh one).

    Checks: the estimate before any update is ``d̂ = 0, bound = inf``; updates
    return :class:`DisturbanceEstimate` of the right shape and time; a NaN
    input yields a faulted, finite estimate and the observer keeps working;
    a timestamp going backwards is rejected or reported, never silently used.
    """
    obs = make()
    x0, u0 = np.zeros(state_dim), np.zeros(control_dim)
    obs.reset(0, x0)
    est = obs.estimate
    assert isinstance(est, DisturbanceEstimate), "estimate must be a DisturbanceEstimate"
    assert np.shape(est.d_hat) == (state_dim,) and np.allclose(est.d_hat, 0), "initial d_hat must be 0"
    assert np.all(np.isinf(est.bound)), "initial bound must be inf"
    t = 0
    for k in range(5):
        t += 10_000_000
        est = obs.update(t, x0 + 0.01 * k, u0)
        assert isinstance(est, DisturbanceEstimate) and est.t_ns == t, "update must return the estimate at t"
        assert np.shape(est.d_hat) == (state_dim,) and np.all(np.isfinite(est.d_hat)), "d_hat shape/finite"
    t += 10_000_000
    est = obs.update(t, np.full(state_dim, np.nan), u0)
    assert est.fault is not None, "NaN input must be reported as a fault"
    assert np.all(np.isfinite(est.d_hat)), "a fault must not propagate NaN"
    t += 10_000_000
    est = obs.update(t, x0, u0)
    assert np.all(np.isfinite(est.d_hat)), "observer must recover after a fault"
    try:
        est = obs.update(t - 5_000_000, x0, u0)
    except InvalidInputError:
        return
    assert est.fault is not None, "a timestamp going backwards must raise or be reported as a fault"


def check_residual(residual: ResidualModel, state_dim: int, control_dim: int, *, seed: int = 0) -> None:
    """Check a :class:`ResidualModel`: shapes for one state and a batch, finite
    outputs, and an ``update`` that returns a finite loss."""
    rng = np.random.default_rng(seed)
    x = rng.normal(size=state_dim)
    xb = rng.normal(size=(7, state_dim))
    assert np.shape(residual.delta_f(x)) == (state_dim,), "delta_f single shape"
    assert np.shape(residual.delta_g(x)) == (state_dim, control_dim), "delta_g single shape"
    assert np.shape(residual.delta_f(xb)) == (7, state_dim), "delta_f batch shape"
    assert np.shape(residual.delta_g(xb)) == (7, state_dim, control_dim), "delta_g batch shape"
    np.testing.assert_allclose(residual.delta_f(xb)[3], residual.delta_f(xb[3]), atol=1e-6)
    batch = TransitionBatch(
        x=xb, u=rng.normal(size=(7, control_dim)), x_next=xb + 0.01 * rng.normal(size=xb.shape), dt_s=np.full(7, 0.01)
    )
    loss = residual.update(batch)
    assert np.isfinite(loss), "update must return a finite loss"
    assert np.all(np.isfinite(residual.delta_f(xb))), "residual became non-finite after update"


def check_safety_filter(
    flt: SafetyFilter,
    model: ControlAffineModel,
    contexts: list[SafetyContext],
    states: list[np.ndarray],
    *,
    seed: int = 0,
) -> None:
    """Check a :class:`SafetyFilter` on the given states × contexts.

    Checks: every result is a :class:`FilterResult` with a finite action inside
    the control bounds and one barrier value per spec; with no specs the action
    is the (clipped) nominal one; NaN input returns the backup action with
    ``fallback`` set instead of raising. A :class:`BatchSafetyFilter` must also
    give, for each context shared by all the states, the same actions,
    feasibility and fallbacks from one ``filter_batch`` call as from one
    ``filter`` call per state, and confine a NaN state's fallback to its row.
    """
    rng = np.random.default_rng(seed)
    bounds = model.control_bounds
    for x in states:
        for ctx in contexts:
            u_nom = rng.uniform(bounds.lower_array * 1.5, bounds.upper_array * 1.5)
            res = flt.filter(x, u_nom, ctx)
            assert isinstance(res, FilterResult), "filter must return a FilterResult"
            assert np.all(np.isfinite(res.u)), f"non-finite action {res.u}"
            assert bounds.contains(res.u, tol=1e-6), f"action {res.u} outside bounds {bounds}"
            assert np.shape(res.barriers) == (len(ctx.specs),), "one barrier value per spec"
            assert res.solve_time_s >= 0
            if not ctx.specs:
                np.testing.assert_allclose(res.u, bounds.clip(u_nom), atol=1e-6, err_msg="no specs: u != clip(u_nom)")
    ctx = contexts[0]
    res = flt.filter(np.full(model.state_dim, np.nan), np.zeros(model.control_dim), ctx)
    assert res.fallback is not None, "NaN state must produce the backup action with fallback set"
    assert np.all(np.isfinite(res.u)) and bounds.contains(res.u, tol=1e-6), "backup action must be finite, in bounds"
    res = flt.filter(states[0], np.full(model.control_dim, np.nan), ctx)
    assert res.fallback is not None and np.all(np.isfinite(res.u)), "NaN action must produce the backup action"
    if isinstance(flt, BatchSafetyFilter):
        _check_batch(flt, model, contexts, states, rng)


def _check_batch(
    flt: BatchSafetyFilter[Any],
    model: ControlAffineModel,
    contexts: list[SafetyContext],
    states: list[np.ndarray],
    rng: np.random.Generator,
) -> None:
    bounds = model.control_bounds
    xs = np.stack([np.asarray(x, dtype=np.float64) for x in states] + [np.full(model.state_dim, np.nan)])
    us = rng.uniform(bounds.lower_array * 1.5, bounds.upper_array * 1.5, size=(len(xs), model.control_dim))
    for ctx in contexts:
        batch = flt.filter_batch(xs, us, [ctx] * len(xs))
        for i in range(len(xs)):
            one = flt.filter(xs[i], us[i], ctx)
            np.testing.assert_allclose(batch.u[i], one.u, atol=1e-7, err_msg=f"filter_batch row {i} != filter")
            assert bool(batch.feasible[i]) == one.feasible, f"filter_batch row {i}: feasibility differs from filter"
            assert bool(batch.fallback[i]) == (one.fallback is not None), f"filter_batch row {i}: fallback differs"
        assert bool(batch.fallback[-1]), "a NaN state in a batch must produce the backup action in its row"
        assert batch.intervention.shape == (len(xs),) and np.all(np.isfinite(batch.u)), "batch actions finite"
