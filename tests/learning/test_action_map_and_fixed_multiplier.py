"""ActionMap (shared by sim training and the car), a held Lagrange multiplier, buffer truncation, residual adopt."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from resdob.core import ControlBounds, InvalidInputError, TransitionBatch
from resdob.dynamics import F110Nominal
from resdob.learning import ActionMap, LagrangeConfig, LagrangeMultiplier, MLPResidual, ResidualConfig, RolloutBuffer


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-1.0, 1.0), min_size=2, max_size=2))
def test_action_map_round_trip(a):
    amap = ActionMap(F110Nominal())
    u = amap.to_control(np.array(a))
    assert np.all(u >= amap.lo - 1e-12) and np.all(u <= amap.hi + 1e-12)
    np.testing.assert_allclose(amap.to_policy(u), a, atol=1e-12)


def test_action_map_from_arrays_matches_model_and_clips():
    model = F110Nominal()
    a, b = ActionMap(model), ActionMap.from_arrays(model.control_bounds.lower, model.control_bounds.upper)
    np.testing.assert_array_equal(a.to_control(np.array([3.0, -7.0])), b.to_control(np.array([1.0, -1.0])))
    assert ActionMap(ControlBounds((0.0,), (2.0,))).to_control(np.array([0.0]))[0] == 1.0
    with pytest.raises(InvalidInputError):
        ActionMap.from_arrays([0.0, 0.0], [1.0])


def test_fixed_multiplier_holds_its_value():
    m = LagrangeMultiplier(LagrangeConfig(fixed=True, init=0.0, cost_limit=1.0))
    assert m.update(100.0) == 0.0 and m.value == 0.0
    free = LagrangeMultiplier(LagrangeConfig(cost_limit=1.0))
    assert free.update(100.0) > 0
    with pytest.raises(InvalidInputError):
        m.update(float("nan"))


def test_mark_truncated_cuts_the_trajectory_and_bootstraps():
    buf = RolloutBuffer(4, 1, 1, 1)
    for _ in range(2):
        buf.add(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1), np.zeros(1),
                np.zeros(1), np.zeros(1))  # fmt: skip
    buf.mark_truncated(10.0, 0.0)
    for _ in range(2):
        buf.add(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1), np.zeros(1),
                np.zeros(1), np.zeros(1))  # fmt: skip
    batch = buf.finish(np.zeros(1), np.zeros(1), gamma=0.5, lam=1.0, cost_gamma=0.5, cost_lam=1.0)
    # step 1 ends there with V(next) = 10: r + γ·10 = 6; step 0 sees it: 1 + 0.5·6 = 4
    np.testing.assert_allclose(batch.ret_r, [4.0, 6.0, 1.5, 1.0])
    with pytest.raises(InvalidInputError):
        RolloutBuffer(2, 1, 1, 1).mark_truncated(0.0, 0.0)


def test_residual_adopt_takes_the_learnt_state():
    model = F110Nominal()
    live = MLPResidual(model, ResidualConfig(seed=1))
    learner = copy.deepcopy(live)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(16, 6))
    batch = TransitionBatch(x=x, u=rng.normal(size=(16, 2)), x_next=x + 0.01, dt_s=np.full(16, 0.01))
    learner.update(batch)
    reference = copy.deepcopy(learner)
    assert not np.allclose(live.delta_f(x[:1]), reference.delta_f(x[:1]))
    live.adopt(learner)
    np.testing.assert_array_equal(live.delta_f(x[:4]), reference.delta_f(x[:4]))
    assert live.updates == 1
    live.update(batch)
    reference.update(batch)
    np.testing.assert_array_equal(live.delta_f(x[:4]), reference.delta_f(x[:4]))
    with pytest.raises(InvalidInputError):
        live.adopt(MLPResidual(model, ResidualConfig(seed=2)))
