"""The observer: the closed-form step against a brute-force predictor, convergence,
batching, gains/mask, residual prior, timestamps and faults."""

from __future__ import annotations

import argparse
import math

import numpy as np
import pytest

from resdob.core import (
    DisturbanceEstimate,
    InvalidInputError,
    ZeroResidual,
    add_config_arguments,
    config_from_args,
    config_from_dict,
    config_to_dict,
    xdot,
)
from resdob.core import DisturbanceObserver as CoreObserver
from resdob.core.checks import check_observer, check_residual
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver, ObserverConfig, error_bound
from tests.estimation.conftest import run_observer, tracking_errors
from tests.estimation.toys import TanhToy, Unicycle, simulate

MS = 1_000_000


def _controls(t: float) -> np.ndarray:
    return np.array([0.8 * math.sin(1.3 * t), 0.6 * math.cos(0.7 * t)])


def _reference(model, a, T_ns, mask, t_ns, xs, us, substeps=64):
    """Brute-force RK4 of the continuous predictor x̂' = F̄ + d̂ − a(x̂ − x_lin(t)) with PC updates on the grid."""
    a = np.broadcast_to(np.asarray(a, float), (model.state_dim,))
    K = np.where(mask, a / np.expm1(a * T_ns * 1e-9), 0.0)
    xhat = xs[0].copy()
    dhat = np.zeros_like(xhat)
    nxt = int(t_ns[0]) + T_ns
    out = [dhat.copy()]
    xts = [np.zeros_like(xhat)]
    for k in range(len(t_ns) - 1):
        t0, t1 = int(t_ns[k]), int(t_ns[k + 1])
        x0, x1, u = xs[k], xs[k + 1], us[k]
        Fbar = 0.5 * (xdot(model, x0, u) + xdot(model, x1, u))

        def xlin(t, t0=t0, t1=t1, x0=x0, x1=x1):
            return x0 + (t - t0) / (t1 - t0) * (x1 - x0)

        def rhs(t, y, dh, Fbar=Fbar, xlin=xlin):
            return Fbar + dh - a * (y - xlin(t))

        events = []
        while nxt <= t1:
            events.append(nxt)
            nxt += T_ns
        start = t0
        for stop in [*events, t1]:
            if stop > start:
                h = (stop - start) / substeps
                t = float(start)
                for _ in range(substeps):
                    k1 = rhs(t, xhat, dhat)
                    k2 = rhs(t + h / 2, xhat + h / 2 * 1e-9 * k1, dhat)
                    k3 = rhs(t + h / 2, xhat + h / 2 * 1e-9 * k2, dhat)
                    k4 = rhs(t + h, xhat + h * 1e-9 * k3, dhat)
                    xhat = xhat + h * 1e-9 / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
                    t += h
            if stop in events:
                dhat = -K * (xhat - xlin(stop))
            start = stop
        out.append(dhat.copy())
        xts.append(xhat - x1)
    return np.asarray(out), np.asarray(xts)


