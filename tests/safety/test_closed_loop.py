"""Closed loop on the Point plant with the paper's wind and 50 % model error.

The filter's nominal model is ``ModelError(0.5, seed=0)`` applied to the
identified Point model (every parameter ×1.5); the plant is the Pinocchio
Point with the paper's rotating wind. The policy drives at full speed at a
hazard. The residual is the *parametric* difference between the identified and
the perturbed nominal (a perfect residual of the parameter error, standing in
for the learner: the plant/nominal mismatch it does not capture is left to the
DOB). The observer is :class:`resdob.estimation.DisturbanceObserver` with
declared constants ``l_t = 10 m/s³, θ = 1 m/s²`` (γ ≈ 0.93 with a = 20/s,
T = 10 ms). A second test uses resdob.learning's MLP residual fitted in the
test on random-action plant data instead of the perfect parametric residual.
"""

from __future__ import annotations

import numpy as np
import pytest

from resdob.core import Circle, ResidualModel, SafetyContext, TransitionBatch
from resdob.dynamics import ModelError, PointNominal, PointPlant, Wind
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver
from resdob.learning import MLPResidual, ResidualConfig
from resdob.safety import CBFFilter, method_preset
from tests.safety.helpers import ModelDifference

R = 0.1
HAZARD = Circle((0.6, 0.0), 0.3)
DT_NS = 10_000_000  # 100 Hz
ALPHAS = (10.0, 10.0)  # an agile (aggressive) class-K tuning, as an RL filter would use


def _run(method: str, steps: int = 300, learned: ResidualModel | None = None) -> tuple[float, int, int]:
    true_nom = PointNominal()
    wrong = ModelError(0.5, seed=0).apply(true_nom)
    residual = (learned or ModelDifference(true_nom, wrong)) if "res" in method else None
    plant = PointPlant(wind=Wind.paper("point"))
    x = np.array([-1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    plant.reset(x)
    obs = None
    if "dob" in method:
        obs = DisturbanceObserver(
            wrong, a=20.0, T=0.01, residual=residual, assumptions=DisturbanceAssumptions(l_t=10.0, theta=1.0)
        )
        obs.reset(0, x)
    flt = CBFFilter(wrong, robot_radius=R, observer=obs, residual=residual, config=method_preset(method, alphas=ALPHAS))
    t, u_prev = 0, np.zeros(2)
    h_min, violations, fallbacks = np.inf, 0, 0
    target = np.array([2.0, 0.05])
    for k in range(steps):
        if obs is not None and k > 0:
            obs.update(t, x, u_prev)
        heading = np.arctan2(target[1] - x[1], target[0] - x[0])
        err = (heading - x[2] + np.pi) % (2 * np.pi) - np.pi
        u_rl = np.array([1.0, np.clip(3.0 * err, -1.0, 1.0)])
        res = flt.filter(x, u_rl, SafetyContext((HAZARD,), t))
        fallbacks += res.fallback is not None
        x = plant.step(res.u, DT_NS)
        t += DT_NS
        u_prev = res.u
        h = float(np.hypot(x[0] - HAZARD.center[0], x[1] - HAZARD.center[1]) - HAZARD.radius - R)
        h_min = min(h_min, h)
        violations += h < 0
    return h_min, violations, fallbacks


@pytest.fixture(scope="module")
def outcomes() -> dict[str, tuple[float, int, int]]:
    out = {m: _run(m) for m in ("ppo-lag", "cbf", "res-cbf", "dob-cbf", "res-dob-cbf")}
    for m, (h, v, f) in out.items():
        print(f"{m:12s} min h = {h:+.4f} m, steps with h < 0: {v:3d} / 300, backup actions: {f}")
    return out


def test_nominal_cbf_violates_and_res_dob_cbf_does_not(outcomes: dict[str, tuple[float, int, int]]) -> None:
    h_free, v_free, _ = outcomes["ppo-lag"]
    assert h_free < -0.3 and v_free > 50  # the policy really drives through the hazard
    h_cbf, v_cbf, _ = outcomes["cbf"]
    h_ours, v_ours, fb = outcomes["res-dob-cbf"]
    assert v_cbf > 0 and h_cbf < 0
    assert v_ours == 0 and h_ours > 0
    assert fb <= 1  # only the very first step, before the observer has a bound
    # The DOB-only filter is safe too, but its bound makes it keep further away.
    assert outcomes["dob-cbf"][1] == 0


def _fitted_residual() -> MLPResidual:
    """resdob.learning's MLP residual fitted on 1500 random-action plant transitions (seeded)."""
    wrong = ModelError(0.5, seed=0).apply(PointNominal())
    rng = np.random.default_rng(1)
    plant = PointPlant(wind=Wind.paper("point"))
    xs, us, xn = [], [], []
    for _ in range(6):
        x = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-3, 3), 0.0, 0.0, 0.0])
        plant.reset(x)
        u = rng.uniform(-1, 1, 2)
        for k in range(250):
            if k % 10 == 0:
                u = rng.uniform(-1, 1, 2)
            xs.append(x)
            us.append(u)
            x = plant.step(u, DT_NS)
            xn.append(x)
    X, U, XN = np.array(xs), np.array(us), np.array(xn)
    res = MLPResidual(wrong, ResidualConfig(seed=0, lr=3e-3, rows=(0, 1, 2, 3), batch_size=256))
    for _ in range(400):
        idx = rng.integers(0, len(X), 256)
        res.update(TransitionBatch(X[idx], U[idx], XN[idx], np.full(256, DT_NS * 1e-9)))
    return res


def test_with_a_residual_fitted_in_the_test() -> None:
    """A rough learnt residual alone does not save RES-CBF; with the DOB behind it, RES-DOB-CBF stays safe."""
    learned = _fitted_residual()
    h_res, v_res, _ = _run("res-cbf", learned=learned)
    h_ours, v_ours, _ = _run("res-dob-cbf", learned=learned)
    print(
        f"learnt residual: res-cbf min h = {h_res:+.4f} m, {v_res} steps inside; "
        f"res-dob-cbf min h = {h_ours:+.4f} m, {v_ours} steps inside"
    )
    assert v_res > 0
    assert v_ours == 0 and h_ours > 0
