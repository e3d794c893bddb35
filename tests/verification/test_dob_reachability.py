"""Reachability worst case of the DOB error vs the analytic γ(T)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resdob.core import InvalidInputError
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver, error_bound
from resdob.verification import (
    DisturbanceClass,
    ReachabilityConfig,
    ZeroModel,
    analytic_gamma,
    paper_error_maps,
    probe_observer_maps,
    worst_case_error,
)
from resdob.verification.dob_reachability import _pl_integral

CFG = ReachabilityConfig(knots_per_period=12)


@pytest.mark.parametrize(("a", "T"), [(1.0, 0.02), (20.0, 0.02), (1.0, 0.1), (5.0, 0.05)])
def test_constant_disturbance_is_dead_beat(a: float, T: float) -> None:
    # the paper's law settles at d̂ = e^{-aT}·d after one period (NOTES §1)
    maps = paper_error_maps(T, a, CFG)
    assert maps.weights is not None
    err = maps.weights @ np.ones(len(maps.knot_times_s))
    np.testing.assert_allclose(err, math.exp(-a * T) - 1.0, atol=1e-12)


@pytest.mark.parametrize(("a", "T"), [(1.0, 0.02), (20.0, 0.01), (0.5, 0.1)])
def test_worst_case_within_per_channel_bound_and_gamma(a: float, T: float) -> None:
    dist = DisturbanceClass(theta=5.0, eta=2.0, state_dim=4)
    gamma = error_bound(DisturbanceAssumptions(l_t=2.0, theta=5.0), a=a, T=T, state_dim=4)
    assert gamma == pytest.approx(analytic_gamma(T, a, 5.0, 2.0, 4))
    res = worst_case_error(paper_error_maps(T, a, CFG), dist, period_s=T, a=a, gamma=gamma, cfg=CFG)
    per_channel = 2 * 2.0 * T * math.exp(-a * T) + (-math.expm1(-a * T)) * 5.0
    assert res.holds and res.worst_error <= gamma
    assert res.worst_error <= per_channel + 1e-9
    # at least the constant-disturbance bias plus one period of drift: the search is not trivial
    assert res.worst_error > (-math.expm1(-a * T)) * 5.0 + 2.0 * T * math.exp(-a * T)
    # the attained worst trajectory is a member of the class
    D = res.worst_trajectory
    assert np.all(np.linalg.norm(D, axis=1) <= 5.0 + 1e-7)
    h = T / CFG.knots_per_period
    assert np.all(np.linalg.norm(np.diff(D, axis=0), axis=1) <= 2.0 * h + 1e-7)


def test_a_bound_that_is_too_small_is_reported_violated() -> None:
    dist = DisturbanceClass(theta=5.0, eta=2.0, state_dim=1)
    res = worst_case_error(paper_error_maps(0.02, 1.0, CFG), dist, period_s=0.02, a=1.0, gamma=0.05, cfg=CFG)
    assert not res.holds and res.worst_error > 0.05 and res.ratio > 1


def _observer_factory(k: int, a: float, T: float):
    A = DisturbanceAssumptions(l_t=2.0, theta=5.0)
    return lambda: DisturbanceObserver(ZeroModel(k), a=a, T=T, assumptions=A)


def test_project_observer_matches_the_paper_law() -> None:
    k, a, T = 2, 1.0, 0.02
    cfg = ReachabilityConfig(knots_per_period=8)
    probed = probe_observer_maps(
        _observer_factory(k, a, T),
        state_dim=k,
        control_dim=1,
        update_dt_ns=20_000_000,
        period_s=T,
        cfg=cfg,
        knots_per_update=8,
    )
    assert probed.isotropic, "channels must be decoupled and alike"
    dist = DisturbanceClass(theta=5.0, eta=2.0, state_dim=k)
    g = analytic_gamma(T, a, 5.0, 2.0, k)
    r_obs = worst_case_error(probed, dist, period_s=T, a=a, gamma=g, cfg=cfg)
    r_pap = worst_case_error(paper_error_maps(T, a, cfg), dist, period_s=T, a=a, gamma=g, cfg=cfg)
    assert r_obs.holds
    assert r_obs.worst_error == pytest.approx(r_pap.worst_error, rel=2e-3)


def test_worst_trajectory_replays_through_the_real_observer() -> None:
    # feed the LP's worst disturbance to the observer and measure the error it really makes
    k, a, T = 1, 1.0, 0.02
    cfg = ReachabilityConfig(knots_per_period=8)
    make = _observer_factory(k, a, T)
    maps = probe_observer_maps(
        make, state_dim=k, control_dim=1, update_dt_ns=20_000_000, period_s=T, cfg=cfg, knots_per_update=8
    )
    dist = DisturbanceClass(theta=5.0, eta=2.0, state_dim=k)
    res = worst_case_error(maps, dist, period_s=T, a=a, gamma=analytic_gamma(T, a, 5.0, 2.0, k), cfg=cfg)
    D = res.worst_trajectory
    x = _pl_integral(D, maps.step_s)
    obs = make()
    obs.reset(0, np.zeros(k))
    errs = []
    held = np.zeros(k)
    window = (cfg.periods - 1) * 8  # the bound is claimed for t ≥ T: the last period
    for kk in range(len(D)):
        if kk >= window:
            errs.append(float(np.linalg.norm(held - D[kk])))  # left limit
        if kk > 0 and kk % 8 == 0:
            held = np.asarray(obs.update((kk // 8) * 20_000_000, x[kk], np.zeros(1)).d_hat)
        if kk >= window:
            errs.append(float(np.linalg.norm(held - D[kk])))
    assert max(errs) == pytest.approx(res.worst_error, rel=1e-6, abs=1e-9)


def test_euler_predictor_variant_is_close_for_small_aT() -> None:
    dist = DisturbanceClass(theta=1.0, eta=1.0, state_dim=1)
    exact = worst_case_error(paper_error_maps(0.02, 1.0, CFG), dist, period_s=0.02, a=1.0, gamma=1.0, cfg=CFG)
    cfg_e = ReachabilityConfig(knots_per_period=12, euler_substeps=4)
    euler = worst_case_error(paper_error_maps(0.02, 1.0, cfg_e), dist, period_s=0.02, a=1.0, gamma=1.0, cfg=cfg_e)
    assert euler.worst_error == pytest.approx(exact.worst_error, rel=1e-2)


@pytest.mark.parametrize(
    "kwargs", [{"knots_per_period": 0}, {"periods": 1}, {"euler_substeps": 5}, {"solver": "mosek"}]
)
def test_bad_config_is_rejected(kwargs: dict) -> None:
    with pytest.raises(InvalidInputError):
        ReachabilityConfig(**kwargs)


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(InvalidInputError):
        paper_error_maps(0.0, 1.0, CFG)
    with pytest.raises(InvalidInputError):
        DisturbanceClass(theta=-1.0, eta=1.0, state_dim=2)
    with pytest.raises(InvalidInputError):
        probe_observer_maps(
            _observer_factory(1, 1.0, 0.02),
            state_dim=1,
            control_dim=1,
            update_dt_ns=15_000_000,
            period_s=0.02,
            cfg=CFG,
        )
