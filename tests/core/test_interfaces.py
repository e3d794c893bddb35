"""The shared vocabulary the loops rely on: method names, the sim's step record, the batch-filter
Protocol and the one JSON encoding of non-finite numbers."""

from __future__ import annotations

import json
import math
from typing import get_args

import numpy as np
import pytest

from resdob.core import (
    METHOD_NAMES,
    BatchSafetyFilter,
    Circle,
    InvalidInputError,
    MethodName,
    SafetyContext,
    SafetyFilter,
    SafetyStep,
    json_dumps,
    json_float,
    to_jsonable,
)


def test_method_names_are_defined_once():
    from resdob.app.bench.grid import METHODS as GRID_METHODS
    from resdob.safety import METHODS as FILTER_METHODS

    assert METHOD_NAMES == get_args(MethodName) == ("ppo-lag", "cbf", "dob-cbf", "res-cbf", "res-dob-cbf")
    assert FILTER_METHODS is METHOD_NAMES and GRID_METHODS is METHOD_NAMES


def test_safety_step_round_trips_through_info():
    x = np.arange(6.0)
    ctx = SafetyContext(specs=(Circle((1.0, 0.0), 0.2),), t_ns=40)
    step = SafetyStep(state=x, context=ctx, cost=1.0, disturbance=np.ones(6))
    info = {**step.to_info(), "goal_met": False}
    back = SafetyStep.from_info(info)
    assert back.context is ctx and back.cost == 1.0
    np.testing.assert_array_equal(back.state, x)
    np.testing.assert_array_equal(back.disturbance, np.ones(6))


def test_safety_step_defaults_and_rejections():
    minimal = SafetyStep.from_info({"state": [0.0, 1.0]})
    assert minimal.context == SafetyContext() and minimal.cost == 0.0 and minimal.disturbance is None
    # a disturbance of the wrong size is "unknown", not an error
    assert SafetyStep.from_info({"state": np.zeros(6), "disturbance": np.zeros(4)}).disturbance is None
    with pytest.raises(InvalidInputError, match="no 'state'"):
        SafetyStep.from_info({"cost": 0.0})
    with pytest.raises(InvalidInputError, match="one vector"):
        SafetyStep.from_info({"state": np.zeros((2, 6))})
    with pytest.raises(InvalidInputError, match="SafetyContext"):
        SafetyStep.from_info({"state": np.zeros(6), "safety_context": ("not", "a", "context")})


def test_the_real_filter_is_a_batch_filter():
    from resdob.dynamics import PointNominal
    from resdob.safety import CBFFilter, method_preset

    flt = CBFFilter(PointNominal(), robot_radius=0.1, config=method_preset("cbf"))
    assert isinstance(flt, BatchSafetyFilter) and isinstance(flt, SafetyFilter)

    class SingleOnly:
        def filter(self, x, u_nominal, context):
            raise AssertionError("not called")

    assert isinstance(SingleOnly(), SafetyFilter) and not isinstance(SingleOnly(), BatchSafetyFilter)


def test_non_finite_numbers_have_one_encoding():
    obj = {"a": math.inf, "b": [-math.inf, math.nan, 1.5], "c": np.array([np.inf, 2.0]), 3: np.float64(np.nan)}
    text = json_dumps(obj, sort_keys=True)
    assert json.loads(text) == {"a": "inf", "b": ["-inf", "nan", 1.5], "c": ["inf", 2.0], "3": "nan"}
    assert "Infinity" not in text and "NaN" not in text
    assert to_jsonable((np.int64(3), np.bool_(True), None)) == [3, True, None]


def test_json_float_reads_every_spelling_resdob_ever_wrote():
    assert json_float("inf") == math.inf and json_float("-inf") == -math.inf
    assert math.isnan(json_float("nan")) and math.isnan(json_float(None))  # null: older summaries
    assert json_float(2) == 2.0 and json_float(0.5) == 0.5
    for bad in ("Infinity", "1.0", True, [1.0]):
        with pytest.raises(InvalidInputError):
            json_float(bad)
