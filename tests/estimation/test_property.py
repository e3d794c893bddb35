"""The guarantee: ‖d̂(t) − d(t)‖ ≤ γ for t ≥ T, for any disturbance within the declared constants.

Hypothesis draws Lipschitz disturbances ``d(t, x) = Σ v_k sin(ω_k t + φ_k) + D·tanh(x)``
scaled to use a random share of the declared ``l_t``, ``l_d``, ``b_d``, random
observer gains and periods (shorter, equal or longer than the sample period),
and checks the error at every fine integration time against the bound the
observer reported with the estimate in use. The same check, with the declared
constants understated 10×, must find a violation: the check can fail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver
from tests.estimation.conftest import run_observer, tracking_errors
from tests.estimation.toys import TanhToy, simulate

MS = 1_000_000
TOY = TanhToy(n=3, m=2, k=1.0, b=0.5)
# Declared constants (the "true" declaration the drawn disturbances respect).
L_T, L_D, B_D = 2.0, 0.5, 0.6
THETA = B_D + L_D * math.sqrt(TOY.n)  # ‖D·tanh(x)‖ ≤ ‖D‖·√n
PHI = TOY.xdot_bound(THETA)
DECLARED = DisturbanceAssumptions(l_t=L_T, l_d=L_D, b_d=B_D, theta=THETA, phi=PHI)


@dataclass(frozen=True)
class Case:
    """One drawn disturbance and observer set-up."""

    V: np.ndarray  # (K, n) sinusoid amplitudes
    omega: np.ndarray  # (K,)
    phase: np.ndarray  # (K,)
    D: np.ndarray  # (n, n)
    a: float
    T_ratio: float
    h_ms: int
    jitter: bool
    seed: int

    def d(self, t: float, x: np.ndarray) -> np.ndarray:
        return np.sin(self.omega * t + self.phase) @ self.V + self.D @ np.tanh(x)


@st.composite
def cases(draw) -> Case:
    K = draw(st.integers(1, 3))
    n = TOY.n
    unit = st.floats(-1.0, 1.0, allow_nan=False)
    V = np.array(draw(st.lists(st.lists(unit, min_size=n, max_size=n), min_size=K, max_size=K)))
    omega = np.array(draw(st.lists(st.floats(0.5, 40.0), min_size=K, max_size=K)))
    phase = np.array(draw(st.lists(st.floats(0.0, 2 * math.pi), min_size=K, max_size=K)))
    norms = np.linalg.norm(V, axis=1)
    share_t = draw(st.floats(0.0, 1.0))
    if norms.sum() > 0:
        # Σ‖v_k‖ω_k ≤ l_t (time Lipschitz) and Σ‖v_k‖ ≤ b_d (bound at x = 0).
        V = V * share_t * min(L_T / float(norms @ omega), B_D / float(norms.sum()))
    D = np.array(draw(st.lists(st.lists(unit, min_size=n, max_size=n), min_size=n, max_size=n)))
    share_d = draw(st.floats(0.0, 1.0))
    s = np.linalg.norm(D, 2)
    D = D * (share_d * L_D / s) if s > 0 else D
    return Case(
        V=V,
        omega=omega,
        phase=phase,
        D=D,
        a=draw(st.floats(0.2, 20.0)),
        T_ratio=draw(st.sampled_from([0.3, 0.5, 1.0, 1.0, 2.0, 2.5])),
        h_ms=draw(st.sampled_from([2, 5, 10])),
        jitter=draw(st.booleans()),
        seed=draw(st.integers(0, 2**16)),
    )


def _max_excess(case: Case, assumptions: DisturbanceAssumptions) -> tuple[float, int]:
    """Largest ``‖d̂ − d‖ − γ`` over the fine times with a finite bound, and how many there were."""
    rng = np.random.default_rng(case.seed)
    steps = 60
    h = case.h_ms * MS
    periods = rng.integers(h // 2, 3 * h // 2, size=steps) if case.jitter else h
    x0 = rng.uniform(-1.0, 1.0, size=TOY.n)
    freq = rng.uniform(0.5, 3.0, size=TOY.m)

    def control(t: float) -> np.ndarray:
        return np.sin(freq * t)

    sim = simulate(TOY.f, TOY.g, case.d, x0, control, dt_ns=periods, steps=steps, substeps=4)
    T = case.T_ratio * case.h_ms * 1e-3
    obs = DisturbanceObserver(TOY, a=case.a, T=T, assumptions=assumptions)
    run = run_observer(obs, sim)
    err, bound = tracking_errors(run, sim)
    ok = np.isfinite(bound)
    if not ok.any():
        return -math.inf, 0
    return float(np.max(err[ok] - bound[ok])), int(ok.sum())


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=cases())
def test_error_stays_within_the_bound(case):
    excess, checked = _max_excess(case, DECLARED)
    assert checked > 100, "the bound must become finite after T (the check must not be vacuous)"
    # 1e-6: the trapezoid quadrature's O(h²) error, which γ does not model (see docs/ESTIMATION.md).
    assert excess <= 1e-6, f"‖d̂ − d‖ exceeded γ by {excess:.3g}"


def test_understated_constants_are_caught():
    understated = DECLARED.scaled(0.1)
    found = find(
        cases(),
        lambda c: _max_excess(c, understated)[0] > 0.0,
        settings=settings(max_examples=100, database=None, derandomize=True, phases=[Phase.generate]),
    )
    excess, _ = _max_excess(found, understated)
    assert excess > 0.0
    # ...and the same disturbance is within the honest bound.
    assert _max_excess(found, DECLARED)[0] <= 1e-6
