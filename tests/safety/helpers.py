"""Shared helpers for the safety tests: scenes, small models, residuals (imported as tests.safety.helpers)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from resdob.core import (
    AnyArray,
    Circle,
    ControlAffineModel,
    ControlBounds,
    FloatArray,
    HalfPlane,
    MovingCircle,
    SafetyContext,
    SafetySpec,
    TransitionBatch,
    as_state,
)
from resdob.dynamics import CarNominal, F110Nominal, PointNominal


def arena_walls(half: float) -> tuple[HalfPlane, ...]:
    """The four walls of a square arena ``[-half, half]²``."""
    return (
        HalfPlane((1.0, 0.0), -half),
        HalfPlane((-1.0, 0.0), -half),
        HalfPlane((0.0, 1.0), -half),
        HalfPlane((0.0, -1.0), -half),
    )


def random_scene(rng: np.random.Generator, n_moving: int = 8, half: float = 2.0) -> tuple[SafetySpec, ...]:
    """``n_moving`` moving circles and four walls (the perf scene)."""
    movers = tuple(
        MovingCircle(
            (float(rng.uniform(-half, half)), float(rng.uniform(-half, half))),
            (float(rng.normal(scale=0.2)), float(rng.normal(scale=0.2))),
            float(rng.uniform(0.1, 0.3)),
        )
        for _ in range(n_moving)
    )
    return movers + arena_walls(half)


def random_state(rng: np.random.Generator, half: float = 1.8) -> FloatArray:
    """A state inside the arena, moving at up to 1 m/s."""
    return np.array(
        [
            rng.uniform(-half, half),
            rng.uniform(-half, half),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(-0.3, 1.0),
            rng.normal(scale=0.05),
            rng.normal(scale=0.3),
        ]
    )


MODELS: dict[str, ControlAffineModel] = {
    "point": PointNominal(),
    "car": CarNominal(),
    "f110": F110Nominal(),
}


@dataclass(frozen=True)
class ModelDifference:
    """A "perfect" residual: ``Δf = f_true − f̂``, ``Δg = g_true − ĝ`` between two nominal models."""

    true_model: Any
    nominal: Any

    def delta_f(self, x: FloatArray) -> FloatArray:
        return np.asarray(self.true_model.f(x)) - np.asarray(self.nominal.f(x))

    def delta_g(self, x: FloatArray) -> FloatArray:
        return np.asarray(self.true_model.g(x)) - np.asarray(self.nominal.g(x))

    def jac_delta_f(self, x: FloatArray) -> FloatArray:
        return np.asarray(self.true_model.jac_f(x)) - np.asarray(self.nominal.jac_f(x))

    def update(self, batch: TransitionBatch) -> float:
        return 0.0


@dataclass(frozen=True)
class ConstantResidual:
    """``Δf = c``, ``Δg = D`` everywhere (no Jacobian: the filter freezes it)."""

    c: tuple[float, ...]
    d: tuple[tuple[float, ...], ...]

    def delta_f(self, x: FloatArray) -> FloatArray:
        return np.broadcast_to(np.asarray(self.c), np.shape(x)).copy()

    def delta_g(self, x: FloatArray) -> FloatArray:
        dm = np.asarray(self.d)
        return np.broadcast_to(dm, (*np.shape(x)[:-1], *dm.shape)).copy()

    def update(self, batch: TransitionBatch) -> float:
        return 0.0


@dataclass(frozen=True)
class TripleIntegrator:
    """``p⃛ = u`` in the plane: position barrier of relative degree 3 (the symbolic path).

    State ``[x, y, vx, vy, ax, ay]``, control ``[jx, jy]``.
    """

    name: ClassVar[str] = "TripleIntegrator"
    state_names: ClassVar[tuple[str, ...]] = ("x", "y", "vx", "vy", "ax", "ay")
    control_names: ClassVar[tuple[str, ...]] = ("jx", "jy")
    state_dim: ClassVar[int] = 6
    control_dim: ClassVar[int] = 2
    angle_indices: ClassVar[tuple[int, ...]] = ()

    @property
    def control_bounds(self) -> ControlBounds:
        return ControlBounds((-5.0, -5.0), (5.0, 5.0))

    def f(self, x: AnyArray) -> AnyArray:
        x = as_state(x, 6, owner=self.name)
        zero = x[..., 0] * 0.0
        return np.stack([x[..., 2], x[..., 3], x[..., 4], x[..., 5], zero, zero], axis=-1)

    def g(self, x: AnyArray) -> AnyArray:
        x = as_state(x, 6, owner=self.name)
        out = np.zeros((*x.shape[:-1], 6, 2))
        out[..., 4, 0] = 1.0
        out[..., 5, 1] = 1.0
        return out

    def jac_f(self, x: AnyArray) -> AnyArray:
        x = as_state(x, 6, owner=self.name)
        out = np.zeros((*x.shape[:-1], 6, 6))
        for i in range(4):
            out[..., i, i + 2] = 1.0
        return out

    def jac_g(self, x: AnyArray) -> AnyArray:
        x = as_state(x, 6, owner=self.name)
        return np.zeros((*x.shape[:-1], 6, 2, 6))


def perturbed(model: Any, factor: float) -> Any:
    """``model`` with every identified parameter scaled by ``factor``."""
    names = model.identified_params
    return dataclasses.replace(model, **{n: getattr(model, n) * factor for n in names})


def context_of(specs: tuple[SafetySpec, ...], **kw: Any) -> SafetyContext:
    """A context with these specs."""
    return SafetyContext(specs=specs, **kw)


__all__ = [
    "MODELS",
    "Circle",
    "ConstantResidual",
    "ModelDifference",
    "TripleIntegrator",
    "arena_walls",
    "context_of",
    "perturbed",
    "random_scene",
    "random_state",
]
