"""Array aliases, errors and input validation shared by every package.

Arrays are float64 numpy arrays unless a docstring says otherwise. Model code
is scalar-generic: the same functions also accept numpy ``object`` arrays of
Drake ``AutoDiffXd`` or symbolic ``Expression`` values, which is why the
aliases below are deliberately loose.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
"""A float64 array (states, controls, estimates)."""

BoolArray = npt.NDArray[np.bool_]
"""A boolean mask (e.g. which environments of a batch faulted)."""

AnyArray = npt.NDArray[Any]
"""An array of floats, ``AutoDiffXd`` or symbolic ``Expression`` values."""

TimeNs = int
"""A timestamp or duration in integer nanoseconds."""

NS_PER_S = 1_000_000_000


class ResdobError(Exception):
    """Base class of every error this project raises on purpose."""


class InvalidInputError(ResdobError, ValueError):
    """An input had the wrong shape or held a non-finite value.

    Raised instead of letting NaN flow into a model, observer or filter, so that
    the caller (a control loop, a replay) can take its documented fallback.
    """


def seconds_to_ns(t_s: float) -> TimeNs:
    """Convert seconds to integer nanoseconds (rounded to the nearest ns)."""
    return round(float(t_s) * NS_PER_S)


def ns_to_seconds(t_ns: TimeNs) -> float:
    """Convert integer nanoseconds to float seconds."""
    return int(t_ns) / NS_PER_S


def as_state(
    x: Any,
    dim: int,
    *,
    owner: str,
    what: str = "state",
    allow_batch: bool = True,
    check_finite: bool = True,
) -> AnyArray:
    """Return ``x`` as an array of shape ``(dim,)`` or ``(N, dim)``.

    Args:
        x: Array-like input. Float input is converted to float64; object arrays
            (AutoDiff, symbolic) pass through unchanged.
        dim: Expected length of the last axis.
        owner: Name of the model/component, used in the error message.
        what: What ``x`` is ("state", "control", ...), for the message.
        allow_batch: Whether a leading batch axis is accepted.
        check_finite: Reject NaN/inf for float input.

    Raises:
        InvalidInputError: Wrong shape, or non-finite float values.
    """
    if type(x) is np.ndarray and x.dtype == np.float64:
        arr = x  # hot path: already float64, no copy, no conversion
    else:
        arr = np.asarray(x)
        if arr.dtype != object:
            arr = np.asarray(arr, dtype=np.float64)
    shape_ok = (arr.ndim == 1 and arr.shape[0] == dim) or (allow_batch and arr.ndim == 2 and arr.shape[1] == dim)
    if not shape_ok:
        expected = f"({dim},)" + (f" or (N, {dim})" if allow_batch else "")
        raise InvalidInputError(f"{owner}: {what} must have shape {expected}, got {arr.shape}")
    if check_finite and arr.dtype != object and not _all_finite(arr):
        raise InvalidInputError(f"{owner}: {what} holds non-finite values: {arr!r}")
    return arr


def _all_finite(arr: FloatArray) -> bool:
    # The sum is a cheap screen (NaN/inf propagate); only when it is not finite, which
    # may also be overflow of huge finite values, is the exact check needed.
    if arr.ndim == 1 and math.isfinite(arr.sum()):
        return True
    return bool(np.isfinite(arr).all())


def is_finite(*arrays: Any) -> bool:
    """True when every float array given is free of NaN and inf."""
    return all(bool(np.all(np.isfinite(np.asarray(a, dtype=np.float64)))) for a in arrays)
