"""Small control-affine models and a reference simulator for the estimation tests.

They stand in for :mod:`resdob.dynamics` where a test needs exact control over
the true dynamics: the simulator integrates ``ẋ = f(x) + g(x)u + d(t, x)`` with
fine RK4 steps, so the lumped disturbance the observer should find is known.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from resdob.core import ControlBounds, as_state
from tests.core.toys import Unicycle

__all__ = ["Simulated", "TanhToy", "Unicycle", "simulate"]


@dataclass(frozen=True)
class TanhToy:
    """ẋ = −k·tanh(x) + B·u on ``n`` states: bounded drift, so ‖ẋ‖ has a known bound.

    ``B`` is fixed: ``B[i, j] = b`` when ``i % m == j``.
    """

    n: int = 3
    m: int = 2
    k: float = 1.0
    b: float = 0.5

    name = "TanhToy"
    angle_indices: tuple[int, ...] = ()

    @property
    def state_dim(self) -> int:
        return self.n

    @property
    def control_dim(self) -> int:
        return self.m

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(f"x{i}" for i in range(self.n))

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(f"u{j}" for j in range(self.m))

    @property
    def control_bounds(self) -> ControlBounds:
        return ControlBounds((-1.0,) * self.m, (1.0,) * self.m)

    @property
    def B(self) -> np.ndarray:
        B = np.zeros((self.n, self.m))
        for i in range(self.n):
            B[i, i % self.m] = self.b
        return B

    def f(self, x):
        x = as_state(x, self.n, owner=self.name)
        return -self.k * np.tanh(x)

    def g(self, x):
        x = as_state(x, self.n, owner=self.name)
        return np.broadcast_to(self.B, (*x.shape[:-1], self.n, self.m)).copy()

    def jac_f(self, x):
        x = as_state(x, self.n, owner=self.name)
        d = -self.k / np.cosh(x) ** 2
        return d[..., :, None] * np.eye(self.n)

    def jac_g(self, x):
        x = as_state(x, self.n, owner=self.name)
        return np.zeros((*x.shape[:-1], self.n, self.m, self.n))

    def xdot_bound(self, theta: float) -> float:
        """A bound on ‖ẋ‖ for ‖u‖∞ ≤ 1 and ‖d‖ ≤ θ."""
        return self.k * np.sqrt(self.n) + float(np.linalg.norm(self.B, 2)) * np.sqrt(self.m) + theta


Disturbance = Callable[[float, np.ndarray], np.ndarray]
"""``d(t_s, x) -> (n,)``: the lumped disturbance of a test."""


@dataclass
class Simulated:
    """A trajectory of the reference simulator.

    Attributes:
        t_ns: Sample times, shape ``(K,)`` int64.
        x: States at the samples, ``(K, n)``.
        u: Control held over ``[t_k, t_{k+1})``, ``(K, m)`` (last row unused).
        fine_t_s: Fine integration times (s), ``(F,)``.
        fine_d: True disturbance at the fine times, ``(F, n)``.
        fine_k: Index of the sample interval each fine time lies in, ``(F,)``.
    """

    t_ns: np.ndarray
    x: np.ndarray
    u: np.ndarray
    fine_t_s: np.ndarray
    fine_d: np.ndarray
    fine_k: np.ndarray


def simulate(
    true_f: Callable[[np.ndarray], np.ndarray],
    true_g: Callable[[np.ndarray], np.ndarray],
    d: Disturbance,
    x0: np.ndarray,
    control: Callable[[float], np.ndarray],
    *,
    dt_ns: int | np.ndarray,
    steps: int,
    substeps: int = 8,
) -> Simulated:
    """Integrate ``ẋ = f(x) + g(x)u + d(t, x)`` with RK4, ``u`` held per sample.

    ``dt_ns`` is one period or an array of ``steps`` (irregular) periods.
    """
    periods = np.full(steps, dt_ns, dtype=np.int64) if np.ndim(dt_ns) == 0 else np.asarray(dt_ns, dtype=np.int64)
    t_ns = np.concatenate([[0], np.cumsum(periods)])
    n = len(x0)
    xs = np.empty((steps + 1, n))
    us = np.zeros((steps + 1, len(control(0.0))))
    xs[0] = x0
    fine_t, fine_d, fine_k = [], [], []
    x = np.array(x0, dtype=float)
    for k in range(steps):
        t0 = t_ns[k] * 1e-9
        h = periods[k] * 1e-9 / substeps
        u = np.asarray(control(t0), dtype=float)
        us[k] = u

        def rhs(t: float, y: np.ndarray, u: np.ndarray = u) -> np.ndarray:
            return true_f(y) + true_g(y) @ u + d(t, y)

        t = t0
        for _ in range(substeps):
            fine_t.append(t)
            fine_d.append(d(t, x))
            fine_k.append(k)
            k1 = rhs(t, x)
            k2 = rhs(t + h / 2, x + h / 2 * k1)
            k3 = rhs(t + h / 2, x + h / 2 * k2)
            k4 = rhs(t + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        xs[k + 1] = x
    return Simulated(t_ns, xs, us, np.asarray(fine_t), np.asarray(fine_d), np.asarray(fine_k))
