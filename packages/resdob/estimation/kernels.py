"""The observer's shape-specific kernels and its healthy-estimate constructor.

Each update of :class:`resdob.estimation.DisturbanceObserver` needs the
interval's ``F₀ + F₁ + (G₀ + G₁)·u`` and the wrapped state difference ``Δx``
(docs/ESTIMATION.md §1). Two kernels form them, one per shape, and everything
after them is shared:

* :class:`SingleKernel` for one robot ``(n,)``: both interval ends in one small
  buffer, so ``r = −2Δx/h + F₀ + F₁ + (G₀ + G₁)u`` is a single matvec;
* :func:`batch_interval` for a batch ``(N, n)``: row-wise numpy.

:func:`estimate_factory` builds :class:`resdob.core.DisturbanceEstimate` for
the hot path. The tests check each of them against the plain formula.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from resdob.core import DisturbanceEstimate, FloatArray

__all__ = ["SingleKernel", "batch_drift", "batch_interval", "estimate_factory", "new_estimate"]

_TWO_PI = 2.0 * math.pi


class SingleKernel:
    """One robot's interval ends, kept so that ``r = −2·d̄`` is one matvec.

    ``F`` and ``G`` of both ends live in one ``(3 + 2m, n)`` buffer ``Z``, rows
    ``[Δx, F_A, F_B, G_A[:, 0], G_B[:, 0], …, G_A[:, m−1], G_B[:, m−1]]``; the
    ends alternate between slots A and B, and with
    ``w = [−2/h, 1, 1, u₀, u₀, …, u_{m−1}, u_{m−1}]``
    ``r = w·Z = −2Δx/h + F₀ + F₁ + (G₀ + G₁)u``. Storing ``x₁, F₁, G₁`` into the
    buffer is the defensive copy of the caller's arrays.

    Args:
        x: The first state ``(n,)``; the kernel keeps this array as its state
            (the caller hands over an owned copy).
        F: ``F(x)`` ``(n,)``.
        G: ``G(x)`` ``(n, m)``.
        angle_indices: State entries wrapped to ``[−π, π]`` in ``Δx``.
    """

    __slots__ = ("_Z", "_ang", "_dx", "_ends", "_slot", "_w", "_w_dt", "_wu", "x")

    def __init__(self, x: FloatArray, F: FloatArray, G: FloatArray, angle_indices: Sequence[int]) -> None:
        n, m = G.shape
        Z = np.zeros((3 + 2 * m, n))
        w = np.ones(3 + 2 * m)
        self._Z, self._dx = Z, Z[0]
        self._w, self._wu = w, w[3:].reshape(m, 2).T  # u written twice over through a (2, m) view
        self._ends = ((Z[1], Z[3::2].T), (Z[2], Z[4::2].T))
        self._slot = 0
        self._w_dt = 0  # the step length w₀ was written for
        self._ang = tuple(angle_indices)
        self.x = x
        F0, G0 = self._ends[0]
        F0[...] = F
        G0[...] = G

    def step(self, x: FloatArray, F1: FloatArray, G1: FloatArray, u: FloatArray, dt_ns: int) -> FloatArray:
        """Take the new end ``(x, F₁, G₁)`` and return ``r`` for the interval of ``dt_ns`` with ``u`` held.

        The new end becomes the kept one: the next step's interval starts there.
        """
        dx = self._dx
        xs = self.x
        np.subtract(x, xs, out=dx)
        for i in self._ang:
            v = float(dx[i])
            if v > math.pi or v < -math.pi:
                dx[i] = v - _TWO_PI * math.floor(v / _TWO_PI + 0.5)
        xs[...] = x
        slot = self._slot ^ 1
        Fn, Gn = self._ends[slot]
        Fn[...] = F1
        Gn[...] = G1
        self._slot = slot
        w = self._w
        if dt_ns != self._w_dt:  # w₀ = −2/h, rewritten only when the step length changes
            w[0] = -2e9 / dt_ns
            self._w_dt = dt_ns
        self._wu[...] = u
        return w.dot(self._Z)

    def clear_latest(self) -> None:
        """Zero the kept end (``x``, ``F``, ``G``): the observer restarts that robot from its next sample."""
        self.x[...] = 0.0
        Fn, Gn = self._ends[self._slot]
        Fn[...] = 0.0
        Gn[...] = 0.0


def batch_interval(
    x0: FloatArray,
    x1: FloatArray,
    F0: FloatArray,
    F1: FloatArray,
    G0: FloatArray,
    G1: FloatArray,
    u: FloatArray,
    angle_indices: Sequence[int],
) -> tuple[FloatArray, FloatArray]:
    """``(Δx, F₀ + F₁ + (G₀ + G₁)·u)`` per environment of a batch, as fresh arrays.

    ``Δx = x₁ − x₀`` with the angle columns wrapped to ``[−π, π]``; drifts are
    ``(N, n)``, input matrices ``(N, n, m)``, ``u`` is ``(N, m)``.
    """
    drift = batch_drift(F0, F1, G0, G1, u)
    dx = x1 - x0
    for i in angle_indices:
        col = dx[:, i]
        col -= _TWO_PI * np.rint(col / _TWO_PI)
    return dx, drift


def batch_drift(F0: FloatArray, F1: FloatArray, G0: FloatArray, G1: FloatArray, u: FloatArray) -> FloatArray:
    """``F₀ + F₁ + (G₀ + G₁)·u`` per environment, for ``(N, n)`` drifts and ``(N, n, m)`` input matrices.

    Column by column (``m`` products with ``u[:, j]``): for small ``n, m`` this
    beats a batched ``matmul`` or ``einsum`` and needs less memory than ``u``
    tiled to ``(N, n·m)``.
    """
    G = G0 + G1
    Fs = F0 + F1
    for j in range(G.shape[2]):
        Fs += G[:, :, j] * u[:, j : j + 1]
    return Fs


def estimate_factory(cls: type[Any] = DisturbanceEstimate) -> Callable[[int, FloatArray, float | FloatArray], Any]:
    """A healthy-estimate constructor ``(t_ns, d_hat, bound)`` for the hot path.

    The frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``; writing the slots directly is measurably cheaper on
    the single-robot update (``resdob perf --suite estimation`` holds the figures). Used
    only while the class is exactly the one this was written against — slotted,
    these fields, ``fault``/``faulted`` defaulting to ``None``, no
    ``__post_init__`` — and the plain constructor otherwise, so a change in
    core can only make it slower, never wrong.
    """
    fields = dataclasses.fields(cls)
    names = tuple(f.name for f in fields)
    plain = cls  # positional (t_ns, d_hat, bound)
    if (
        names != ("t_ns", "d_hat", "bound", "fault", "faulted")
        or set(getattr(cls, "__slots__", ())) != set(names)
        or any(f.default is not None for f in fields[3:])
        or hasattr(cls, "__post_init__")
    ):
        return plain
    set_t, set_d, set_b, set_f, set_m = (cls.__dict__[k].__set__ for k in names)
    new = object.__new__

    def make(t: int, d_hat: FloatArray, bound: float | FloatArray) -> Any:
        est = new(cls)
        set_t(est, t)
        set_d(est, d_hat)
        set_b(est, bound)
        set_f(est, None)
        set_m(est, None)
        return est

    return make


new_estimate: Callable[[int, FloatArray, float | FloatArray], DisturbanceEstimate] = estimate_factory()
"""``DisturbanceEstimate(t_ns, d_hat, bound)`` for a healthy estimate (see :func:`estimate_factory`)."""
