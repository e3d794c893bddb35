"""Fault handling per environment, and the single-robot fast paths against the general code.

A non-finite input in some environments of a batch must reset exactly those
environments (``d̂ = 0``, ``γ = inf``, named in ``fault`` and flagged in
``faulted``), leave every other environment bit-for-bit as in a run without the
fault, and never let a NaN out. Hypothesis draws which environments fault when,
and how.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver
from tests.estimation.toys import TanhToy, Unicycle

MS = 1_000_000
H = 10 * MS
A = DisturbanceAssumptions(l_t=1.0, b_d=1.0)
KINDS = ("x_nan", "x_inf", "x_-inf", "u_nan", "u_inf")


def _trajectory(N: int, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Smooth states (steps + 1, N, 4) and controls (steps + 1, N, 2) for the unicycle."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps + 1)[:, None, None] * 0.01
    phase = rng.uniform(0, 2 * np.pi, size=(1, N, 4))
    xs = 0.5 * np.sin(3 * t + phase) + rng.normal(scale=0.2, size=(1, N, 4))
    us = 0.5 * np.cos(2 * t + phase[..., :2])
    return xs, us


def _spoil(x: np.ndarray, u: np.ndarray, envs: list[int], kind: str) -> tuple[np.ndarray, np.ndarray]:
    x, u = x.copy(), u.copy()
    value = {"nan": np.nan, "inf": np.inf, "-inf": -np.inf}[kind.split("_")[1]]
    for i in envs:
        if kind.startswith("x"):
            x[i, i % 4] = value
        else:
            u[i, i % 2] = value
    return x, u


@st.composite
def fault_plans(draw):
    N = draw(st.integers(2, 6))
    steps = 14
    plan = draw(
        st.lists(
            st.tuples(st.frozensets(st.integers(0, N - 1), max_size=N), st.sampled_from(KINDS)),
            min_size=steps,
            max_size=steps,
        )
    )
    T_ratio = draw(st.sampled_from([0.5, 1.0, 1.0, 2.0, 2.5]))
    return N, plan, T_ratio, draw(st.integers(0, 2**16))


@settings(deadline=None)  # examples: the hypothesis profile (tests/conftest.py)
@given(case=fault_plans())
def test_batch_faults_reset_only_their_envs(case):
    N, plan, T_ratio, seed = case
    steps = len(plan)
    recover = 8  # finite steps at the end: every env must have a finite bound again
    xs, us = _trajectory(N, steps + recover, seed)
    model = Unicycle()
    kw = dict(a=[1.0, 1.0, 3.0, 3.0], T=T_ratio * H * 1e-9, assumptions=A)
    clean, faulty = DisturbanceObserver(model, **kw), DisturbanceObserver(model, **kw)
    clean.reset(0, xs[0])
    faulty.reset(0, xs[0])
    ever = np.zeros(N, dtype=bool)
    for k in range(1, steps + recover + 1):
        envs, kind = plan[k - 1] if k <= steps else (frozenset(), "x_nan")
        now = np.zeros(N, dtype=bool)
        now[list(envs)] = True
        x, u = _spoil(xs[k], us[k - 1], sorted(envs), kind)
        ref = clean.update(k * H, xs[k], us[k - 1])
        est = faulty.update(k * H, x, u)
        bound = np.asarray(est.bound)
        assert not np.isnan(est.d_hat).any() and not np.isnan(bound).any()
        assert np.isfinite(est.d_hat).all()
        assert faulty.estimate is est
        if now.any():
            assert est.fault is not None and str(sorted(envs)) in est.fault
            assert est.faulted is not None and est.faulted.dtype == bool
            np.testing.assert_array_equal(est.faulted, now)
            assert np.all(est.d_hat[now] == 0.0) and np.all(bound[now] == math.inf)
        else:
            assert est.fault is None and est.faulted is None
        ever |= now
        # Environments that never faulted are untouched, bit for bit.
        np.testing.assert_array_equal(est.d_hat[~ever], ref.d_hat[~ever])
        np.testing.assert_array_equal(bound[~ever], np.asarray(ref.bound)[~ever])
    assert np.all(np.isfinite(np.asarray(faulty.estimate.bound))), "faulted envs recover once fed finite samples"
    assert faulty.stats.faults == sum(1 for envs, _ in plan if envs)


def test_faulted_mask_on_whole_batch_restarts_and_none_for_one_robot():
    model = Unicycle()
    batch = DisturbanceObserver(model, a=1.0, T=0.01, assumptions=A)
    x, u = np.zeros((3, 4)), np.zeros((3, 2))
    batch.reset(0, x)
    batch.update(H, x, u)
    back = batch.update(H // 2, x, u)  # backwards: the whole batch restarts
    assert back.fault is not None and back.faulted is not None
    np.testing.assert_array_equal(back.faulted, [True, True, True])
    gap = batch.update(H // 2 + 5_000_000_000, x, u)  # a gap beyond max_gap_s
    assert gap.fault is not None and gap.faulted is not None and gap.faulted.all()
    first = DisturbanceObserver(model, a=1.0, T=0.01)
    x0 = x.copy()
    x0[1, 0] = np.nan
    est = first.update(0, x0, u)  # update before reset, with one bad env
    np.testing.assert_array_equal(est.faulted, [False, True, False])
    many = DisturbanceObserver(model, a=1.0, T=0.01)
    many.reset(0, np.zeros((40, 4)))
    xm = np.zeros((40, 4))
    xm[::2, 3] = np.inf
    est = many.update(H, xm, np.zeros((40, 2)))
    assert est.faulted is not None and est.faulted.sum() == 20 and "(20 envs)" in est.fault  # message stays short
    single = DisturbanceObserver(model, a=1.0, T=0.01)
    single.reset(0, np.zeros(4))
    est = single.update(H, np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(2))
    assert est.fault is not None and est.faulted is None


@pytest.mark.parametrize("N", [None, 3])
@pytest.mark.parametrize("T_ms", [30, 25, 3])
def test_fault_between_estimation_instants(N, T_ms):
    # T longer than (or off) the update period: most updates carry no instant; a NaN there faults too.
    model = Unicycle()
    obs = DisturbanceObserver(model, a=1.0, T=T_ms * 1e-3, assumptions=A)
    shape, ushape = ((4,), (2,)) if N is None else ((N, 4), (N, 2))
    x, u = np.full(shape, 0.1), np.full(ushape, 0.2)
    obs.reset(0, x)
    for k in range(1, 12):
        obs.update(k * H, x + 0.01 * k, u)
    xb = x + 0.12
    xb[..., 1] = np.nan  # every env (or the robot)
    est = obs.update(12 * H, xb, u)
    assert est.fault is not None and np.all(est.d_hat == 0) and np.all(np.asarray(est.bound) == math.inf)
    assert np.all(np.isfinite(obs.x_tilde))
    for k in range(13, 30):
        est = obs.update(k * H, x + 0.01 * k, u)
        assert est.fault is None and np.isfinite(est.d_hat).all()
    assert np.all(np.isfinite(np.asarray(est.bound)))


@pytest.mark.parametrize("N", [None, 3])
def test_huge_finite_values_are_not_a_fault(N):
    # The quick finiteness check sums d̂ (or x̃); a sum that overflows while every entry is finite is no fault.
    model = TanhToy(n=4, m=1)
    obs = DisturbanceObserver(model, a=1.0, T=0.01)
    shape, ushape = ((4,), (1,)) if N is None else ((N, 4), (N, 1))
    obs.reset(0, np.zeros(shape))
    for k, x0 in enumerate([5e305, 0.0, 5e305], start=1):  # the first update converges; then steady ones
        est = obs.update(k * H, np.full(shape, x0), np.zeros(ushape))
        assert math.isinf(np.sum(est.d_hat)), "the test must overflow the sum"
        assert est.fault is None and np.isfinite(est.d_hat).all()


@pytest.mark.parametrize("T_ms", [10, 30, 7, 5])
def test_single_fast_paths_match_a_batch_of_one(T_ms):
    # A single robot runs its own kernel (and, at T = period, a steady fast path); a batch of one runs
    # the batch kernel. Same inputs, same numbers — through faults, irregular steps and restarts.
    rng = np.random.default_rng(T_ms)
    model = Unicycle()
    kw = dict(a=[0.5, 1.0, 2.0, 4.0], T=T_ms * 1e-3, assumptions=A, mask=[True, False, True, True])
    one, batch = DisturbanceObserver(model, **kw), DisturbanceObserver(model, **kw)
    x = rng.normal(size=4)
    one.reset(0, x)
    batch.reset(0, x[None])
    t = 0
    for k in range(200):
        t += H if k % 17 else int(rng.integers(1, 3 * H))
        x = x + rng.normal(scale=0.02, size=4)
        if k % 41 == 40:
            x[2] += 2 * np.pi  # a yaw wrap
        u = rng.uniform(-1, 1, size=2)
        xin = x.copy()
        if k % 53 == 52:
            xin[0] = np.nan
        e1 = one.update(t, xin, u)
        eb = batch.update(t, xin[None], u[None])
        np.testing.assert_allclose(e1.d_hat, eb.d_hat[0], rtol=1e-12, atol=1e-13)
        assert e1.bound == eb.bound[0] and (e1.fault is None) == (eb.fault is None)
        np.testing.assert_allclose(one.x_tilde, batch.x_tilde[0], rtol=1e-12, atol=1e-13)
    assert one.stats == batch.stats


def test_scribbling_on_a_fast_path_estimate_does_not_reach_the_observer():
    # At T = period the published d̂ is a fresh array and the observer keeps its own (r): an
    # off-grid update afterwards reads the observer's d̂, never the caller's.
    model = Unicycle()
    ref, obs = DisturbanceObserver(model, a=1.0, T=0.01), DisturbanceObserver(model, a=1.0, T=0.01)
    x, u = np.array([0.0, 0.0, 0.1, 0.5]), np.array([0.3, -0.2])
    ref.reset(0, x)
    obs.reset(0, x)
    for k in range(1, 6):
        ref.update(k * H, x + 0.01 * k, u)
        obs.update(k * H, x + 0.01 * k, u).d_hat[:] = 1e6
    t = 5 * H + 3 * MS  # off the grid: x̃ advances from the held d̂
    np.testing.assert_array_equal(obs.update(t, x + 0.06, u).d_hat, ref.update(t, x + 0.06, u).d_hat)
    np.testing.assert_array_equal(obs.x_tilde, ref.x_tilde)
