"""The map between the policy's action space ``[-1, 1]^m`` and a box of controls.

Shared by the simulator training loop and the on-car harness, so that a policy
trained in the simulator drives the car through exactly the same map.
"""

from __future__ import annotations

import numpy as np

from resdob.core import ControlAffineModel, ControlBounds, FloatArray, InvalidInputError


class ActionMap:
    """Maps policy space ``[-1, 1]^m`` to the control box and back.

    Args:
        bounds: The control box, or a model whose ``control_bounds`` it is.
    """

    def __init__(self, bounds: ControlBounds | ControlAffineModel) -> None:
        b = bounds if isinstance(bounds, ControlBounds) else bounds.control_bounds
        self.bounds = b
        self.lo, self.hi = b.lower_array, b.upper_array
        self.half = 0.5 * (self.hi - self.lo)
        self.mid = 0.5 * (self.hi + self.lo)

    @classmethod
    def from_arrays(cls, lower: FloatArray, upper: FloatArray) -> ActionMap:
        """From the box's corners (as stored in a checkpoint)."""
        lo = np.asarray(lower, dtype=np.float64).reshape(-1)
        hi = np.asarray(upper, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise InvalidInputError(f"ActionMap: lower {lo.shape} and upper {hi.shape} differ in shape")
        return cls(ControlBounds(tuple(float(v) for v in lo), tuple(float(v) for v in hi)))

    @property
    def dim(self) -> int:
        """Number of controls."""
        return int(self.lo.shape[0])

    def to_control(self, a: FloatArray) -> FloatArray:
        """``u = mid + half·clip(a, −1, 1)``."""
        return np.asarray(self.mid + self.half * np.clip(a, -1.0, 1.0), dtype=np.float64)

    def to_policy(self, u: FloatArray) -> FloatArray:
        """Inverse of :meth:`to_control` on the box."""
        return np.asarray((np.asarray(u) - self.mid) / self.half, dtype=np.float64)