@pytest.mark.parametrize(
    ("T_ms", "periods_ms"),
    [
        (10, 10),  # T = update period (the baseline's setting)
        (30, 10),  # T a multiple of the period
        (3, 10),  # T shorter than the period: sub-stepped instants
        (7, 10),  # T shorter, not a divisor
        (25, 10),  # T longer, not a multiple
        (10, "irregular"),  # CAN-log-like timestamps
        (10, "mostly regular"),  # on-grid (fused fast path) and off-grid updates alternating
    ],
)
def test_closed_form_step_matches_brute_force_predictor(T_ms, periods_ms):
    model = TanhToy()
    rng = np.random.default_rng(1)
    if periods_ms == "irregular":
        periods = rng.integers(3 * MS, 13 * MS, size=40)
    elif periods_ms == "mostly regular":
        periods = np.array(([10] * 4 + [7, 13, 4, 6] + [10] * 3 + [3, 17, 25, 5]) * 3)[:40] * MS
    else:
        periods = periods_ms * MS
    dist = lambda t, x: np.array([0.5 * math.sin(3 * t), 0.2 + 0.1 * math.cos(5 * t), -0.3 * t])  # noqa: E731
    sim = simulate(model.f, model.g, dist, np.array([0.1, -0.2, 0.3]), _controls, dt_ns=periods, steps=40)
    a = np.array([0.5, 2.0, 8.0])
    mask = np.array([True, True, False])
    obs = DisturbanceObserver(model, a=a, T=T_ms * 1e-3, mask=mask)
    obs.reset(0, sim.x[0])
    xts = [obs.x_tilde]
    for k in range(1, len(sim.t_ns)):
        obs.update(int(sim.t_ns[k]), sim.x[k], sim.u[k - 1])
        xts.append(obs.x_tilde)
    run = run_observer(DisturbanceObserver(model, a=a, T=T_ms * 1e-3, mask=mask), sim)
    ref, ref_xt = _reference(model, a, T_ms * MS, mask, sim.t_ns, sim.x, sim.u)
    np.testing.assert_allclose(run.d_hat, ref, atol=1e-9, rtol=1e-7)
    # x̃ = x̂ − x too (in the estimated channels; exact ones are never observed).
    np.testing.assert_allclose(np.asarray(xts)[:, mask], ref_xt[:, mask], atol=1e-11, rtol=1e-7)
    assert np.all(run.d_hat[:, 2] == 0.0), "masked channel must stay exactly 0"


def test_conformance_single_and_checks_on_toys(unicycle, tanh_toy):
    assert isinstance(DisturbanceObserver(unicycle, a=1.0, T=0.01), CoreObserver)
    check_observer(lambda: DisturbanceObserver(unicycle, a=1.0, T=0.01), 4, 2)
    check_observer(lambda: DisturbanceObserver(tanh_toy, a=[1.0, 2.0, 3.0], T=0.004), 3, 2)
    A = DisturbanceAssumptions(l_t=1.0, b_d=1.0)
    check_observer(lambda: DisturbanceObserver(unicycle, a=1.0, T=0.03, assumptions=A, on_backwards="raise"), 4, 2)
    check_residual(ZeroResidual(4, 2), 4, 2)


@pytest.mark.parametrize(("T_ms", "h_ms"), [(10, 10), (2, 10), (20, 5)])
def test_constant_disturbance_converges_within_a_few_periods(unicycle, T_ms, h_ms):
    d = np.array([0.0, 0.0, 0.3, -0.8])  # yaw-rate and acceleration disturbance
    true = Unicycle()
    sim = simulate(true.f, true.g, lambda t, x: d, np.array([0.0, 0.0, 0.2, 0.5]), _controls, dt_ns=h_ms * MS, steps=60)
    A = DisturbanceAssumptions(l_t=0.0, b_d=1.0)
    obs = DisturbanceObserver(unicycle, a=2.0, T=T_ms * 1e-3, assumptions=A)
    run = run_observer(obs, sim)
    T = T_ms * 1e-3
    settle = max(2 * T_ms, 2 * h_ms) * MS
    after = run.t_ns >= settle
    # The PC law settles at e^{−aT}·d (bias (1 − e^{−aT})‖d‖, the bound's second term); the slack is the
    # trapezoid's O(h²) error on the kinematic rows.
    np.testing.assert_allclose(run.d_hat[after], np.tile(math.exp(-2.0 * T) * d, (after.sum(), 1)), atol=2e-4)
    err, bound = tracking_errors(run, sim)
    valid = np.isfinite(bound)
    assert valid[sim.fine_t_s >= settle * 1e-9].all(), "bound must be finite once converged"
    assert np.all(err[valid] <= bound[valid])
    assert np.all(np.isinf(run.bound[run.t_ns < T_ms * MS])), "no finite bound before t = T"


