"""Disturbances as first-class, seeded objects: wind, parameter error, and the lumped truth.

The paper's two disturbances (Sec. IV): a 50 % error in the nominal model's
parameters (internal), and wind (external): an acceleration of fixed magnitude
(0.25 m/s² Point, 2.5 m/s² Car) whose direction rotates at a constant angular
rate, "5 Hz" — read here as a frequency, i.e. ``2π·5 ≈ 31.4 rad/s``
(docs/DYNAMICS.md discusses the alternative reading, 5 rad/s).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Protocol, TypeVar

import numpy as np

from resdob.core import ControlAffineModel, FloatArray, InvalidInputError, as_state, option, xdot

PAPER_WIND_RATE_RAD_S = 2.0 * math.pi * 5.0
"""The paper's "5 Hz" direction rate, read as 5 revolutions per second."""

PAPER_WIND_MAGNITUDE = {"point": 0.25, "car": 2.5}
"""The paper's wind magnitudes (m/s², "equivalent acceleration generating force")."""


@dataclass(frozen=True)
class Wind:
    """A world-frame acceleration of fixed magnitude whose direction turns at a constant rate.

    ``a_W(t) = magnitude · [cos(phase + rate·t), sin(phase + rate·t)]``. Plants
    apply it as the force ``mass · a_W`` at the centre of mass, so it enters the
    body-frame velocity rows of ``ẋ`` as ``R_WBᵀ · a_W``.
    """

    magnitude: float = option(0.25, help="Acceleration magnitude (m/s²).")
    rate_rad_s: float = option(PAPER_WIND_RATE_RAD_S, help="Angular rate of the direction (rad/s).")
    phase_rad: float = option(0.0, help="Direction at t = 0 (rad, from the world x axis).")

    def __post_init__(self) -> None:
        for name in ("magnitude", "rate_rad_s", "phase_rad"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidInputError(f"Wind: {name} must be a finite number, got {value!r}")
        if self.magnitude < 0:
            raise InvalidInputError(f"Wind: magnitude must be ≥ 0, got {self.magnitude}")

    @classmethod
    def paper(cls, robot: str, phase_rad: float = 0.0) -> Wind:
        """The paper's wind for ``"point"`` or ``"car"`` (2π·5 rad/s)."""
        if robot not in PAPER_WIND_MAGNITUDE:
            raise InvalidInputError(f"Wind.paper: no paper value for {robot!r}; known: {sorted(PAPER_WIND_MAGNITUDE)}")
        return cls(PAPER_WIND_MAGNITUDE[robot], PAPER_WIND_RATE_RAD_S, phase_rad)

    @classmethod
    def seeded(cls, magnitude: float, rate_rad_s: float, seed: int) -> Wind:
        """A wind whose initial direction is drawn uniformly in [0, 2π) from ``seed`` (per-episode variety)."""
        phase = float(np.random.default_rng(seed).uniform(0.0, 2.0 * math.pi))
        return cls(magnitude, rate_rad_s, phase)

    @classmethod
    def none(cls) -> Wind:
        """No wind."""
        return cls(0.0, 0.0, 0.0)

    def acceleration_xy(self, t_ns: int) -> tuple[float, float]:
        """``a_W`` at ``t_ns`` as two floats (the plants' fast path)."""
        angle = self.phase_rad + self.rate_rad_s * (t_ns * 1e-9)
        return self.magnitude * math.cos(angle), self.magnitude * math.sin(angle)

    def acceleration_W(self, t_ns: int) -> FloatArray:
        """``a_W`` at integer-ns time ``t_ns``, shape ``(2,)``, world frame, m/s²."""
        return np.array(self.acceleration_xy(int(t_ns)), dtype=np.float64)

    @property
    def jerk_bound(self) -> float:
        """``‖ȧ_W‖ = magnitude·|rate|`` (m/s³): the wind's Lipschitz constant in time, for DOB bounds."""
        return self.magnitude * abs(self.rate_rad_s)


class IdentifiedModel(Protocol):
    """A model whose parameters were identified: :class:`ModelError` perturbs exactly these."""

    identified_params: ClassVar[tuple[str, ...]]


M = TypeVar("M", bound=IdentifiedModel)


@dataclass(frozen=True)
class ModelError:
    """Multiplicative error on a nominal model's identified parameters.

    Each parameter ``p`` in ``nominal.identified_params`` becomes
    ``p·(1 + fraction·s)``; with ``uniform=False`` (the paper's "50 % model
    error") ``s`` is a seeded random sign, so every parameter is off by exactly
    ``fraction``; with ``uniform=True`` ``s`` is seeded uniform in [-1, 1].
    """

    fraction: float = option(0.5, help="Relative parameter error (0.5 = 50 %), in [0, 1).")
    seed: int = option(0, help="Seed of the signs / magnitudes.")
    uniform: bool = option(False, help="Draw the error uniformly in ±fraction instead of exactly ±fraction.")

    def __post_init__(self) -> None:
        if not isinstance(self.fraction, (int, float)) or not (0.0 <= self.fraction < 1.0):
            raise InvalidInputError(f"ModelError: fraction must be in [0, 1), got {self.fraction!r}")
        if not isinstance(self.seed, int):
            raise InvalidInputError(f"ModelError: seed must be an int, got {self.seed!r}")

    def factors(self, names: tuple[str, ...]) -> dict[str, float]:
        """The multiplicative factor applied to each parameter name, in order."""
        rng = np.random.default_rng(self.seed)
        if self.uniform:
            s = rng.uniform(-1.0, 1.0, size=len(names))
        else:
            s = rng.choice([-1.0, 1.0], size=len(names))
        return {name: 1.0 + self.fraction * float(si) for name, si in zip(names, s)}

    def apply(self, nominal: M) -> M:
        """A copy of ``nominal`` with its identified parameters perturbed."""
        try:
            names = nominal.identified_params
        except AttributeError:  # untyped callers: the same clear error as an empty list
            names = ()
        if not names or not dataclasses.is_dataclass(nominal):
            raise InvalidInputError(f"ModelError: {nominal!r} has no identified_params to perturb")
        changes = {n: getattr(nominal, n) * k for n, k in self.factors(tuple(names)).items()}
        return dataclasses.replace(nominal, **changes)


class _TruthPlant(Protocol):
    @property
    def state(self) -> FloatArray: ...

    def state_derivative(self, u: FloatArray) -> FloatArray: ...


def lumped_disturbance(nominal: ControlAffineModel, plant: _TruthPlant, u: FloatArray) -> FloatArray:
    """``d = ẋ_true − (f̂(x) + ĝ(x)·u)`` at the plant's current state, shape ``(n,)``.

    Also for a :class:`~resdob.dynamics.BatchPlant`: then ``(N, n)``, with ``u``
    of shape ``(m,)`` (shared) or ``(N, m)``.

    ``u`` is the command in nominal units, as given to ``plant.step``; the
    plant's own clipping and actuator lag are part of ``d``.
    """
    u = as_state(u, nominal.control_dim, owner=nominal.name, what="control")
    x = plant.state
    if np.ndim(x) == 2 and np.ndim(u) == 1:
        u = np.broadcast_to(u, (x.shape[0], u.shape[0]))
    return np.asarray(plant.state_derivative(u), dtype=np.float64) - np.asarray(xdot(nominal, x, u), dtype=np.float64)
