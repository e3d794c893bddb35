"""The observer's kernels and its estimate constructor against the plain formulas they replace."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import DisturbanceEstimate
from resdob.estimation.kernels import SingleKernel, batch_interval, estimate_factory


def _wrap(dx: np.ndarray, angles: tuple[int, ...]) -> np.ndarray:
    out = np.array(dx, dtype=np.float64)
    for i in angles:
        out[..., i] = np.vectorize(lambda v: math.remainder(v, 2 * math.pi))(out[..., i])
    return out


def _reference(x0, x1, F0, F1, G0, G1, u, angles):
    """``(Δx, F₀ + F₁ + (G₀ + G₁)u)`` written out directly."""
    return _wrap(x1 - x0, angles), F0 + F1 + np.einsum("...ij,...j->...i", G0 + G1, u)


@st.composite
def intervals(draw, batch: bool):
    n = draw(st.integers(1, 6))
    m = draw(st.integers(1, 3))
    N = draw(st.integers(1, 5)) if batch else None
    steps = draw(st.integers(1, 4))
    angles = tuple(sorted(draw(st.sets(st.integers(0, n - 1), max_size=n))))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    lead = (N,) if batch else ()
    scale = draw(st.sampled_from([1e-3, 1.0, 20.0]))  # 20 rad: several turns for the angle wrap
    xs = [rng.uniform(-scale, scale, (*lead, n)) for _ in range(steps + 1)]
    Fs = [rng.normal(size=(*lead, n)) for _ in range(steps + 1)]
    Gs = [rng.normal(size=(*lead, n, m)) for _ in range(steps + 1)]
    us = [rng.normal(size=(*lead, m)) for _ in range(steps)]
    dts = [int(v) for v in rng.integers(1, 50_000_000, steps)]
    return angles, xs, Fs, Gs, us, dts


@settings(max_examples=60, deadline=None)
@given(case=intervals(batch=False))
def test_single_kernel_is_minus_two_dbar(case):
    angles, xs, Fs, Gs, us, dts = case
    kernel = SingleKernel(xs[0].copy(), Fs[0], Gs[0], angles)
    for k, dt in enumerate(dts):
        r = kernel.step(xs[k + 1], Fs[k + 1], Gs[k + 1], us[k], dt)
        dx, drift = _reference(xs[k], xs[k + 1], Fs[k], Fs[k + 1], Gs[k], Gs[k + 1], us[k], angles)
        np.testing.assert_allclose(r, -2e9 / dt * dx + drift, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(kernel.x, xs[k + 1])  # the kept end is a copy of the new state


@settings(max_examples=60, deadline=None)
@given(case=intervals(batch=True))
def test_batch_interval_matches_the_formula(case):
    angles, xs, Fs, Gs, us, _ = case
    for k in range(len(us)):
        dx, drift = batch_interval(xs[k], xs[k + 1], Fs[k], Fs[k + 1], Gs[k], Gs[k + 1], us[k], angles)
        ref_dx, ref_drift = _reference(xs[k], xs[k + 1], Fs[k], Fs[k + 1], Gs[k], Gs[k + 1], us[k], angles)
        np.testing.assert_allclose(dx, ref_dx, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(drift, ref_drift, rtol=1e-12, atol=1e-12)


def test_single_kernel_copies_its_inputs_and_clears_the_kept_end():
    n, m = 3, 2
    x0, F0, G0 = np.ones(n), np.full(n, 2.0), np.full((n, m), 3.0)
    kernel = SingleKernel(x0.copy(), F0, G0, ())
    x1, F1, G1, u = np.full(n, 1.5), np.full(n, 4.0), np.full((n, m), 5.0), np.array([1.0, -1.0])
    r = kernel.step(x1, F1, G1, u, 1_000_000_000)
    for v in (x1, F1, G1):  # the caller's arrays may change after the call
        v[...] = np.nan
    np.testing.assert_allclose(r, -2 * 0.5 + 2.0 + 4.0 + 0.0)
    kernel.clear_latest()  # restart from zero: the next interval starts at x = 0, F = G = 0
    x2, F2, G2 = np.full(n, 0.25), np.zeros(n), np.zeros((n, m))
    np.testing.assert_allclose(kernel.step(x2, F2, G2, u, 500_000_000), -4 * 0.25)


def test_fast_estimate_constructor_equals_the_dataclass():
    make = estimate_factory()
    d = np.arange(3.0)
    est = make(7, d, 0.5)
    assert type(est) is DisturbanceEstimate
    assert est == DisturbanceEstimate(7, d, 0.5)  # every field (d_hat compares by identity here)
    assert est.fault is None and est.faulted is None and est.healthy and est.d_hat is d
    with pytest.raises(dataclasses.FrozenInstanceError):
        est.bound = 1.0  # type: ignore[misc]

    @dataclasses.dataclass(frozen=True, slots=True)
    class Checked:
        t_ns: int
        d_hat: np.ndarray
        bound: float
        fault: str | None = None
        faulted: np.ndarray | None = None

        def __post_init__(self) -> None:
            raise AssertionError("validated")

    # A class that validates in __post_init__ (or has other fields) gets its own constructor.
    with pytest.raises(AssertionError, match="validated"):
        estimate_factory(Checked)(1, d, 0.5)