@pytest.mark.parametrize("T", [0.007, 0.01, 0.02])  # off-grid; = period (single steady fast path); 2 periods
def test_batch_equals_stacked_singles(unicycle, T):
    rng = np.random.default_rng(7)
    N, steps = 5, 30
    sims = []
    for i in range(N):
        amp = rng.normal(size=4)
        sims.append(
            simulate(
                unicycle.f,
                unicycle.g,
                lambda t, x, amp=amp: amp * np.sin(4 * t + np.arange(4)),
                rng.normal(size=4),
                lambda t, i=i: _controls(t + i),
                dt_ns=10 * MS,
                steps=steps,
            )
        )
    A = DisturbanceAssumptions(l_t=3.0, b_d=2.0)
    kwargs = dict(a=[1.0, 1.0, 3.0, 3.0], T=T, assumptions=A)
    singles = [run_observer(DisturbanceObserver(unicycle, **kwargs), s) for s in sims]
    batch = DisturbanceObserver(unicycle, **kwargs)
    X = np.stack([s.x for s in sims], axis=1)  # (K, N, n)
    U = np.stack([s.u for s in sims], axis=1)
    batch.reset(0, X[0])
    for k in range(1, steps + 1):
        est = batch.update(int(sims[0].t_ns[k]), X[k], U[k - 1])
        assert est.d_hat.shape == (N, 4) and np.shape(est.bound) == (N,)
        for i in range(N):
            np.testing.assert_allclose(est.d_hat[i], singles[i].d_hat[k], rtol=1e-12, atol=1e-14)
            assert est.bound[i] == singles[i].bound[k]


def test_wrapped_yaw_gives_the_same_estimate(unicycle):
    # A trajectory turning through ±π: wrapping the measured yaw must not change d̂.
    d = np.array([0.1, -0.1, 0.2, 0.3])
    x0 = np.array([0.0, 0.0, math.pi - 0.05, 0.4])
    sim = simulate(unicycle.f, unicycle.g, lambda t, x: d, x0, lambda t: np.array([0.5, 1.0]), dt_ns=10 * MS, steps=30)
    wrapped = sim.x.copy()
    wrapped[:, 2] = (wrapped[:, 2] + math.pi) % (2 * math.pi) - math.pi
    assert np.any(np.abs(np.diff(wrapped[:, 2])) > math.pi), "trajectory must cross the wrap"
    r1 = run_observer(DisturbanceObserver(unicycle, a=1.0, T=0.01), sim)
    sim.x = wrapped
    r2 = run_observer(DisturbanceObserver(unicycle, a=1.0, T=0.01), sim)
    np.testing.assert_allclose(r1.d_hat, r2.d_hat, atol=1e-9)
    # Batch path too.
    obs = DisturbanceObserver(unicycle, a=1.0, T=0.01)
    obs.reset(0, np.stack([wrapped[0], sim.x[0]]))
    for k in range(1, len(sim.t_ns)):
        est = obs.update(int(sim.t_ns[k]), np.stack([wrapped[k], wrapped[k]]), np.stack([sim.u[k - 1]] * 2))
    np.testing.assert_allclose(est.d_hat[0], r1.d_hat[-1], atol=1e-9)


def test_per_channel_gains_set_the_bias(tanh_toy):
    d = np.array([0.5, 0.5, 0.5])
    sim = simulate(tanh_toy.f, tanh_toy.g, lambda t, x: d, np.zeros(3), _controls, dt_ns=20 * MS, steps=10)
    gains = np.array([0.1, 1.0, 10.0])
    run = run_observer(DisturbanceObserver(tanh_toy, a=gains, T=0.02), sim)
    np.testing.assert_allclose(run.d_hat[-1], np.exp(-gains * 0.02) * d, atol=1e-4)  # trapezoid O(h²) slack


# ---------------------------------------------------------------- residual prior


def _model_error_setup():
    nominal = Unicycle(k_v=2.0, k_w=1.5)
    true = Unicycle(k_v=3.0, k_w=0.75)  # 50 % parameter errors
    wind = lambda t, x: np.array([0.0, 0.0, 0.0, 0.25 * math.cos(2 * math.pi * 0.5 * t)])  # noqa: E731
    sim = simulate(true.f, true.g, wind, np.array([0.0, 0.0, 0.3, 0.2]), _controls, dt_ns=10 * MS, steps=150)
    return nominal, true, wind, sim


