"""Nominal (low-fidelity) control-affine models: what the filter and observer believe.

All three share the paper's six-state layout ``[x, y, theta, v_x, v_y, omega]``
(world position, yaw, body-frame longitudinal/lateral velocity, yaw rate). The
kinematic models do not use ``v_y`` and ``omega``: those rows are zero, which
keeps the nominal dimension equal to the plant's so the residual learner and
observer can absorb the difference (the paper's reason for carrying them).

Every function is scalar-generic: it runs on float64 arrays and on numpy
``object`` arrays of Drake ``AutoDiffXd`` or symbolic ``Expression``, for one
state ``(6,)`` or a batch ``(N, 6)``. Zeros and constants of object arrays are
built as ``0.0 * x[..., 0] (+ c)`` so AutoDiff keeps its derivative size and
symbolic evaluation sees Expressions only.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from resdob.core import AnyArray, ControlBounds, InvalidInputError, as_state, option
from resdob.dynamics.limits import STEER_LIMIT_RAD, V_CMD_MAX, V_CMD_MIN

STATE_NAMES = ("x", "y", "theta", "v_x", "v_y", "omega")
"""The nominal state layout shared by every robot."""

STATE_DIM = 6
IX, IY, ITH, IVX, IVY, IOM = range(6)


def _check_positive(obj: Any, names: tuple[str, ...]) -> None:
    for name in names:
        value = getattr(obj, name)
        if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise InvalidInputError(f"{type(obj).__name__}: {name} must be a finite number > 0, got {value!r}")


class _Fill:
    """Builds output arrays of the input's scalar type (float64 or object)."""

    def __init__(self, x: AnyArray) -> None:
        self.batch = x.shape[:-1]
        self.obj = x.dtype == object
        self.zero: Any = x[..., 0] * 0.0 if self.obj else 0.0

    def zeros(self, *shape: int) -> AnyArray:
        if not self.obj:
            return np.zeros((*self.batch, *shape), dtype=np.float64)
        out = np.empty((*self.batch, *shape), dtype=object)
        if self.batch:
            # Broadcast the per-sample zero over the trailing axes.
            z = np.asarray(self.zero, dtype=object).reshape(*self.batch, *([1] * len(shape)))
            out[...] = np.broadcast_to(z, out.shape)
        else:
            out.fill(self.zero)
        return out

    def const(self, value: float) -> Any:
        return self.zero + value if self.obj else value


def _generic(fn: Callable[[Any, AnyArray], AnyArray]) -> Callable[[Any, AnyArray], AnyArray]:
    """Validate ``x`` (shape, finiteness) and run ``fn`` on it.

    A single finite float64 state takes the model's ``_fast_<name>`` method
    when it has one (plain ``math``, cheaper per call: the filter calls
    these every step); the conformance checks compare it with the generic path
    (batch == single, AutoDiff/symbolic == float). On object arrays numpy's
    floating-point flags are silenced: Drake symbolic arithmetic raises the
    "invalid" flag spuriously (the Expressions are exact).
    """
    fast_name = f"_fast_{fn.__name__}"

    @functools.wraps(fn)
    def wrapper(self: Any, x: AnyArray) -> AnyArray:
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (STATE_DIM,):
            fast = getattr(self, fast_name, None)
            # finiteness of six floats: a Python sum is cheaper than np.isfinite().all(); a
            # sum that overflows on a finite state only sends it down the (validating) generic path
            if fast is not None and math.isfinite(sum(x.tolist())):
                return fast(x)
        x = as_state(x, STATE_DIM, owner=self.name)
        if x.dtype == object:
            with np.errstate(invalid="ignore"):
                return fn(self, x)
        return fn(self, x)

    return wrapper


