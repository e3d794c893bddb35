"""Interfaces for dynamics: the nominal control-affine model and the plant.

The filter, the observer, the residual learner and the verifier all consume a
:class:`ControlAffineModel`; that one model is the single source of truth for
``ẋ = f(x) + g(x)·u``. Plants (:class:`Plant`) are what the world does and are
never seen by the filter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from resdob.core.types import AnyArray, FloatArray, InvalidInputError


@dataclass(frozen=True)
class ControlBounds:
    """Box bounds on the control input, ``lower ≤ u ≤ upper`` element-wise.

    Attributes:
        lower: Shape ``(m,)``, in the model's control units.
        upper: Shape ``(m,)``; every entry strictly above ``lower``.
    """

    lower: tuple[float, ...]
    upper: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.lower) != len(self.upper) or not self.lower:
            raise InvalidInputError("ControlBounds: lower/upper must be non-empty and equal length")
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise InvalidInputError(f"ControlBounds: need finite lower < upper, got {lo}, {hi}")

    @property
    def dim(self) -> int:
        """Number of controls ``m``."""
        return len(self.lower)

    @property
    def lower_array(self) -> FloatArray:
        """``lower`` as a float64 array of shape ``(m,)``."""
        return np.asarray(self.lower, dtype=np.float64)

    @property
    def upper_array(self) -> FloatArray:
        """``upper`` as a float64 array of shape ``(m,)``."""
        return np.asarray(self.upper, dtype=np.float64)

    def clip(self, u: FloatArray) -> FloatArray:
        """Clip ``u`` (shape ``(m,)`` or ``(N, m)``) into the box."""
        return np.clip(u, self.lower_array, self.upper_array)

    def contains(self, u: FloatArray, tol: float = 1e-9) -> bool:
        """True when every entry of ``u`` lies in the box up to ``tol``."""
        u = np.asarray(u, dtype=np.float64)
        return bool(np.all(u >= self.lower_array - tol) and np.all(u <= self.upper_array + tol))


@runtime_checkable
class ControlAffineModel(Protocol):
    """A nominal model ``ẋ = f(x) + g(x)·u`` (SI units, angles in rad).

    Implementations are frozen dataclasses of parameters with pure methods.
    ``f``/``g`` accept a single state ``(n,)`` or a batch ``(N, n)``, and must be
    scalar-generic: float64 arrays, and numpy object arrays of Drake
    ``AutoDiffXd`` or symbolic ``Expression`` values (use ``np.cos`` etc. on the
    elements, never ``math``). Jacobians are analytic, not finite differences.
    """

    @property
    def name(self) -> str:
        """Short model name, used in error messages and logs."""
        ...

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the ``n`` state entries, in order."""
        ...

    @property
    def control_names(self) -> tuple[str, ...]:
        """Names of the ``m`` control entries, in order."""
        ...

    @property
    def state_dim(self) -> int:
        """``n``."""
        ...

    @property
    def control_dim(self) -> int:
        """``m``."""
        ...

    @property
    def control_bounds(self) -> ControlBounds:
        """Admissible control box."""
        ...

    @property
    def angle_indices(self) -> tuple[int, ...]:
        """State entries that are angles (wrapped to (-π, π] when differenced)."""
        ...

    def f(self, x: AnyArray) -> AnyArray:
        """Drift, shape ``(n,)`` or ``(N, n)``."""
        ...

    def g(self, x: AnyArray) -> AnyArray:
        """Input matrix, shape ``(n, m)`` or ``(N, n, m)``."""
        ...

    def jac_f(self, x: AnyArray) -> AnyArray:
        """``∂f/∂x``, shape ``(n, n)`` or ``(N, n, n)``; ``[i, k] = ∂f_i/∂x_k``."""
        ...

    def jac_g(self, x: AnyArray) -> AnyArray:
        """``∂g/∂x``, shape ``(n, m, n)`` or ``(N, n, m, n)``; ``[i, j, k] = ∂g_ij/∂x_k``."""
        ...


def xdot(model: ControlAffineModel, x: AnyArray, u: AnyArray) -> AnyArray:
    """``f(x) + g(x)·u`` for a single state or a batch (scalar-generic)."""
    gx = model.g(x)
    if np.ndim(x) == 1:
        return model.f(x) + gx @ u
    return model.f(x) + np.einsum("bij,bj->bi", gx, u)


@runtime_checkable
class Plant(Protocol):
    """A high-fidelity simulation of a robot: what the world really does.

    The plant keeps its own internal state (joint velocities, actuator states,
    tyre states) but reports it in the nominal model's state layout so the
    observer, residual learner and tests can compare the two.
    """

    @property
    def name(self) -> str:
        """Short plant name."""
        ...

    @property
    def state(self) -> FloatArray:
        """Current state in the nominal layout, shape ``(n,)``."""
        ...

    @property
    def t_ns(self) -> int:
        """Plant time, integer ns."""
        ...

    def state_derivative(self, u: FloatArray) -> FloatArray:
        """True ``ẋ`` in the nominal layout at the current state under ``u``.

        This is what makes the lumped disturbance ``d = ẋ_true − (f̂ + ĝu)``
        computable at any step, so tests can check an observer against the truth.
        """
        ...

    def reset(self, x0: FloatArray, t_ns: int = 0) -> None:
        """Place the robot at nominal-layout state ``x0`` at time ``t_ns``."""
        ...

    def step(self, u: FloatArray, dt_ns: int) -> FloatArray:
        """Apply control ``u`` (nominal control units) for ``dt_ns``; return the new state."""
        ...


@runtime_checkable
class Policy(Protocol):
    """Anything that maps an observation to a nominal action ``u_RL``."""

    def act(self, obs: FloatArray) -> FloatArray:
        """Return the action for ``obs`` (shape ``(m,)`` or ``(N, m)``)."""
        ...
