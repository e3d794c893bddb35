"""The actuators' lag in the observer's model: ū's arithmetic, the jump it removes, resets and faults."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resdob.core import DisturbanceEstimate, InvalidInputError
from resdob.core.checks import check_observer
from resdob.dynamics import PointNominal
from resdob.estimation import (
    DisturbanceAssumptions,
    DisturbanceObserver,
    InputLag,
    LaggedInputObserver,
    RowBoundObserver,
)

MS = 1_000_000
MODEL = PointNominal()


class Recorder:
    """An inner observer that records the input it is fed (the Protocol's three members)."""

    def __init__(self) -> None:
        self.fed: list[np.ndarray] = []
        self._est = DisturbanceEstimate(t_ns=0, d_hat=np.zeros(6), bound=math.inf)

    def reset(self, t_ns, x, *, envs=None) -> None:
        self._est = DisturbanceEstimate(t_ns=t_ns, d_hat=np.zeros(np.shape(x)), bound=math.inf)

    def update(self, t_ns, x, u) -> DisturbanceEstimate:
        self.fed.append(np.array(u, dtype=np.float64))
        bad = ~np.isfinite(np.asarray(u)).all(axis=-1)
        if np.any(bad):
            self._est = DisturbanceEstimate(
                t_ns, np.zeros(np.shape(x)), math.inf, fault="non-finite input", faulted=np.atleast_1d(bad)
            )
        else:
            self._est = DisturbanceEstimate(t_ns, np.zeros(np.shape(x)), 0.1)
        return self._est

    @property
    def estimate(self) -> DisturbanceEstimate:
        return self._est


def _observer(tau=(0.05, 0.2), period_s=0.02, lag=True):
    inner = DisturbanceObserver(
        MODEL, a=1.0, T=period_s, assumptions=DisturbanceAssumptions(l_t=2.0, theta=5.0), mask=[True] * 4 + [False] * 2
    )
    return LaggedInputObserver(inner, InputLag(tau, period_s), 2) if lag else inner


def test_u_bar_follows_the_first_order_lag_and_the_inner_observer_gets_each_holds_mean():
    tau, T = np.array([0.05, 0.2]), 0.02
    rec = Recorder()
    obs = LaggedInputObserver(rec, InputLag((0.05, 0.2), T), 2)
    obs.reset(0, np.zeros(6))
    u = np.array([1.0, -0.5])
    for k in range(1, 6):
        est = obs.update(k * 20 * MS, np.zeros(6), u)
        expected = u * (1 - np.exp(-k * T / tau))
        np.testing.assert_allclose(est.input_state, expected, rtol=1e-12)
        np.testing.assert_allclose(est.input_gain, 1 - np.exp(-T / tau), rtol=1e-12)
        # the mean over the hold of ū(s) = u + (ū₀ − u)·e^{−s/τ}, by quadrature
        start = u * (1 - np.exp(-(k - 1) * T / tau))
        s = np.linspace(0.0, T, 20001)
        path = u + (start - u)[None, :] * np.exp(-s[:, None] / tau)
        np.testing.assert_allclose(rec.fed[-1], np.trapezoid(path, s, axis=0) / T, rtol=1e-7)


def test_modelling_the_lag_removes_the_jump_of_d_at_command_changes():
    """A plant whose input really lags the command (τ = 50 / 200 ms), no other disturbance:
    with the held command as input d̂ is off by about G·Δu after each change; with ū it is not."""
    tau, T = np.array([0.05, 0.2]), 0.02
    rng = np.random.default_rng(0)
    errors = {}
    for lag in (False, True):
        obs = _observer(lag=lag)
        x, act = np.zeros(6), np.zeros(2)
        obs.reset(0, x)
        worst = 0.0
        for k in range(1, 200):
            u = rng.choice([-1.0, 1.0], size=2)  # a box corner every step: the worst driver for the jump
            if k > 5:
                # d at the start of the new hold, against the estimate in use over it: 0 under the
                # lag model; G(x)·(act − u) with the held command as input
                d = np.zeros(6) if lag else np.asarray(MODEL.g(x)) @ (act - u)
                worst = max(worst, float(np.linalg.norm((np.asarray(obs.estimate.d_hat) - d)[:4])))
            sub = 200
            for _ in range(sub):  # exact lag of the actuator, Euler on the kinematics
                act = u + (act - u) * np.exp(-T / sub / tau)
                x = x + T / sub * (np.asarray(MODEL.f(x)) + np.asarray(MODEL.g(x)) @ act)
            obs.update(k * 20 * MS, x, u)
        errors[lag] = worst
    assert errors[True] < 0.05
    assert errors[False] > 20 * errors[True]


def test_reset_of_some_envs_restarts_only_their_u_bar():
    obs = _observer()
    x = np.zeros((3, 6))
    obs.reset(0, x)
    obs.update(20 * MS, x, np.ones((3, 2)))
    before = obs.input_state
    assert before is not None and np.all(before > 0)
    obs.reset(20 * MS, x, envs=np.array([False, True, False]))
    after = obs.estimate.input_state
    np.testing.assert_array_equal(after[1], 0.0)
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])


