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


class _Batch:
    """What a batch filter returns (the fields the conformance check reads)."""

    def __init__(self, results):
        self.u = np.stack([r.u for r in results])
        self.feasible = np.array([r.feasible for r in results])
        self.fallback = np.array([r.fallback is not None for r in results])
        self.barriers = np.stack([r.barriers for r in results])
        self.intervention = np.array([r.intervention for r in results])
        self._results = results

    def result(self, i):
        return self._results[i]


class BatchClipFilter(ClipFilter):
    def filter_batch(self, x, u_nominal, specs, disturbance=None):
        return _Batch([self.filter(xi, ui, c) for xi, ui, c in zip(x, u_nominal, specs)])


class SkewedBatchFilter(BatchClipFilter):
    """Its batch path disagrees with its single path: a zero action wherever the state is finite."""

    def filter_batch(self, x, u_nominal, specs, disturbance=None):
        batch = super().filter_batch(x, u_nominal, specs, disturbance)
        batch.u = np.zeros_like(batch.u)
        return batch


def test_check_safety_filter_compares_the_batch_path(unicycle):
    states = [np.zeros(4), np.array([0.5, 0.1, 0.2, 0.3])]
    check_safety_filter(BatchClipFilter(unicycle), unicycle, _contexts(), states)
    with pytest.raises(AssertionError, match="filter_batch row"):
        check_safety_filter(SkewedBatchFilter(unicycle), unicycle, _contexts(), states)
