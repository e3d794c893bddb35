"""The observer on the high-fidelity Point and Car plants under the paper's rotating wind.

The true lumped disturbance ``d = ẋ_true − (f̂ + ĝu)`` comes from the plant
(:func:`resdob.dynamics.lumped_disturbance`); its wind share from a wind-free
twin plant put in the same state. The bound's constants are *declared* as
verified upper bounds on the run (measured ‖ḋ‖ and ‖d‖ with a 25 % margin, and
at least the wind's own jerk), then the error is checked against γ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from resdob.core import InvalidInputError, xdot
from resdob.core.checks import check_observer, check_residual
from resdob.dynamics import (
    CarNominal,
    CarPlant,
    F110Nominal,
    ModelError,
    PointNominal,
    PointPlant,
    Wind,
    lumped_disturbance,
)
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver, error_bound

MS = 1_000_000
ROBOTS = {"point": (PointNominal, PointPlant), "car": (CarNominal, CarPlant)}


def _control(robot: str, t: float) -> np.ndarray:
    if robot == "point":
        return np.array([0.6 + 0.3 * math.sin(1.1 * t), 0.5 * math.sin(0.7 * t)])
    base, turn = 0.6 + 0.2 * math.sin(0.9 * t), 0.3 * math.sin(0.6 * t)
    return np.array([base - turn, base + turn])


@dataclass
class PlantRun:
    """Samples of one plant run: states, controls, and the disturbance at fine times."""

    t_ns: np.ndarray  # (K+1,)
    x: np.ndarray  # (K+1, n)
    u: np.ndarray  # (K+1, m), u[k] held over [t_k, t_{k+1})
    d: np.ndarray  # (K+1, n) lumped disturbance at the samples (under u[k])
    d_wind: np.ndarray  # (K+1, n) its wind share
    fine_d: np.ndarray  # (F, n) lumped disturbance at fine times
    fine_k: np.ndarray  # (F,) sample interval of each fine time
    fine_dt_s: float


class OracleResidual:
    """A 'learnt' residual that knows the model error at the latest sample (Δf), scaled.

    ``scale = 1`` is a perfect residual, other scales a wrong one. The test
    harness sets :attr:`value` before each observer update.
    """

    def __init__(self, n: int, m: int, scale: float) -> None:
        self.n, self.m, self.scale = n, m, scale
        self.value = np.zeros(n)

    def delta_f(self, x):
        x = np.asarray(x)
        if x.shape[-1] != self.n:
            raise InvalidInputError("OracleResidual: bad shape")
        return np.broadcast_to(self.scale * self.value, x.shape).copy()

    def delta_g(self, x):
        return np.zeros((*np.shape(x), self.m))

    def update(self, batch):
        return 0.0


def simulate_plant(robot: str, *, h_ms: int, seconds: float, fine: int = 4, nominal=None) -> PlantRun:
    Nominal, Plant = ROBOTS[robot]
    nominal = Nominal() if nominal is None else nominal
    plant, twin = Plant(wind=Wind.paper(robot)), Plant(wind=Wind.none())
    plant.reset(np.array([0.0, 0.0, 0.3, 0.3, 0.0, 0.0]), 0)
    h = h_ms * MS
    steps = round(seconds * 1e9 / h)
    ts, xs, us, ds, dws, fine_d, fine_k = [], [], [], [], [], [], []
    for k in range(steps + 1):
        t = k * h
        u = _control(robot, t * 1e-9)
        x = plant.state
        twin.reset(x, t, actuator=plant.actuator_state)
        d = lumped_disturbance(nominal, plant, u)
        ts.append(t)
        xs.append(x)
        us.append(u)
        ds.append(d)
        dws.append(d - lumped_disturbance(nominal, twin, u))
        if k == steps:
            break
        for j in range(fine):
            fine_d.append(lumped_disturbance(nominal, plant, u))
            fine_k.append(k)
            plant.step(u, h // fine if j < fine - 1 else h - (fine - 1) * (h // fine))
    return PlantRun(
        np.array(ts),
        np.array(xs),
        np.array(us),
        np.array(ds),
        np.array(dws),
        np.array(fine_d),
        np.array(fine_k),
        h * 1e-9 / fine,
    )


def run(obs: DisturbanceObserver, pr: PlantRun, residual: OracleResidual | None = None):
    if residual is not None:
        residual.value = pr.d[0] - pr.d_wind[0]
    obs.reset(int(pr.t_ns[0]), pr.x[0])
    d_hat, bound = [obs.estimate.d_hat], [obs.estimate.bound]
    for k in range(1, len(pr.t_ns)):
        if residual is not None:
            residual.value = pr.d[k] - pr.d_wind[k]  # the model error at the new sample
        est = obs.update(int(pr.t_ns[k]), pr.x[k], pr.u[k - 1])
        assert est.fault is None
        d_hat.append(est.d_hat)
        bound.append(est.bound)
    return np.array(d_hat), np.array(bound)


def declared(pr: PlantRun, robot: str) -> DisturbanceAssumptions:
    """Constants that provably hold on this run: measured ‖ḋ‖, ‖d‖ (+25 %), at least the wind's jerk."""
    rate = np.linalg.norm(np.diff(pr.fine_d, axis=0), axis=1).max() / pr.fine_dt_s
    theta = np.linalg.norm(pr.fine_d, axis=1).max()
    wind = Wind.paper(robot)
    return DisturbanceAssumptions(l_t=1.25 * max(rate, wind.jerk_bound), theta=1.25 * theta)


