"""γ(T) from the declared assumptions, and the robust CBF margin helpers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from resdob.core import InvalidInputError
from resdob.estimation import DisturbanceAssumptions, error_bound, robust_disturbance_term, robust_margin


def test_bound_matches_the_baseline_formula():
    # The DOB-CBF baseline's quadrotor example: θ = 5·l_d + b_d, φ = 1.5·θ.
    l_t, l_d, b_d = 0.4, 0.7, 0.3
    theta = 5 * l_d + b_d
    A = DisturbanceAssumptions(l_t=l_t, l_d=l_d, b_d=b_d, state_radius=5.0, phi=1.5 * theta)
    assert A.theta_bound == pytest.approx(theta)
    eta = l_t + l_d * 1.5 * theta
    assert A.eta == pytest.approx(eta)
    for n, a, T in [(6, 1.0, 0.01), (3, 2.5, 0.002), (12, 0.3, 0.05)]:
        expected = math.sqrt(n) * (2 * eta * T + (1 - math.exp(-a * T)) * theta)
        assert error_bound(A, a=a, T=T, state_dim=n) == pytest.approx(expected, rel=1e-12)


def test_bound_shrinks_with_T_and_grows_with_the_constants():
    A = DisturbanceAssumptions(l_t=1.0, b_d=0.5)
    Ts = [0.1, 0.03, 0.01, 0.003, 0.001]
    values = [error_bound(A, a=1.0, T=T, state_dim=4) for T in Ts]
    assert all(b < a for a, b in itertools.pairwise(values))
    assert values[-1] / values[0] == pytest.approx(0.01, rel=0.05)  # linear in T for small aT
    assert error_bound(A.scaled(2.0), a=1.0, T=0.01, state_dim=4) == pytest.approx(2 * values[2])


def test_per_channel_gains_and_mask():
    A = DisturbanceAssumptions(l_t=2.0, b_d=1.0)
    T, eta, theta = 0.02, 2.0, 1.0
    gains = np.array([0.5, 1.0, 4.0])
    per = 2 * eta * T + (1 - np.exp(-gains * T)) * theta
    assert error_bound(A, a=gains, T=T) == pytest.approx(float(np.linalg.norm(per)))
    mask = np.array([False, True, True])
    assert error_bound(A, a=gains, T=T, mask=mask) == pytest.approx(float(np.linalg.norm(per[1:])))
    # Equal gains reduce to the √n form.
    assert error_bound(A, a=[1.0] * 3, T=T) == pytest.approx(error_bound(A, a=1.0, T=T, state_dim=3))


def test_custom_lag():
    A = DisturbanceAssumptions(l_t=1.0, b_d=0.0)
    assert error_bound(A, a=1.0, T=0.01, state_dim=1, lag=0.05) == pytest.approx(0.05)
    assert error_bound(A, a=1.0, T=0.01, state_dim=1) == pytest.approx(0.02)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"l_t": -1.0},
        {"l_t": float("nan")},
        {"l_t": 1.0, "b_d": float("inf")},
        {"l_t": 1.0, "l_d": 1.0, "state_radius": 1.0},  # no phi
        {"l_t": 1.0, "l_d": 1.0, "phi": 1.0},  # no theta/state radius
        {"l_t": True},
    ],
)
def test_assumptions_reject_bad_constants(kwargs):
    with pytest.raises(InvalidInputError):
        DisturbanceAssumptions(**kwargs)


def test_error_bound_rejects_bad_arguments():
    A = DisturbanceAssumptions(l_t=1.0)
    with pytest.raises(InvalidInputError):
        error_bound(A, a=1.0, T=0.0, state_dim=2)
    with pytest.raises(InvalidInputError):
        error_bound(A, a=-1.0, T=0.01, state_dim=2)
    with pytest.raises(InvalidInputError):
        error_bound(A, a=1.0, T=0.01)  # no dimension
    with pytest.raises(InvalidInputError):
        error_bound(A, a=[1.0, 1.0], T=0.01, state_dim=3)  # inconsistent
    with pytest.raises(InvalidInputError):
        error_bound(A, a=1.0, T=0.01, mask=[False, False])
    with pytest.raises(InvalidInputError):
        error_bound(A, a=1.0, T=0.01, state_dim=2, lag=-1.0)


def test_explicit_theta_overrides_the_derived_one():
    A = DisturbanceAssumptions(l_t=0.0, l_d=1.0, b_d=1.0, state_radius=10.0, theta=2.0, phi=1.0)
    assert A.theta_bound == 2.0
    assert DisturbanceAssumptions(l_t=0.0, b_d=0.7).theta_bound == 0.7


def test_a_given_gamma_replaces_the_steady_bound_and_keeps_the_lag_growth():
    declared = DisturbanceAssumptions(l_t=2.0, theta=5.0)
    given_ = DisturbanceAssumptions(l_t=2.0, theta=5.0, gamma=31.7)
    T = 0.02
    assert error_bound(given_, a=1.0, T=T, state_dim=4) == pytest.approx(31.7, rel=1e-12)
    for lag in (0.06, 0.2):  # missed samples: the declared class's growth on top
        grow = error_bound(declared, a=1.0, T=T, state_dim=4, lag=lag) - error_bound(declared, a=1.0, T=T, state_dim=4)
        assert error_bound(given_, a=1.0, T=T, state_dim=4, lag=lag) == pytest.approx(31.7 + grow, rel=1e-12)
    assert given_.scaled(2.0).gamma == pytest.approx(63.4)
    # a given γ below the declared one is the user's to make; the bound never goes negative
    tiny = DisturbanceAssumptions(l_t=2.0, theta=5.0, gamma=0.0)
    assert error_bound(tiny, a=1.0, T=T, state_dim=4) == pytest.approx(0.0, abs=1e-12)
    assert error_bound(tiny, a=1.0, T=T, state_dim=4, lag=0.0) == 0.0
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(InvalidInputError):
            DisturbanceAssumptions(l_t=1.0, gamma=bad)


# ---------------------------------------------------------------- robust margin


def test_robust_margin_is_gradient_norm_times_bound():
    g = np.array([3.0, 4.0, 0.0])
    assert robust_margin(g, 0.5) == pytest.approx(2.5)
    batch = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(robust_margin(batch, np.array([0.5, 2.0])), [2.5, 4.0])
    assert robust_margin(g, 0.5, mask=np.array([True, False, True])) == pytest.approx(1.5)


def test_robust_margin_is_conservative_on_missing_bounds():
    g = np.array([1.0, 0.0])
    assert robust_margin(g, math.inf) == math.inf
    assert robust_margin(g, float("nan")) == math.inf
    assert robust_margin(np.zeros(2), math.inf) == 0.0  # the disturbance cannot act on ψ
    with pytest.raises(InvalidInputError):
        robust_margin(g, -1.0)
    with pytest.raises(InvalidInputError):
        robust_margin(1.0, 1.0)


def test_robust_term_treats_a_nonfinite_estimate_as_a_fault():
    g = np.array([1.0, 2.0])
    assert robust_disturbance_term(g, np.array([np.nan, 0.0]), 0.1) == -math.inf
    assert robust_disturbance_term(np.zeros(2), np.array([np.nan, 0.0]), 0.1) == 0.0
    assert robust_disturbance_term(g, np.array([1.0, 1.0]), 0.0) == pytest.approx(3.0)
    with pytest.raises(InvalidInputError):
        robust_disturbance_term(g, np.zeros(3), 0.1)


vec = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


@given(grad=vec, d_hat=vec, direction=vec, gamma=st.floats(0.0, 5.0), frac=st.floats(0.0, 1.0))
def test_robust_term_lower_bounds_the_true_disturbance_term(grad, d_hat, direction, gamma, frac):
    # Any d with ‖d − d̂‖ ≤ γ: grad·d ≥ grad·d̂ − ‖grad‖·γ (the margin is never too small).
    norm = np.linalg.norm(direction)
    e = np.zeros(3) if norm == 0 else direction / norm * gamma * frac
    d = d_hat + e
    term = robust_disturbance_term(grad, d_hat, gamma)
    assert term <= grad @ d + 1e-9 * (1 + np.abs(grad) @ (np.abs(d) + np.abs(d_hat)))
    # ...and it is tight: the worst e along −grad reaches it.
    gn = np.linalg.norm(grad)
    if gn > 0:
        worst = d_hat - grad / gn * gamma
        assert grad @ worst == pytest.approx(term, abs=1e-8 * (1 + gn * (gamma + np.abs(d_hat).sum())))
