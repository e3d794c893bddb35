"""The conformance checks accept conforming implementations and reject broken ones."""

import numpy as np
import pytest

from resdob.core import Circle, HalfPlane, SafetyContext, ZeroResidual
from resdob.core.checks import check_model, check_residual, check_safety_filter
from tests.core.toys import BrokenJacobian, ClipFilter, OutOfBoundsFilter


def test_check_model_accepts_a_correct_model_on_all_scalar_types(unicycle):
    check_model(unicycle)


def test_check_model_rejects_a_wrong_jacobian():
    with pytest.raises(AssertionError, match="jac_f"):
        check_model(BrokenJacobian(), scalar_types=())


def test_check_residual_accepts_zero_residual():
    check_residual(ZeroResidual(4, 2), 4, 2)


def _contexts():
    return [SafetyContext(), SafetyContext(specs=(Circle((1.0, 0.0), 0.3), HalfPlane((1.0, 0.0), -2.0)))]


def test_check_safety_filter_accepts_clip_filter(unicycle):
    check_safety_filter(ClipFilter(unicycle), unicycle, _contexts(), [np.zeros(4), np.array([0.5, 0.1, 0.2, 0.3])])


def test_check_safety_filter_rejects_out_of_bounds_action(unicycle):
    with pytest.raises(AssertionError, match="outside bounds"):
        check_safety_filter(OutOfBoundsFilter(unicycle), unicycle, _contexts(), [np.zeros(4)])