@pytest.mark.parametrize(("robot", "h_ms"), [("point", 2), ("point", 10), ("car", 2), ("car", 10)])
def test_tracks_the_lumped_disturbance_within_the_bound(robot, h_ms):
    pr = simulate_plant(robot, h_ms=h_ms, seconds=1.5)
    nominal = ROBOTS[robot][0]()
    A = declared(pr, robot)
    obs = DisturbanceObserver(nominal, a=1.0, T=h_ms * 1e-3, assumptions=A)
    d_hat, bound = run(obs, pr)
    err = np.linalg.norm(d_hat[pr.fine_k] - pr.fine_d, axis=1)
    b = bound[pr.fine_k]
    after_T = pr.t_ns[pr.fine_k] >= h_ms * MS
    assert np.all(np.isfinite(b[after_T])), "bound must be finite from t = T"
    # At T = update period the reported bound is the formula's γ(T) itself (lag 2T).
    np.testing.assert_allclose(b[after_T], error_bound(A, a=1.0, T=h_ms * 1e-3, state_dim=6), rtol=1e-12)
    assert np.all(err[after_T] <= b[after_T]), f"max excess {np.max(err[after_T] - b[after_T]):.3g}"
    # Tracking: the estimate removes most of the disturbance (median error vs median ‖d‖).
    magnitude = Wind.paper(robot).magnitude
    med_err, med_d = np.median(err[after_T]), np.median(np.linalg.norm(pr.fine_d, axis=1))
    assert med_err < 0.25 * med_d
    assert med_err < (0.1 if h_ms == 2 else 0.25) * magnitude


@pytest.mark.parametrize("robot", ["point", "car"])
def test_perfect_residual_leaves_the_wind_and_a_bad_one_is_compensated(robot):
    h_ms = 2
    nominal = ModelError(0.5, seed=0).apply(ROBOTS[robot][0]())  # the paper's 50 % parameter error
    pr = simulate_plant(robot, h_ms=h_ms, seconds=1.0, nominal=nominal)
    n, m = nominal.state_dim, nominal.control_dim
    after = pr.t_ns >= 10 * h_ms * MS
    magnitude = Wind.paper(robot).magnitude
    d_model = pr.d - pr.d_wind
    assert np.median(np.linalg.norm(d_model[after], axis=1)) > magnitude, "the model error must be significant"

    perfect = OracleResidual(n, m, 1.0)
    check_residual(perfect, n, m)
    d_perfect, _ = run(DisturbanceObserver(nominal, a=1.0, T=h_ms * 1e-3, residual=perfect), pr, perfect)
    d_none, _ = run(DisturbanceObserver(nominal, a=1.0, T=h_ms * 1e-3), pr)
    wind_err = np.linalg.norm(d_perfect - pr.d_wind, axis=1)[after]
    # With a perfect residual the DOB only has the wind left to estimate...
    assert np.median(wind_err) < 0.1 * magnitude
    # ...while without one its estimate carries the model error too.
    assert np.median(np.linalg.norm(d_none - pr.d_wind, axis=1)[after]) > magnitude

    for scale in (-1.0, 0.5, 2.0):
        bad = OracleResidual(n, m, scale)
        d_bad, _ = run(DisturbanceObserver(nominal, a=1.0, T=h_ms * 1e-3, residual=bad), pr, bad)
        # The DOB absorbs the residual's error: residual + d̂ ≈ the true lumped disturbance.
        total = scale * d_model + d_bad
        gap = np.linalg.norm(total - pr.d, axis=1)[after]
        assert np.median(gap) < 0.1 * magnitude
        assert np.median(np.linalg.norm(d_bad - pr.d_wind, axis=1)[after]) > 0.2 * magnitude


def test_conformance_on_the_nominal_models():
    for Nominal in (PointNominal, CarNominal, F110Nominal):
        nominal = Nominal()
        check_observer(lambda nominal=nominal: DisturbanceObserver(nominal, a=1.0, T=0.01), 6, 2)


def test_prediction_with_the_estimate_matches_the_plant():
    # One step ahead: f̂ + ĝu + d̂ predicts the plant's ẋ far better than the nominal model alone.
    pr = simulate_plant("point", h_ms=2, seconds=0.5)
    nominal = PointNominal()
    d_hat, _ = run(DisturbanceObserver(nominal, a=1.0, T=0.002), pr)
    k = np.arange(20, len(pr.t_ns) - 1)
    nominal_err = [np.linalg.norm(pr.d[i]) for i in k]
    dob_err = [
        np.linalg.norm(xdot(nominal, pr.x[i], pr.u[i]) + d_hat[i] - (xdot(nominal, pr.x[i], pr.u[i]) + pr.d[i]))
        for i in k
    ]
    assert np.median(dob_err) < 0.1 * np.median(nominal_err)