class _Residual:
    """Δf, Δg = scale·(true − nominal): scale 1 is perfect, others are wrong."""

    def __init__(self, nominal, true, scale):
        self.nominal, self.true, self.scale = nominal, true, scale

    def delta_f(self, x):
        return self.scale * (self.true.f(x) - self.nominal.f(x))

    def delta_g(self, x):
        return self.scale * (self.true.g(x) - self.nominal.g(x))

    def update(self, batch):
        return 0.0


def test_perfect_residual_leaves_only_the_external_disturbance():
    nominal, true, wind, sim = _model_error_setup()
    check_residual(_Residual(nominal, true, 1.0), 4, 2)
    A = DisturbanceAssumptions(l_t=0.25 * math.pi, b_d=0.25)
    mask = np.array([False, False, True, True])
    perfect = run_observer(
        DisturbanceObserver(nominal, a=1.0, T=0.01, residual=_Residual(nominal, true, 1.0), assumptions=A, mask=mask),
        sim,
    )
    none = run_observer(DisturbanceObserver(nominal, a=1.0, T=0.01, mask=mask), sim)
    after = sim.t_ns >= 20 * MS
    wind_at = np.array([wind(t * 1e-9, None) for t in sim.t_ns])
    err_perfect = np.linalg.norm(perfect.d_hat - wind_at, axis=1)[after]
    err_none = np.linalg.norm(none.d_hat - wind_at, axis=1)[after]
    assert err_perfect.max() < 0.01, "with a perfect residual d̂ is the wind"
    assert err_none.max() > 0.3, "without a residual d̂ also carries the model error"
    err, bound = tracking_errors(perfect, sim)
    ok = np.isfinite(bound)
    assert ok.mean() > 0.9 and np.all(err[ok] <= bound[ok])


@pytest.mark.parametrize("scale", [0.0, -1.0, 2.0])
def test_bad_residual_is_compensated(scale):
    # Whatever the residual, F_res + d̂ tracks the true dynamics: the DOB absorbs the residual's error.
    nominal, true, wind, sim = _model_error_setup()
    res = _Residual(nominal, true, scale)
    run = run_observer(DisturbanceObserver(nominal, a=1.0, T=0.01, residual=res), sim)
    after = np.flatnonzero(sim.t_ns >= 20 * MS)
    gaps = []
    for k in after[:-1]:
        x, u = sim.x[k], sim.u[k]
        predicted = xdot(nominal, x, u) + res.delta_f(x) + res.delta_g(x) @ u + run.d_hat[k]
        actual = xdot(true, x, u) + wind(sim.t_ns[k] * 1e-9, x)
        gaps.append(np.linalg.norm(predicted - actual))
    # Residual error up to 2× the model error, and still within a few % of the wind amplitude.
    assert max(gaps) < 0.05


# ---------------------------------------------------------------- timestamps


def _obs(model, **kw):
    kw.setdefault("a", 1.0)
    kw.setdefault("T", 0.01)
    kw.setdefault("assumptions", DisturbanceAssumptions(l_t=1.0, b_d=1.0))
    return DisturbanceObserver(model, **kw)


def test_repeated_timestamp_holds_and_is_counted(unicycle):
    obs = _obs(unicycle)
    x, u = np.zeros(4), np.zeros(2)
    obs.reset(0, x)
    e1 = obs.update(10 * MS, x + 0.01, u)
    e2 = obs.update(10 * MS, x + 5.0, u)  # duplicate frame with different content: dropped
    assert e2 is e1 and obs.stats.repeated == 1
    e3 = obs.update(20 * MS, x + 0.02, u)
    assert e3.fault is None and np.all(np.abs(e3.d_hat) < 10)
    strict = _obs(unicycle, on_repeat="raise")
    strict.reset(0, x)
    with pytest.raises(InvalidInputError, match="repeated"):
        strict.update(0, x, u)


