"""The derived held-input class covers the running system: ‖d̂ − d‖ ≤ γ in closed loop.

Closed loop: the dob-cbf / res-dob-cbf filter at the app's default settings,
the paper's disturbances (50 % model error in the filter's model, wind turning
at 5 Hz), batches of Point, Car and F1/10 plants next to an obstacle, RL
commands from an adversarial driver (a random box vertex every step) and a
random one (uniform every step), 5 s each. The class is derived on other seeds
and other drivers, so the check is out of sample.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from resdob.core import InvalidInputError, TransitionBatch
from resdob.estimation import HeldInputClass, input_jump_bound
from resdob.verification.disturbance_class import (
    ClassSettings,
    closed_loop_errors,
    derive_disturbance_class,
    input_model_errors,
    paper_model,
    paper_winds,
)

FAST = ClassSettings(envs=16, steps=120)
ROBOTS = ("point", "car", "f110")


def test_gamma_is_the_stated_sum_and_rejects_bad_input():
    c = HeldInputClass(theta=10.0, lag=4.0, jump=3.0)
    e = math.exp(-0.02)
    assert c.gamma(1.0, 0.02) == pytest.approx(e * 4.0 + (1 - e) * 10.0 + 3.0, rel=1e-15)
    with pytest.raises(InvalidInputError):
        HeldInputClass(theta=-1.0, lag=0.0, jump=0.0)
    with pytest.raises(InvalidInputError):
        HeldInputClass(theta=1.0, lag=math.inf, jump=0.0)
    with pytest.raises(InvalidInputError):
        c.gamma(0.0, 0.02)


@pytest.mark.parametrize("robot", ROBOTS)
def test_jump_bound_is_the_maximum_over_the_box_and_speed_envelope(robot):
    model = paper_model(robot, ClassSettings())
    rows = [0, 1, 2, 3]
    corners = np.zeros((2, 6))
    corners[:, 3] = (-0.5, 2.5)
    j = input_jump_bound(model, rows, corners)
    rng = np.random.default_rng(0)
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    x = np.zeros((4000, 6))
    x[:, 3] = rng.uniform(-0.5, 2.5, 4000)
    x[:, 2] = rng.uniform(-math.pi, math.pi, 4000)
    du = rng.uniform(lo, hi, (4000, 2)) - rng.uniform(lo, hi, (4000, 2))
    jumps = np.linalg.norm(np.einsum("kij,kj->ki", model.g(x)[:, rows, :], du), axis=1)
    assert jumps.max() <= j * (1 + 1e-12)
    # attained at a vertex pair and an envelope end
    vertices = [np.array(v) * (hi - lo) for v in itertools.product((-1, 1), repeat=2)]
    ends = [np.linalg.norm(model.g(c)[rows] @ v) for c in corners for v in vertices]
    assert max(ends) == pytest.approx(j, rel=1e-12)
    with pytest.raises(InvalidInputError):
        input_jump_bound(model, [7], corners)


@pytest.fixture(scope="module")
def derived():
    return {robot: derive_disturbance_class(robot, settings=FAST) for robot in ROBOTS}


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("driver", ["vertex", "uniform"])
def test_closed_loop_error_stays_within_the_derived_gamma(derived, robot, driver):
    dc = derived[robot]
    run = closed_loop_errors(robot, settings=FAST, driver=driver, steps=250, envs=16, seed=11)
    assert run.errors.shape == (248, 16)
    assert np.all(run.errors <= dc.gamma), f"{robot}: max ‖d̂ − d‖ {run.errors.max():.3g} > γ {dc.gamma:.3g}"
    # the robots move and the filter acts: the check is not on a parked system
    assert run.max_speed > 0.3 and run.interventions > 0.02
    # the jump term is what makes it hold: without it the same run leaves the class
    no_jump = HeldInputClass(theta=dc.cls.theta, lag=dc.cls.lag, jump=0.0).gamma(1.0, 0.02)
    assert run.errors.max() > no_jump


def _fitted_residual(robot):
    """A residual fitted to the plant for a few hundred transitions, then frozen (res-dob-cbf's prior)."""
    from resdob.dynamics import BatchPlant
    from resdob.learning.residual import MLPResidual, ResidualConfig

    model = paper_model(robot, FAST)
    res = MLPResidual(model, ResidualConfig(hidden=(16,), rows=(2, 3), lr=3e-3, seed=0))
    rng = np.random.default_rng(5)
    plant = BatchPlant(robot, 16, wind=paper_winds(robot, 16, FAST, 5))
    plant.reset(np.zeros((16, 6)))
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    u = rng.uniform(lo, hi, (16, 2))
    for k in range(120):
        if k % 10 == 0:
            u = rng.uniform(lo, hi, (16, 2))  # held for 0.2 s segments
        x = plant.state
        x1 = plant.step(u, 20_000_000)
        res.update(TransitionBatch(x=x, u=u, x_next=x1, dt_s=np.full(16, 0.02)))
    assert np.abs(res.delta_g(np.zeros(6))).max() > 0  # it learnt something
    return res


@pytest.mark.parametrize("robot", ROBOTS)
def test_res_dob_cbf_closed_loop_within_its_own_gamma(robot):
    res = _fitted_residual(robot)
    dc = derive_disturbance_class(robot, "res-dob-cbf", FAST, residual=res)
    run = closed_loop_errors(robot, preset="res-dob-cbf", residual=res, settings=FAST, steps=250, envs=16, seed=12)
    assert np.all(run.errors <= dc.gamma), f"{robot}: max ‖d̂ − d‖ {run.errors.max():.3g} > γ {dc.gamma:.3g}"


def test_presets_need_the_right_residual():
    with pytest.raises(InvalidInputError):
        derive_disturbance_class("point", "res-dob-cbf", FAST)
    with pytest.raises(InvalidInputError):
        derive_disturbance_class("point", "cbf", FAST)


@pytest.mark.parametrize("robot", ["point", "car", "f110"])
def test_a_lagged_input_model_removes_most_of_the_jump(robot):
    """The held command leaves the error at the jump's size; the command through a 50 ms lag cuts it to ≤ 40 %.

    The position rows carry no input, so their error is the same either way.
    """
    held = input_model_errors(robot, 0.0, envs=8, steps=60, seed=5)
    lagged = input_model_errors(robot, 0.05, envs=8, steps=60, seed=5)
    assert held.norm_max > 20.0  # the jump J: what the filter's γ would have to cover today
    assert lagged.norm_max < 0.4 * held.norm_max
    np.testing.assert_allclose(lagged.rows_max[:2], held.rows_max[:2])
    assert lagged.norm_p99 <= lagged.norm_max
    with pytest.raises(InvalidInputError):
        input_model_errors(robot, -0.01)


def test_the_lag_aware_filter_loop_reports_per_row_errors_far_below_the_held_ones():
    """closed_loop_errors with the lag in the observer and filter: the per-row maxima are what the
    audit checks, the norm is their Euclidean combination, and the jump is gone."""
    held = closed_loop_errors("point", settings=ClassSettings(), driver="vertex", steps=60, envs=8, seed=4)
    lagged = closed_loop_errors(
        "point",
        settings=ClassSettings(input_lag_s=(0.05, 0.2), row_gamma=(0.02, 0.02, 0.83, 4.6)),
        driver="vertex",
        steps=60,
        envs=8,
        seed=4,
    )
    assert lagged.rows_max.shape == (4,) and held.rows_max.shape == (4,)
    assert lagged.errors.max() <= np.linalg.norm(lagged.rows_max) + 1e-12
    assert lagged.errors.max() < 0.3 * held.errors.max()
    np.testing.assert_array_less(lagged.rows_max[:2], 0.05)  # the position rows carry no input
    with pytest.raises(InvalidInputError, match="row_gamma"):
        ClassSettings(row_gamma=(0.1,))
    with pytest.raises(InvalidInputError, match="input_lag_s"):
        ClassSettings(input_lag_s=(0.0,))