def test_a_non_finite_command_restarts_u_bar_of_that_env_only():
    rec = Recorder()
    obs = LaggedInputObserver(rec, InputLag((0.05,), 0.02), 2)
    x = np.zeros((2, 6))
    obs.reset(0, x)
    obs.update(20 * MS, x, np.ones((2, 2)))
    est = obs.update(40 * MS, x, np.array([[np.nan, 1.0], [1.0, 1.0]]))
    assert est.fault is not None
    np.testing.assert_array_equal(est.input_state[0], 0.0)
    assert np.all(np.isfinite(est.input_state)) and np.all(est.input_state[1] > 0.5)


def test_a_timestamp_going_backwards_leaves_u_bar_where_it_was():
    obs = _observer()
    obs.reset(0, np.zeros(6))
    obs.update(20 * MS, np.zeros(6), np.ones(2))
    before = obs.input_state
    est = obs.update(10 * MS, np.zeros(6), -np.ones(2))
    assert est.fault is not None
    np.testing.assert_array_equal(obs.input_state, before)


def test_the_wrapper_passes_the_observer_conformance_check():
    check_observer(_observer, 6, 2)


def test_bad_lags_are_rejected_with_the_field_named():
    for bad in ((), (0.0,), (-0.1, 0.2), (math.nan,), (math.inf,)):
        with pytest.raises(InvalidInputError, match="tau_s"):
            InputLag(bad, 0.02)
    with pytest.raises(InvalidInputError, match="period_s"):
        InputLag((0.05,), 0.0)
    with pytest.raises(InvalidInputError, match="1 or 2 values"):
        LaggedInputObserver(Recorder(), InputLag((0.05, 0.1, 0.2), 0.02), 2)


def test_row_bounds_ride_on_every_estimate_and_compose_with_the_lag():
    inner = _observer(lag=False)
    rows = [0.01, 0.01, 0.5, 3.0, 0.0, 0.0]
    obs = LaggedInputObserver(RowBoundObserver(inner, rows), InputLag((0.05, 0.2), 0.02), 2)
    obs.reset(0, np.zeros(6))
    assert obs.estimate.row_bound is not None
    est = obs.update(20 * MS, np.zeros(6), np.ones(2))
    np.testing.assert_array_equal(est.row_bound, rows)
    assert est.input_state is not None
    check_observer(lambda: RowBoundObserver(_observer(lag=False), rows), 6, 2)
    for bad in ([], [0.1, -0.1], [math.nan]):
        with pytest.raises(InvalidInputError, match="row_bound"):
            RowBoundObserver(inner, bad)
    with pytest.raises(InvalidInputError, match="6-state"):
        RowBoundObserver(inner, [0.1, 0.1]).update(20 * MS, np.zeros(6), np.zeros(2))