def test_backwards_timestamp_resets_with_a_fault_or_raises(unicycle):
    x, u = np.zeros(4), np.zeros(2)
    obs = _obs(unicycle)
    obs.reset(0, x)
    for k in range(1, 5):
        obs.update(k * 10 * MS, x, u)
    est = obs.update(25 * MS, x, u)
    assert est.fault is not None and "backwards" in est.fault
    assert np.all(est.d_hat == 0) and est.bound == math.inf and est.t_ns == 25 * MS
    assert obs.stats.backwards == 1
    est = obs.update(35 * MS, x, u)
    assert est.fault is None
    strict = _obs(unicycle, on_backwards="raise")
    strict.reset(0, x)
    strict.update(10 * MS, x, u)
    with pytest.raises(InvalidInputError, match="backwards"):
        strict.update(5 * MS, x, u)
    assert strict.update(20 * MS, x, u).fault is None, "a rejected sample leaves the state untouched"


def test_gap_restarts_and_irregular_timestamps_keep_the_bound_honest(unicycle):
    obs = _obs(unicycle, max_gap_s=0.1)
    x, u = np.zeros(4), np.zeros(2)
    obs.reset(0, x)
    obs.update(10 * MS, x, u)
    est = obs.update(300 * MS, x, u)
    assert est.fault is not None and "gap" in est.fault and obs.stats.gaps == 1
    # After the restart the bound reflects each interval's real age.
    obs.update(310 * MS, x, u)
    e = obs.update(320 * MS, x, u)
    assert e.bound == pytest.approx(obs.bound_for_lag(20 * MS))
    e = obs.update(350 * MS, x, u)  # a 30 ms interval: the estimate is used while older
    assert e.bound == pytest.approx(obs.bound_for_lag(30 * MS + 30 * MS))
    assert e.bound > obs.nominal_bound


@pytest.mark.parametrize(("T_ms", "h_ms", "lag_ms"), [(10, 10, 20), (20, 10, 40), (3, 10, 20), (2, 5, 10)])
def test_bound_lag_follows_the_samples(unicycle, T_ms, h_ms, lag_ms):
    # The estimate cannot be fresher than the data: with T < h the lag is 2h, not 2T.
    obs = _obs(unicycle, T=T_ms * 1e-3)
    x, u = np.zeros(4), np.zeros(2)
    obs.reset(0, x)
    bounds = [obs.update(k * h_ms * MS, x, u).bound for k in range(1, 12)]
    assert bounds[-1] == pytest.approx(obs.bound_for_lag(lag_ms * MS))
    if T_ms < h_ms:
        assert bounds[-1] > obs.nominal_bound


def test_timestamps_must_be_integers(unicycle):
    obs = _obs(unicycle)
    with pytest.raises(InvalidInputError, match="integer"):
        obs.reset(0.5, np.zeros(4))
    obs.reset(np.int64(0), np.zeros(4))
    assert obs.update(np.int64(10 * MS), np.zeros(4), np.zeros(2)).t_ns == 10 * MS
    with pytest.raises(InvalidInputError):
        obs.update(20e6, np.zeros(4), np.zeros(2))


# ---------------------------------------------------------------- faults and validation


@pytest.mark.parametrize("bad", ["x_nan", "x_inf", "u_nan"])
def test_nonfinite_input_faults_resets_and_recovers(unicycle, bad):
    obs = _obs(unicycle)
    x, u = np.array([0.0, 0.0, 0.1, 0.3]), np.array([0.2, 0.1])
    obs.reset(0, x)
    t = 0
    for _ in range(5):
        t += 10 * MS
        est = obs.update(t, x, u)
    assert math.isfinite(est.bound)
    xb, ub = x.copy(), u.copy()
    if bad == "x_nan":
        xb[1] = np.nan
    elif bad == "x_inf":
        xb[3] = np.inf
    else:
        ub[0] = np.nan
    t += 10 * MS
    est = obs.update(t, xb, ub)
    assert est.fault is not None and "non-finite" in est.fault
    assert np.all(est.d_hat == 0) and est.bound == math.inf and np.all(np.isfinite(obs.x_tilde))
    assert obs.stats.faults == 1
    t += 10 * MS
    est = obs.update(t, x, u)  # restarts here
    assert est.fault is None and np.all(est.d_hat == 0) and est.bound == math.inf
    t += 10 * MS
    est = obs.update(t, x, u)
    assert math.isfinite(est.bound) and np.all(np.isfinite(est.d_hat))


