"""Toy implementations of the core interfaces, to exercise the conformance checks."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from resdob.core import ControlBounds, FilterResult, SafetyContext, as_state


@dataclass(frozen=True)
class Unicycle:
    """ẋ = v cosθ, ẏ = v sinθ, θ̇ = k_w·c_w, v̇ = k_v·(c_v − v): state [x, y, θ, v]."""

    k_v: float = 2.0
    k_w: float = 1.5

    name = "Unicycle"
    state_names = ("x", "y", "theta", "v")
    control_names = ("c_v", "c_w")
    state_dim = 4
    control_dim = 2
    angle_indices = (2,)

    @property
    def control_bounds(self) -> ControlBounds:
        return ControlBounds((-1.0, -1.0), (1.0, 1.0))

    def f(self, x):
        x = as_state(x, 4, owner=self.name)
        th, v = x[..., 2], x[..., 3]
        return np.stack([v * np.cos(th), v * np.sin(th), 0 * v, -self.k_v * v], axis=-1)

    def g(self, x):
        x = as_state(x, 4, owner=self.name)
        z = 0 * x[..., 0]
        rows = [[z, z], [z, z], [z, z + self.k_w], [z + self.k_v, z]]
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    def jac_f(self, x):
        x = as_state(x, 4, owner=self.name)
        th, v = x[..., 2], x[..., 3]
        z = 0 * v
        rows = [
            [z, z, -v * np.sin(th), np.cos(th)],
            [z, z, v * np.cos(th), np.sin(th)],
            [z, z, z, z],
            [z, z, z, z - self.k_v],
        ]
        return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)

    def jac_g(self, x):
        x = as_state(x, 4, owner=self.name)
        return np.zeros((*x.shape[:-1], 4, 2, 4))


@dataclass(frozen=True)
class BrokenJacobian(Unicycle):
    """Same model with a wrong ∂f/∂x, which check_model must catch."""

    def jac_f(self, x):
        return 2.0 * super().jac_f(x)


class ClipFilter:
    """A filter that only clips into the bounds: the trivial conforming filter."""

    def __init__(self, model: Unicycle) -> None:
        self.bounds = model.control_bounds

    def filter(self, x, u_nominal, context: SafetyContext) -> FilterResult:
        t0 = time.perf_counter()
        u_nom = np.asarray(u_nominal, dtype=float)
        bad = not (np.all(np.isfinite(x)) and np.all(np.isfinite(u_nom)))
        u = np.zeros(2) if bad else self.bounds.clip(u_nom)
        return FilterResult(
            u=u,
            u_nominal=u_nom,
            feasible=True,
            slack=0.0,
            active=(),
            barriers=np.zeros(len(context.specs)),
            iterations=0,
            solve_time_s=time.perf_counter() - t0,
            solver="none",
            fallback="non-finite input" if bad else None,
        )


class OutOfBoundsFilter(ClipFilter):
    """Returns the unclipped action: check_safety_filter must reject it."""

    def filter(self, x, u_nominal, context):
        res = super().filter(x, u_nominal, context)
        return replace(res, u=np.asarray(u_nominal, dtype=float))
