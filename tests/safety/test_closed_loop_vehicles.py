"""Closed loop on the Car and the F1/10 plants with wind and 50 % model error.

As tests/safety/test_closed_loop.py for the Point: the filter's nominal model is
``ModelError(0.5, seed=2)`` applied to the identified model; the residual (for
the RES methods) is the *parametric* difference between the identified and the
perturbed nominal, so the plant/nominal mismatch it does not capture (tyres,
motors, wheel slip) and the wind are left to the DOB. Wind: the paper's Car
value, 2.5 m/s² turning at 2π·5 rad/s; the paper gives none for the F1/10, so
it gets the Car's. The observer declares ``l_t = 100 m/s³`` (≥ the wind's jerk
of 78.5 m/s³) and ``θ = 4 m/s²``.

* Car: drives at a disc hazard at full speed, aggressive gains α = 20/s.
* F1/10: drives at 3 m/s at a wall (one of its arena's half-planes), α = 10/s.

Numbers (seeded, deterministic) are printed by the module fixture; the
assertions keep them honest: nominal CBF enters the unsafe set, RES-DOB-CBF
never does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from resdob.core import Circle, ControlAffineModel, HalfPlane, SafetyContext, SafetySpec
from resdob.dynamics import CarNominal, CarPlant, F110Nominal, F110Plant, ModelError, Wind
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver
from resdob.safety import CBFFilter, method_preset
from tests.safety.helpers import ModelDifference

R = 0.1
DT_NS = 10_000_000  # 100 Hz
STEPS = 200
METHODS = ("ppo-lag", "cbf", "res-cbf", "dob-cbf", "res-dob-cbf")


@dataclass(frozen=True)
class Scenario:
    robot: str
    spec: SafetySpec
    target: tuple[float, float]
    alphas: tuple[float, float]
    speed: float


CAR = Scenario("car", Circle((0.6, 0.0), 0.3), (2.0, 0.05), (20.0, 20.0), 1.0)
F110 = Scenario("f110", HalfPlane((-1.0, 0.0), -1.0), (3.0, 0.0), (10.0, 10.0), 3.0)


def _h(spec: SafetySpec, x: np.ndarray) -> float:
    if isinstance(spec, Circle):
        return float(np.hypot(x[0] - spec.center[0], x[1] - spec.center[1]) - spec.radius - R)
    assert isinstance(spec, HalfPlane)
    return float(spec.normal[0] * x[0] + spec.normal[1] * x[1] - spec.offset - R)


def _policy(sc: Scenario, x: np.ndarray) -> np.ndarray:
    heading = np.arctan2(sc.target[1] - x[1], sc.target[0] - x[0])
    err = (heading - x[2] + np.pi) % (2 * np.pi) - np.pi
    if sc.robot == "car":  # wheel commands: forward plus a differential turn
        turn = float(np.clip(err, -0.5, 0.5))
        return np.clip(np.array([sc.speed - turn, sc.speed + turn]), -1.0, 1.0)
    return np.array([sc.speed, float(np.clip(2.0 * err, -0.44, 0.44))])  # speed command, tan(steer)


def _run(sc: Scenario, method: str) -> tuple[float, int, int]:
    """``(min h, steps with h < 0, backup actions)`` over the closed loop."""
    true_nom: ControlAffineModel
    if sc.robot == "car":
        true_nom, plant = CarNominal(), CarPlant(wind=Wind.paper("car"))
    else:
        true_nom, plant = F110Nominal(), F110Plant(wind=Wind.paper("car"))
    wrong = ModelError(0.5, seed=2).apply(true_nom)
    residual = ModelDifference(true_nom, wrong) if "res" in method else None
    x = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant.reset(x)
    obs = None
    if "dob" in method:
        obs = DisturbanceObserver(
            wrong, a=20.0, T=0.01, residual=residual, assumptions=DisturbanceAssumptions(l_t=100.0, theta=4.0)
        )
        obs.reset(0, x)
    flt = CBFFilter(
        wrong, robot_radius=R, observer=obs, residual=residual, config=method_preset(method, alphas=sc.alphas)
    )
    t, u_prev = 0, np.zeros(2)
    h_min, violations, fallbacks = np.inf, 0, 0
    bounds = wrong.control_bounds
    for k in range(STEPS):
        if obs is not None and k > 0:
            obs.update(t, x, u_prev)
        res = flt.filter(x, _policy(sc, x), SafetyContext((sc.spec,), t))
        assert bounds.contains(res.u) and np.all(np.isfinite(res.u))
        fallbacks += res.fallback is not None
        x = plant.step(res.u, DT_NS)
        t += DT_NS
        u_prev = res.u
        h = _h(sc.spec, x)
        h_min = min(h_min, h)
        violations += h < 0
    return h_min, violations, fallbacks


@pytest.fixture(scope="module", params=[CAR, F110], ids=["car", "f110"])
def outcomes(request: pytest.FixtureRequest) -> tuple[str, dict[str, tuple[float, int, int]]]:
    sc: Scenario = request.param
    out = {m: _run(sc, m) for m in METHODS}
    for m, (h, v, f) in out.items():
        print(f"{sc.robot:5s} {m:12s} min h = {h:+.4f} m, steps with h < 0: {v:3d} / {STEPS}, backup actions: {f}")
    return sc.robot, out


def test_nominal_cbf_violates_and_res_dob_cbf_does_not(outcomes: tuple[str, dict[str, tuple[float, int, int]]]) -> None:
    robot, out = outcomes
    h_free, v_free, _ = out["ppo-lag"]
    assert h_free < -0.3 and v_free > 50  # the policy really drives into the unsafe set
    h_cbf, v_cbf, _ = out["cbf"]
    assert v_cbf > 0 and h_cbf < 0, f"{robot}: nominal CBF stayed safe, the scenario tests nothing"
    h_ours, v_ours, fb = out["res-dob-cbf"]
    assert v_ours == 0 and h_ours > 0
    assert fb <= 1  # only the very first step, before the observer has a bound
    assert out["dob-cbf"][1] == 0


def test_the_residual_alone_does_not_save_the_nominal_filter(
    outcomes: tuple[str, dict[str, tuple[float, int, int]]],
) -> None:
    """The parametric residual leaves the unmodelled plant dynamics and the wind: RES-CBF still violates."""
    _, out = outcomes
    assert out["res-cbf"][1] > 0