def test_batch_fault_isolated_to_its_env(unicycle):
    rng = np.random.default_rng(3)
    N = 4
    xs = rng.normal(size=(12, N, 4)) * 0.1 + np.linspace(0, 1, 12)[:, None, None]
    us = rng.normal(size=(12, N, 2)) * 0.3
    clean = _obs(unicycle)
    faulty = _obs(unicycle)
    clean.reset(0, xs[0])
    faulty.reset(0, xs[0])
    for k in range(1, 12):
        xk = xs[k].copy()
        if k == 5:
            xk[2, 0] = np.nan
        e_clean = clean.update(k * 10 * MS, xs[k], us[k - 1])
        e = faulty.update(k * 10 * MS, xk, us[k - 1])
        keep = np.array([True, True, False, True])
        np.testing.assert_array_equal(e.d_hat[keep], e_clean.d_hat[keep])
        np.testing.assert_array_equal(np.asarray(e.bound)[keep], np.asarray(e_clean.bound)[keep])
        if k == 5:
            assert e.fault is not None and "[2]" in e.fault
            assert np.all(e.d_hat[2] == 0) and e.bound[2] == math.inf
        else:
            assert e.fault is None
        if k in (5, 6):
            assert e.bound[2] == math.inf
        if k >= 8:
            assert math.isfinite(e.bound[2]), "env 2 recovers one period after its restart"


def test_per_env_reset(unicycle):
    obs = _obs(unicycle)
    x = np.zeros((3, 4))
    u = np.zeros((3, 2))
    obs.reset(0, x)
    obs.update(10 * MS, x, u)
    e = obs.update(20 * MS, x, u)
    assert np.all(np.isfinite(e.bound))
    jumped = x.copy()
    jumped[1] = [5.0, 5.0, 1.0, 0.0]  # env 1 was re-spawned
    sel = np.array([False, True, False])
    obs.reset(20 * MS, jumped, envs=sel)
    assert obs.estimate.bound[1] == math.inf and np.all(np.isfinite(obs.estimate.bound[[0, 2]]))
    e = obs.update(30 * MS, jumped, u)
    assert np.all(np.abs(e.d_hat) < 1e-9), "no spike from the re-spawn"
    assert math.isfinite(e.bound[1])
    with pytest.raises(InvalidInputError):
        obs.reset(25 * MS, jumped, envs=sel)
    with pytest.raises(InvalidInputError):
        _obs(unicycle).reset(0, np.zeros(4), envs=np.array([True]))


def test_update_before_reset_initialises(unicycle):
    obs = _obs(unicycle)
    est = obs.estimate
    assert np.all(est.d_hat == 0) and est.bound == math.inf and est.d_hat.shape == (4,)
    est = obs.update(5, np.zeros(4), np.zeros(2))
    assert est.t_ns == 5 and est.fault is None and est.bound == math.inf
    est = _obs(unicycle).update(5, np.full(4, np.nan), np.zeros(2))
    assert est.fault is not None and np.all(est.d_hat == 0)


