"""High-fidelity plants: Pinocchio rigid-body dynamics of the model files + the force laws.

Each plant loads ``models/<robot>.urdf`` (planar base: prismatic x, prismatic
y, continuous yaw), evaluates its force law from :mod:`resdob.dynamics.forces`
on the body-frame velocity, maps the body wrench (plus wind, ``mass·a_W`` at
the centre of mass) to generalized forces, and gets accelerations from
Pinocchio's ``aba``. Integration is semi-implicit Euler, sub-stepped so no
step exceeds ``max_substep_s``; actuator states are integrated explicitly.

State reported in the nominal layout ``[x, y, theta, v_x, v_y, omega]`` (yaw
wrapped to (-π, π]); ``state_derivative`` returns the true ``ẋ`` in that
layout, including wind, which is what the lumped disturbance is built from.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pinocchio as pin

from resdob.core import FloatArray, InvalidInputError, as_state, option
from resdob.dynamics.disturbances import Wind
from resdob.dynamics.forces import (
    ARRAY_OPS,
    GRAVITY,
    CarParams,
    F110Params,
    PointParams,
    Wrench,
    car_wrench,
    f110_wrench,
    generalized_force,
    point_wrench,
)

ROBOTS = ("point", "car", "f110")
_MODELS_DIR = Path(__file__).resolve().parent / "models"


def model_path(robot: str) -> Path:
    """Path of the URDF model file of ``robot`` ("point", "car" or "f110").

    Raises:
        InvalidInputError: Unknown robot name.
    """
    if robot not in ROBOTS:
        raise InvalidInputError(f"model_path: unknown robot {robot!r}; known: {', '.join(ROBOTS)}")
    return _MODELS_DIR / f"{robot}.urdf"


@functools.cache
def pinocchio_model(robot: str) -> Any:
    """The Pinocchio model of ``robot`` (cached; build a ``Data`` per user)."""
    return pin.buildModelFromUrdf(str(model_path(robot)))


def _wrap(angle: float) -> float:
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def _check_positive_s(owner: str, value: float) -> None:
    if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise InvalidInputError(f"{owner}: max_substep_s must be finite and > 0, got {value!r}")


# ----------------------------------------------------------------- actuator initial states


def point_initial_actuator(p: PointParams, v_x: float, omega: float) -> tuple[float, ...]:
    """Lagged commands that hold ``(v_x, omega)`` in steady state (drive force = drag), clipped to [-1, 1]."""
    ratio = max(-0.999999, min(0.999999, p.drag * v_x / p.f_max))
    a_v = (v_x + p.f_max * math.atanh(ratio) / (p.mass * p.k_drive)) / p.v_max
    return (max(-1.0, min(1.0, a_v)), max(-1.0, min(1.0, omega / p.omega_max)))


def car_initial_actuator(p: CarParams, v_x: float, omega: float) -> tuple[float, ...]:
    """Wheel spin rates of rolling without slip at ``(v_x, omega)``."""
    half = 0.5 * p.track
    return ((v_x - omega * half) / p.wheel_radius, (v_x + omega * half) / p.wheel_radius)


def f110_initial_actuator(p: F110Params, v_x: float, omega: float) -> tuple[float, ...]:
    """Kinematic steering angle for ``(v_x, omega)`` and the motor force that balances rolling and air drag."""
    delta = math.atan(omega * p.wheelbase / v_x) if abs(v_x) > 0.1 else 0.0
    resist = p.rolling * p.mass * GRAVITY * math.tanh(v_x / 0.05) + p.drag * v_x * abs(v_x)
    return (max(-p.steer_max, min(p.steer_max, delta)), resist)


# ----------------------------------------------------------------- configs


@dataclass(frozen=True)
class PointPlantConfig:
    """Config of :class:`PointPlant`."""

    params: PointParams = option(factory=PointParams, help="Point robot physics.")
    max_substep_s: float = option(0.002, help="Longest integration sub-step (s).")

    def __post_init__(self) -> None:
        _check_positive_s("PointPlantConfig", self.max_substep_s)


@dataclass(frozen=True)
class CarPlantConfig:
    """Config of :class:`CarPlant`."""

    params: CarParams = option(factory=CarParams, help="Car robot physics.")
    max_substep_s: float = option(0.001, help="Longest integration sub-step (s).")

    def __post_init__(self) -> None:
        _check_positive_s("CarPlantConfig", self.max_substep_s)


@dataclass(frozen=True)
class F110PlantConfig:
    """Config of :class:`F110Plant`."""

    params: F110Params = option(factory=F110Params, help="F1/10 physics.")
    max_substep_s: float = option(0.0005, help="Longest integration sub-step (s).")

    def __post_init__(self) -> None:
        _check_positive_s("F110PlantConfig", self.max_substep_s)


# ----------------------------------------------------------------- plants


class _PinocchioPlant:
    """Shared stepping loop; subclasses bind the robot, its law and its params."""

    robot: ClassVar[str]
    actuator_names: ClassVar[tuple[str, ...]]
    control_dim: ClassVar[int] = 2

    def __init__(self, params: Any, max_substep_s: float, wind: Wind | None) -> None:
        self.params = params
        self.wind = wind if wind is not None else Wind.none()
        self.max_substep_ns = max(1, round(max_substep_s * 1e9))
        self._model = pinocchio_model(self.robot)
        self._data = self._model.createData()
        self.mass = float(sum(inertia.mass for inertia in self._model.inertias))
        if not math.isclose(self.mass, params.mass, rel_tol=1e-9):
            raise InvalidInputError(
                f"{self.name}: params.mass {params.mass} differs from the model file's {self.mass} kg"
            )
        self._law: Callable[..., Wrench] = self._bind_law()
        self._windy = self.wind.magnitude > 0.0
        self._qa, self._va, self._ta = np.zeros(4), np.zeros(3), np.zeros(3)
        self.reset(np.zeros(6))

    # -- subclass hooks
    def _bind_law(self) -> Callable[..., Wrench]:
        raise NotImplementedError

    def _initial_actuator(self, v_x: float, omega: float) -> tuple[float, ...]:
        raise NotImplementedError

    # -- Plant protocol
    @property
    def name(self) -> str:
        """Plant name, e.g. ``PointPlant``."""
        return type(self).__name__

    def reset(self, x0: FloatArray, t_ns: int = 0, actuator: tuple[float, ...] | None = None) -> None:
        """Place the robot at nominal-layout state ``x0`` at ``t_ns``.

        Args:
            x0: ``[x, y, theta, v_x, v_y, omega]``.
            t_ns: Start time (integer ns).
            actuator: Actuator state (see ``actuator_names``); default: the
                steady state that holds ``x0``'s speed and yaw rate.
        """
        x0 = as_state(x0, 6, owner=self.name, allow_batch=False)
        px, py, th, vx, vy, om = (float(v) for v in x0)
        c, s = math.cos(th), math.sin(th)
        self._q = [px, py, th]
        self._v = [c * vx - s * vy, s * vx + c * vy, om]
        if actuator is None:
            act = self._initial_actuator(vx, om)
        else:
            act = tuple(float(a) for a in actuator)
            if len(act) != len(self.actuator_names) or not all(math.isfinite(a) for a in act):
                raise InvalidInputError(f"{self.name}: actuator must be {len(self.actuator_names)} finite floats")
        self._act = list(act)
        self._t_ns = int(t_ns)

    @property
    def t_ns(self) -> int:
        """Plant time (integer ns)."""
        return self._t_ns

    @property
    def actuator_state(self) -> tuple[float, ...]:
        """Actuator state, named by ``actuator_names``."""
        return tuple(self._act)

    @property
    def state(self) -> FloatArray:
        """``[x, y, theta, v_x, v_y, omega]`` with yaw wrapped to (-π, π]."""
        px, py, th = self._q
        xd, yd, om = self._v
        c, s = math.cos(th), math.sin(th)
        return np.array([px, py, _wrap(th), c * xd + s * yd, -s * xd + c * yd, om])

    def _accel(self, u: tuple[float, ...], t_ns: int) -> tuple[float, float, float, tuple[float, ...], float, float]:
        """World accelerations ``(ẍ, ÿ, θ̈)``, actuator rates and ``(cos θ, sin θ)`` at the current state."""
        px, py, th = self._q
        xd, yd, om = self._v
        c, s = math.cos(th), math.sin(th)
        vx, vy = c * xd + s * yd, -s * xd + c * yd
        w = self._law(self.params, vx, vy, om, self._act, u)
        a_W = self.wind.acceleration_xy(t_ns) if self._windy else (0.0, 0.0)
        # Reused buffers: element writes are cheaper than building three arrays per call.
        qa, va, ta = self._qa, self._va, self._ta
        qa[0], qa[1], qa[2], qa[3] = px, py, c, s
        va[0], va[1], va[2] = xd, yd, om
        ta[0], ta[1], ta[2] = generalized_force(w, c, s, self.mass, a_W)
        ax, ay, aw = pin.aba(self._model, self._data, qa, va, ta).tolist()
        return ax, ay, aw, w.act_dot, c, s

    def _control(self, u: FloatArray) -> tuple[float, ...]:
        if type(u) is np.ndarray and u.shape == (2,) and u.dtype == np.float64:
            u0, u1 = float(u[0]), float(u[1])
            if math.isfinite(u0) and math.isfinite(u1):
                return (u0, u1)
        arr = as_state(u, self.control_dim, owner=self.name, what="control", allow_batch=False)
        return (float(arr[0]), float(arr[1]))

    def step(self, u: FloatArray, dt_ns: int) -> FloatArray:
        """Apply ``u`` (nominal control units) for ``dt_ns`` ns; return the new state.

        Raises:
            InvalidInputError: Wrongly shaped or non-finite ``u``, or ``dt_ns ≤ 0``.
        """
        uc = self._control(u)
        dt_ns = int(dt_ns)
        if dt_ns <= 0:
            raise InvalidInputError(f"{self.name}: dt_ns must be > 0, got {dt_ns}")
        n_sub = -(-dt_ns // self.max_substep_ns)
        t = self._t_ns
        q, v, act = self._q, self._v, self._act
        saved = (q[:], v[:], act[:])
        for k in range(n_sub):
            t_k = t + (dt_ns * k) // n_sub
            h = ((t + (dt_ns * (k + 1)) // n_sub) - t_k) * 1e-9
            ax, ay, aw, act_dot, _, _ = self._accel(uc, t_k)
            v[0] += h * ax
            v[1] += h * ay
            v[2] += h * aw
            q[0] += h * v[0]
            q[1] += h * v[1]
            q[2] += h * v[2]
            for i, rate in enumerate(act_dot):
                act[i] += h * rate
        if not math.isfinite(sum(v) + sum(act)):  # NaN/inf anywhere (or overflow: diverged all the same)
            self._q, self._v, self._act = saved  # leave the plant as it was before the failed step
            raise InvalidInputError(f"{self.name}: integration diverged (non-finite state); reduce max_substep_s")
        self._t_ns = t + dt_ns
        return self.state

    def state_derivative(self, u: FloatArray) -> FloatArray:
        """True ``ẋ`` in the nominal layout at the current state and time under command ``u``.

        Body-frame rows: ``v̇_x = a_Bx + ω·v_y`` and ``v̇_y = a_By − ω·v_x``, with
        ``a_B`` the base-origin acceleration expressed in the body frame.
        """
        uc = self._control(u)
        ax, ay, aw, _, c, s = self._accel(uc, self._t_ns)
        xd, yd, om = self._v
        vx, vy = c * xd + s * yd, -s * xd + c * yd
        abx, aby = c * ax + s * ay, -s * ax + c * ay
        return np.array([xd, yd, om, abx + om * vy, aby - om * vx, aw])


class PointPlant(_PinocchioPlant):
    """High-fidelity Point robot (thrust drive, yaw servo, lateral ground friction).

    Actuator state ``(a_v, a_omega)``: lagged commands. Controls ``[c_v, c_omega]``.
    """

    robot = "point"
    actuator_names = ("a_v", "a_omega")

    def __init__(self, config: PointPlantConfig | None = None, wind: Wind | None = None) -> None:
        self.config = config if config is not None else PointPlantConfig()
        super().__init__(self.config.params, self.config.max_substep_s, wind)

    def _bind_law(self) -> Callable[..., Wrench]:
        return point_wrench

    def _initial_actuator(self, v_x: float, omega: float) -> tuple[float, ...]:
        return point_initial_actuator(self.params, v_x, omega)


class CarPlant(_PinocchioPlant):
    """High-fidelity differential-drive Car (motor servos, slip-velocity tyres, caster drag).

    Actuator state ``(w_l, w_r)``: wheel spin rates (rad/s). Controls ``[c_l, c_r]``.
    """

    robot = "car"
    actuator_names = ("w_l", "w_r")

    def __init__(self, config: CarPlantConfig | None = None, wind: Wind | None = None) -> None:
        self.config = config if config is not None else CarPlantConfig()
        super().__init__(self.config.params, self.config.max_substep_s, wind)

    def _bind_law(self) -> Callable[..., Wrench]:
        return car_wrench

    def _initial_actuator(self, v_x: float, omega: float) -> tuple[float, ...]:
        return car_initial_actuator(self.params, v_x, omega)


class F110Plant(_PinocchioPlant):
    """High-fidelity F1/10 car: dynamic single-track, Pacejka tyres, servo rate limit, motor.

    Actuator state ``(delta, F_m)``: steering angle (rad), motor force (N).
    Controls ``[c_v, tan_delta]`` as :class:`~resdob.dynamics.F110Nominal`.
    """

    robot = "f110"
    actuator_names = ("delta", "F_m")

    def __init__(self, config: F110PlantConfig | None = None, wind: Wind | None = None) -> None:
        self.config = config if config is not None else F110PlantConfig()
        super().__init__(self.config.params, self.config.max_substep_s, wind)
        iz = float(self._inertia_z())
        if not math.isclose(iz, self.params.inertia_z, rel_tol=1e-6):
            raise InvalidInputError(f"F110Plant: params.inertia_z {self.params.inertia_z} != model file's {iz}")

    def _inertia_z(self) -> float:
        m = pin.crba(self._model, self._data, pin.neutral(self._model))
        return float(m[2, 2])

    def _bind_law(self) -> Callable[..., Wrench]:
        return f110_wrench

    def _initial_actuator(self, v_x: float, omega: float) -> tuple[float, ...]:
        return f110_initial_actuator(self.params, v_x, omega)


PLANTS: dict[str, Callable[..., _PinocchioPlant]] = {"point": PointPlant, "car": CarPlant, "f110": F110Plant}
"""Plant class per robot name."""

FORCE_LAWS: dict[str, Callable[..., Wrench]] = {"point": point_wrench, "car": car_wrench, "f110": f110_wrench}
"""Force law per robot name: ``law(params, v_x, v_y, omega, act, u) -> Wrench``."""

INITIAL_ACTUATOR: dict[str, Callable[..., tuple[float, ...]]] = {
    "point": point_initial_actuator,
    "car": car_initial_actuator,
    "f110": f110_initial_actuator,
}
"""Steady actuator state per robot: ``fn(params, v_x, omega) -> act``."""


_CONFIGS: dict[str, type] = {"point": PointPlantConfig, "car": CarPlantConfig, "f110": F110PlantConfig}


class BatchPlant:
    """``n`` robots of one kind stepped together: the same force law on arrays.

    The force law runs once per sub-step on ``(n,)`` arrays (``ARRAY_OPS``).
    The rigid-body step uses Pinocchio's mass matrix, computed once: for these
    model files (centre of mass on the yaw axis) ``M = diag(m, m, I_z)`` does
    not depend on ``q`` and the velocity-product terms vanish, which the
    constructor verifies with Pinocchio (``crba``, ``nonLinearEffects``) at
    random states — so ``a = M⁻¹·τ`` equals ``aba`` exactly. Semantics match
    the single plants: same sub-steps, same integrator, one shared clock. The
    wind is one :class:`Wind` for all, or a sequence of ``n`` (e.g. different
    phases per environment). :meth:`reset` with ``indices`` restarts some
    robots only (vectorised environments). Not a :class:`resdob.core.Plant`
    (states are ``(n, 6)``).
    """

    def __init__(
        self, robot: str, n: int, config: Any | None = None, wind: Wind | Sequence[Wind] | None = None
    ) -> None:
        if robot not in ROBOTS:
            raise InvalidInputError(f"BatchPlant: unknown robot {robot!r}; known: {', '.join(ROBOTS)}")
        if not isinstance(n, int) or n < 1:
            raise InvalidInputError(f"BatchPlant: n must be a positive int, got {n!r}")
        self.robot, self.n = robot, n
        self.config = config if config is not None else _CONFIGS[robot]()
        self.params = self.config.params
        winds = [Wind.none()] * n if wind is None else [wind] * n if isinstance(wind, Wind) else list(wind)
        if len(winds) != n or not all(isinstance(w, Wind) for w in winds):
            raise InvalidInputError(f"BatchPlant: wind must be a Wind or {n} Winds")
        self.winds = tuple(winds)
        self._wind_mag = np.array([w.magnitude for w in winds])
        self._wind_rate = np.array([w.rate_rad_s for w in winds])
        self._wind_phase = np.array([w.phase_rad for w in winds])
        self._windy = bool(np.any(self._wind_mag > 0.0))
        self._single = PLANTS[robot](self.config)  # validates params against the model file
        self.actuator_names = self._single.actuator_names
        self.mass = self._single.mass
        self.max_substep_ns = max(1, round(self.config.max_substep_s * 1e9))
        self._law = FORCE_LAWS[robot]
        self._m_inv = self._constant_mass_matrix_inverse()
        self.reset(np.zeros((n, 6)))

    @property
    def name(self) -> str:
        """E.g. ``BatchPlant[point×64]``."""
        return f"BatchPlant[{self.robot}×{self.n}]"

    def _constant_mass_matrix_inverse(self) -> FloatArray:
        model = pinocchio_model(self.robot)
        data = model.createData()
        rng = np.random.default_rng(0)
        m0 = np.array(pin.crba(model, data, pin.neutral(model)))
        for _ in range(5):
            th = rng.uniform(-np.pi, np.pi)
            q = np.array([rng.normal(), rng.normal(), math.cos(th), math.sin(th)])
            v = rng.normal(size=3)
            m = np.array(pin.crba(model, data, q))
            nle = np.array(pin.nonLinearEffects(model, data, q, v))
            if not (np.allclose(m, m0, atol=1e-12) and np.allclose(nle, 0.0, atol=1e-12)):
                raise InvalidInputError(
                    f"BatchPlant: {self.robot}'s mass matrix is not constant (CoM off the yaw axis); "
                    "step the single-robot plants instead"
                )
        return np.linalg.inv(m0)

    def _rows(self, x: Any, dim: int, what: str, rows: int) -> FloatArray:
        arr = as_state(x, dim, owner=self.name, what=what)
        if arr.ndim == 1:
            arr = np.broadcast_to(arr, (rows, dim))
        if arr.shape[0] != rows:
            raise InvalidInputError(f"{self.name}: {what} must have shape ({dim},) or ({rows}, {dim}), got {arr.shape}")
        return np.array(arr, dtype=np.float64)

    def _batch(self, x: Any, dim: int, what: str) -> FloatArray:
        return self._rows(x, dim, what, self.n)

    def wind_acceleration_W(self, t_ns: int) -> FloatArray:
        """Each robot's wind at ``t_ns``, shape ``(n, 2)`` (world frame, m/s²)."""
        angle = self._wind_phase + self._wind_rate * (int(t_ns) * 1e-9)
        return np.stack([self._wind_mag * np.cos(angle), self._wind_mag * np.sin(angle)], axis=1)

    def reset(
        self,
        x0: FloatArray,
        t_ns: int | None = 0,
        actuator: FloatArray | None = None,
        indices: Sequence[int] | FloatArray | None = None,
    ) -> None:
        """Place robots at ``x0`` and set the clock.

        Args:
            x0: ``(6,)`` for every robot reset, or one row per robot reset.
            t_ns: New shared time; ``None`` keeps the clock (pass ``None`` when
                restarting a few robots mid-run).
            actuator: Actuator states, ``(n_act,)`` or one row per robot reset;
                default the steady state holding each ``x0``.
            indices: Reset only these robots (others keep their state).
        """
        idx = np.arange(self.n) if indices is None else np.asarray(indices, dtype=np.int64).reshape(-1)
        if idx.size == 0 or np.any(idx < 0) or np.any(idx >= self.n):
            raise InvalidInputError(f"{self.name}: indices must be in [0, {self.n}), got {idx}")
        x0 = self._rows(x0, 6, "state", idx.size)
        th, vx, vy, om = x0[:, 2], x0[:, 3], x0[:, 4], x0[:, 5]
        c, s = np.cos(th), np.sin(th)
        if indices is None:
            self._q = np.zeros((3, self.n))
            self._v = np.zeros((3, self.n))
            self._act = [np.zeros(self.n) for _ in self.actuator_names]
        self._q[:, idx] = np.stack([x0[:, 0], x0[:, 1], th])
        self._v[:, idx] = np.stack([c * vx - s * vy, s * vx + c * vy, om])
        if actuator is None:
            init = INITIAL_ACTUATOR[self.robot]
            act = np.array([init(self.params, float(a), float(b)) for a, b in zip(vx, om)])
        else:
            act = self._rows(actuator, len(self.actuator_names), "actuator", idx.size)
        for i in range(act.shape[1]):
            self._act[i][idx] = act[:, i]
        if t_ns is not None:
            self._t_ns = int(t_ns)

    @property
    def t_ns(self) -> int:
        """Shared plant time (integer ns)."""
        return self._t_ns

    @property
    def actuator_state(self) -> FloatArray:
        """Actuator states, shape ``(n, n_act)``."""
        return np.stack(self._act, axis=1)

    @property
    def state(self) -> FloatArray:
        """States in the nominal layout, shape ``(n, 6)``, yaw wrapped to (-π, π]."""
        th = self._q[2]
        c, s = np.cos(th), np.sin(th)
        xd, yd, om = self._v
        wrapped = np.pi - np.mod(np.pi - th, 2.0 * np.pi)
        return np.stack([self._q[0], self._q[1], wrapped, c * xd + s * yd, -s * xd + c * yd, om], axis=1)

    def _accel(self, u: FloatArray, t_ns: int) -> tuple[FloatArray, tuple[FloatArray, ...], FloatArray, FloatArray]:
        th = self._q[2]
        c, s = np.cos(th), np.sin(th)
        xd, yd, om = self._v
        vx, vy = c * xd + s * yd, -s * xd + c * yd
        w = self._law(self.params, vx, vy, om, tuple(self._act), (u[:, 0], u[:, 1]), ARRAY_OPS)
        if self._windy:
            a = self.wind_acceleration_W(t_ns)
            a_W: tuple[Any, Any] = (a[:, 0], a[:, 1])
        else:
            a_W = (0.0, 0.0)
        fx, fy, tz = generalized_force(w, c, s, self.mass, a_W)
        tau = np.stack([fx + 0.0 * vx, fy + 0.0 * vx, tz + 0.0 * vx])
        return self._m_inv @ tau, w.act_dot, c, s

    def step(self, u: FloatArray, dt_ns: int) -> FloatArray:
        """Apply ``u`` (``(2,)`` for all, or ``(n, 2)``) for ``dt_ns``; return states ``(n, 6)``."""
        u = self._batch(u, 2, "control")
        dt_ns = int(dt_ns)
        if dt_ns <= 0:
            raise InvalidInputError(f"{self.name}: dt_ns must be > 0, got {dt_ns}")
        n_sub = -(-dt_ns // self.max_substep_ns)
        t = self._t_ns
        for k in range(n_sub):
            t_k = t + (dt_ns * k) // n_sub
            h = ((t + (dt_ns * (k + 1)) // n_sub) - t_k) * 1e-9
            a, act_dot, _, _ = self._accel(u, t_k)
            self._v += h * a
            self._q += h * self._v
            for i, rate in enumerate(act_dot):
                self._act[i] = self._act[i] + h * rate
        if not (np.all(np.isfinite(self._v)) and all(np.all(np.isfinite(a)) for a in self._act)):
            raise InvalidInputError(f"{self.name}: integration diverged (non-finite state); reduce max_substep_s")
        self._t_ns = t + dt_ns
        return self.state

    def state_derivative(self, u: FloatArray) -> FloatArray:
        """True ``ẋ`` of every robot, shape ``(n, 6)`` (see the single plants)."""
        u = self._batch(u, 2, "control")
        a, _, c, s = self._accel(u, self._t_ns)
        xd, yd, om = self._v
        vx, vy = c * xd + s * yd, -s * xd + c * yd
        abx, aby = c * a[0] + s * a[1], -s * a[0] + c * a[1]
        return np.stack([xd, yd, om, abx + om * vy, aby - om * vx, a[2]], axis=1)