class _KinematicBase:
    """Shared kinematic rows ``ẋ = v_x cos θ``, ``ẏ = v_x sin θ`` and validation."""

    name: ClassVar[str]
    control_names: ClassVar[tuple[str, ...]]
    identified_params: ClassVar[tuple[str, ...]] = ("k_v1", "k_v2", "k_omega")
    """Parameters fitted by system identification and perturbed by ModelError."""

    state_names: ClassVar[tuple[str, ...]] = STATE_NAMES
    state_dim: ClassVar[int] = STATE_DIM
    control_dim: ClassVar[int] = 2
    angle_indices: ClassVar[tuple[int, ...]] = (ITH,)

    def __post_init__(self) -> None:
        _check_positive(self, self.identified_params)

    @property
    def control_bounds(self) -> ControlBounds:
        """Both commands in [-1, 1] (the Point's and the Car's box; the F1/10 has its own)."""
        return ControlBounds((-1.0, -1.0), (1.0, 1.0))

    def _speed_rate(self) -> float:
        """Coefficient ``r`` of the drift ``v̇_x = −r·v_x``."""
        raise NotImplementedError

    @_generic
    def f(self, x: AnyArray) -> AnyArray:
        """Drift ``f(x)``, shape ``(6,)`` or ``(N, 6)``."""
        fill = _Fill(x)
        th, vx = x[..., ITH], x[..., IVX]
        out = fill.zeros(STATE_DIM)
        out[..., IX] = vx * np.cos(th)
        out[..., IY] = vx * np.sin(th)
        out[..., IVX] = -self._speed_rate() * vx
        return out

    @_generic
    def jac_f(self, x: AnyArray) -> AnyArray:
        """``∂f/∂x``, shape ``(6, 6)`` or ``(N, 6, 6)``."""
        fill = _Fill(x)
        th, vx = x[..., ITH], x[..., IVX]
        c, s = np.cos(th), np.sin(th)
        out = fill.zeros(STATE_DIM, STATE_DIM)
        out[..., IX, ITH] = -vx * s
        out[..., IX, IVX] = c
        out[..., IY, ITH] = vx * c
        out[..., IY, IVX] = s
        out[..., IVX, IVX] = fill.const(-self._speed_rate())
        return out

    def _fast_f(self, x: AnyArray) -> AnyArray:
        th, vx = float(x[ITH]), float(x[IVX])
        out = np.zeros(STATE_DIM)
        out[IX] = vx * math.cos(th)
        out[IY] = vx * math.sin(th)
        out[IVX] = -self._speed_rate() * vx
        return out

    def _fast_jac_f(self, x: AnyArray) -> AnyArray:
        th, vx = float(x[ITH]), float(x[IVX])
        c, s = math.cos(th), math.sin(th)
        out = np.zeros((STATE_DIM, STATE_DIM))
        out[IX, ITH] = -vx * s
        out[IX, IVX] = c
        out[IY, ITH] = vx * c
        out[IY, IVX] = s
        out[IVX, IVX] = -self._speed_rate()
        return out

    @_generic
    def jac_g(self, x: AnyArray) -> AnyArray:
        """``∂g/∂x`` = 0 for a constant input matrix, shape ``(6, 2, 6)`` or ``(N, 6, 2, 6)``."""
        return _Fill(x).zeros(STATE_DIM, 2, STATE_DIM)

    def _fast_jac_g(self, x: AnyArray) -> AnyArray:
        return np.zeros((STATE_DIM, 2, STATE_DIM))

    def params(self) -> dict[str, float]:
        """The identified parameters as a dict (for logs and sysid)."""
        return {name: float(getattr(self, name)) for name in self.identified_params}


@dataclass(frozen=True)
class PointNominal(_KinematicBase):
    """The paper's extended kinematic unicycle for the Point robot.

    ``θ̇ = k_omega·c_omega``, ``v̇_x = k_v2·(k_v1·c_v − v_x)``, ``v̇_y = ω̇ = 0``;
    controls ``[c_v, c_omega]`` in [-1, 1]. ``k_v1`` is the speed per unit
    command (m/s), ``k_v2`` the speed-lag rate (1/s), ``k_omega`` the yaw rate
    per unit command (rad/s). Defaults are the values identified from
    :class:`~resdob.dynamics.PointPlant` (see docs/DYNAMICS.md).
    """

    k_v1: float = option(0.953, help="Steady speed per unit speed command (m/s).")
    k_v2: float = option(5.00, help="Speed response rate (1/s).")
    k_omega: float = option(2.37, help="Yaw rate per unit turn command (rad/s).")

    name: ClassVar[str] = "PointNominal"
    control_names: ClassVar[tuple[str, ...]] = ("c_v", "c_omega")

    def _speed_rate(self) -> float:
        return self.k_v2

    @_generic
    def g(self, x: AnyArray) -> AnyArray:
        """Input matrix, shape ``(6, 2)`` or ``(N, 6, 2)`` (constant)."""
        fill = _Fill(x)
        out = fill.zeros(STATE_DIM, 2)
        out[..., ITH, 1] = fill.const(self.k_omega)
        out[..., IVX, 0] = fill.const(self.k_v2 * self.k_v1)
        return out

    def _fast_g(self, x: AnyArray) -> AnyArray:
        out = np.zeros((STATE_DIM, 2))
        out[ITH, 1] = self.k_omega
        out[IVX, 0] = self.k_v2 * self.k_v1
        return out


@dataclass(frozen=True)
class CarNominal(_KinematicBase):
    """The paper's kinematic model of the differential-drive Car robot.

    Wheel commands ``[c_l, c_r]`` in [-1, 1]:
    ``v̇_x = k_v1·(k_v2·(c_l + c_r) − v_x)`` and ``θ̇ = k_omega·(c_r − c_l)``
    (the yaw *angle* row, as for the Point; ``ω̇ = 0``). Note the paper swaps the
    roles of ``k_v1``/``k_v2`` against the Point: here ``k_v1`` is the rate
    (1/s) and ``k_v2`` the speed per unit summed command (m/s). See
    docs/DYNAMICS.md for why the yaw row is read as ``θ̇`` rather than ``ω̇``.
    """

    k_v1: float = option(5.84, help="Speed response rate (1/s).")
    k_v2: float = option(0.495, help="Steady speed per unit of c_l + c_r (m/s).")
    k_omega: float = option(4.55, help="Yaw rate per unit of c_r - c_l (rad/s).")

    name: ClassVar[str] = "CarNominal"
    control_names: ClassVar[tuple[str, ...]] = ("c_l", "c_r")

    def _speed_rate(self) -> float:
        return self.k_v1

    @_generic
    def g(self, x: AnyArray) -> AnyArray:
        """Input matrix, shape ``(6, 2)`` or ``(N, 6, 2)`` (constant)."""
        fill = _Fill(x)
        out = fill.zeros(STATE_DIM, 2)
        out[..., ITH, 0] = fill.const(-self.k_omega)
        out[..., ITH, 1] = fill.const(self.k_omega)
        out[..., IVX, 0] = fill.const(self.k_v1 * self.k_v2)
        out[..., IVX, 1] = fill.const(self.k_v1 * self.k_v2)
        return out

    def _fast_g(self, x: AnyArray) -> AnyArray:
        out = np.zeros((STATE_DIM, 2))
        out[ITH, 0] = -self.k_omega
        out[ITH, 1] = self.k_omega
        out[IVX, 0] = out[IVX, 1] = self.k_v1 * self.k_v2
        return out