def test_shapes_and_values_are_validated(unicycle):
    obs = _obs(unicycle)
    with pytest.raises(InvalidInputError):
        obs.reset(0, np.zeros(3))
    with pytest.raises(InvalidInputError):
        obs.reset(0, np.array([0.0, np.nan, 0.0, 0.0]))
    obs.reset(0, np.zeros(4))
    with pytest.raises(InvalidInputError):
        obs.update(10, np.zeros((2, 4)), np.zeros(2))
    with pytest.raises(InvalidInputError):
        obs.update(10, np.zeros(4), np.zeros(3))
    with pytest.raises(InvalidInputError):
        obs.update(10, ["a", "b", "c", "d"], np.zeros(2))
    assert obs.update(10, [0, 0, 0, 0], (0, 0)).fault is None  # lists are converted
    for bad in (
        dict(a=0.0, T=0.01),
        dict(a=1.0, T=0.0),
        dict(a=1.0, T=float("nan")),
        dict(a=[1.0, 2.0], T=0.01),
        dict(a=1.0, T=0.01, mask=[True, False]),
        dict(a=1.0, T=0.01, mask=[False] * 4),
        dict(a=1.0, T=0.01, on_backwards="ignore"),
        dict(a=1.0, T=0.01, assumptions={"l_t": 1.0}),
        dict(a=1e4, T=0.01),  # a·T = 100: the estimate would be ~0
    ):
        with pytest.raises(InvalidInputError):
            DisturbanceObserver(unicycle, **bad)


def test_returned_arrays_are_the_callers(unicycle):
    xs = [np.array([0.0, 0.0, 0.0, 0.5]) + 0.01 * k for k in range(4)]
    u = np.array([0.3, -0.2])
    ref, obs = _obs(unicycle), _obs(unicycle)
    ref.reset(0, xs[0])
    obs.reset(0, xs[0].copy())
    for k in range(1, 4):
        expected = ref.update(k * 10 * MS, xs[k], u)
        buf = xs[k].copy()
        est = obs.update(k * 10 * MS, buf, u)
        np.testing.assert_array_equal(est.d_hat, expected.d_hat)
        est.d_hat[:] = 1e6  # the caller scribbling on its copy of d̂...
        buf[:] = 1e6  # ...and on the state buffer it passed in
    np.testing.assert_array_equal(
        obs.update(40 * MS, xs[3] + 0.01, u).d_hat, ref.update(40 * MS, xs[3] + 0.01, u).d_hat
    )


def test_bound_is_reported_with_every_estimate(unicycle):
    A = DisturbanceAssumptions(l_t=2.0, b_d=0.5)
    obs = DisturbanceObserver(unicycle, a=1.5, T=0.01, assumptions=A)
    obs.reset(0, np.zeros(4))
    bounds = [obs.update(k * 10 * MS, np.zeros(4), np.zeros(2)).bound for k in range(1, 6)]
    expected = error_bound(A, a=1.5, T=0.01, state_dim=4)
    assert bounds == pytest.approx([expected] * 5)
    assert obs.nominal_bound == pytest.approx(expected)
    free = DisturbanceObserver(unicycle, a=1.5, T=0.01)
    free.reset(0, np.zeros(4))
    assert free.update(10 * MS, np.zeros(4), np.zeros(2)).bound == math.inf
    assert isinstance(free.estimate, DisturbanceEstimate)


def test_config_round_trip_and_from_config(unicycle):
    cfg = ObserverConfig(a=2.0, T=0.005, exact_channels=(0, 1), on_backwards="raise")
    assert config_from_dict(ObserverConfig, config_to_dict(cfg)) == cfg
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, ObserverConfig)
    parsed = config_from_args(ObserverConfig, parser.parse_args(["--a", "3", "--channel-gains", "1", "2", "3", "4"]))
    assert parsed.a == 3.0 and parsed.channel_gains == (1.0, 2.0, 3.0, 4.0)
    obs = DisturbanceObserver.from_config(unicycle, cfg)
    assert obs.period_ns == 5 * MS and obs.mask.tolist() == [False, False, True, True]
    np.testing.assert_array_equal(obs.gains, [2.0] * 4)
    with pytest.raises(InvalidInputError):
        ObserverConfig(T=-1.0)
    with pytest.raises(InvalidInputError):
        ObserverConfig(exact_channels=(-1,))
    with pytest.raises(InvalidInputError):
        DisturbanceObserver.from_config(unicycle, ObserverConfig(exact_channels=(7,)))
    with pytest.raises(InvalidInputError):
        DisturbanceObserver.from_config(unicycle, ObserverConfig(channel_gains=(1.0, 2.0)))