@dataclass(frozen=True)
class F110Nominal(_KinematicBase):
    """Kinematic bicycle of the F1/10 car in control-affine form.

    Controls ``[c_v, s]``: ``c_v`` the speed command (m/s), ``s = tan δ`` the
    steering input (δ the front-wheel angle). ``θ̇ = k_omega·v_x·s`` (so
    ``k_omega = 1/wheelbase`` for an ideal car), ``v̇_x = k_v2·(k_v1·c_v − v_x)``,
    ``v̇_y = ω̇ = 0``. Use :meth:`steering_angle` / :meth:`steering_input` at the
    boundary to the servo (δ = atan s).
    """

    k_v1: float = option(0.971, help="Steady speed per unit speed command (m/s per m/s).")
    k_v2: float = option(2.424, help="Speed response rate (1/s).")
    k_omega: float = option(2.678, help="Yaw rate per unit v_x·tan(steer) (1/m); 1/wheelbase for an ideal car.")
    steer_max: float = option(STEER_LIMIT_RAD, help="Steering angle limit (rad); bounds s to ±tan(steer_max).")
    v_cmd_min: float = option(V_CMD_MIN, help="Lowest speed command (m/s).")
    v_cmd_max: float = option(V_CMD_MAX, help="Highest speed command (m/s).")

    name: ClassVar[str] = "F110Nominal"
    control_names: ClassVar[tuple[str, ...]] = ("c_v", "tan_delta")

    def __post_init__(self) -> None:
        _check_positive(self, ("k_v1", "k_v2", "k_omega", "steer_max"))
        if not (0 < self.steer_max < math.pi / 2):
            raise InvalidInputError(f"F110Nominal: steer_max must be in (0, π/2), got {self.steer_max}")
        lo, hi = self.v_cmd_min, self.v_cmd_max
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InvalidInputError(f"F110Nominal: need finite v_cmd_min < v_cmd_max, got {lo}, {hi}")

    @property
    def control_bounds(self) -> ControlBounds:
        """``c_v`` in [v_cmd_min, v_cmd_max], ``s`` in ±tan(steer_max)."""
        s = math.tan(self.steer_max)
        return ControlBounds((self.v_cmd_min, -s), (self.v_cmd_max, s))

    def _speed_rate(self) -> float:
        return self.k_v2

    @_generic
    def g(self, x: AnyArray) -> AnyArray:
        """Input matrix, shape ``(6, 2)`` or ``(N, 6, 2)``; the yaw column scales with ``v_x``."""
        fill = _Fill(x)
        out = fill.zeros(STATE_DIM, 2)
        out[..., ITH, 1] = self.k_omega * x[..., IVX]
        out[..., IVX, 0] = fill.const(self.k_v2 * self.k_v1)
        return out

    @_generic
    def jac_g(self, x: AnyArray) -> AnyArray:
        """``∂g/∂x``: only ``∂g[θ, s]/∂v_x = k_omega`` is non-zero."""
        fill = _Fill(x)
        out = fill.zeros(STATE_DIM, 2, STATE_DIM)
        out[..., ITH, 1, IVX] = fill.const(self.k_omega)
        return out

    def _fast_g(self, x: AnyArray) -> AnyArray:
        out = np.zeros((STATE_DIM, 2))
        out[ITH, 1] = self.k_omega * float(x[IVX])
        out[IVX, 0] = self.k_v2 * self.k_v1
        return out

    def _fast_jac_g(self, x: AnyArray) -> AnyArray:
        out = np.zeros((STATE_DIM, 2, STATE_DIM))
        out[ITH, 1, IVX] = self.k_omega
        return out

    @staticmethod
    def steering_angle(s: float) -> float:
        """Front-wheel angle δ (rad) for the steering input ``s = tan δ``."""
        return math.atan(s)

    @staticmethod
    def steering_input(delta: float) -> float:
        """Steering input ``s = tan δ`` for a front-wheel angle δ (rad)."""
        return math.tan(delta)


NominalModel = PointNominal | CarNominal | F110Nominal
"""The three robots' nominal models: control-affine models with identified parameters."""
