"""Actuator, tyre and ground force laws: the one physics definition of every robot.

Each robot's model file (``models/<robot>.urdf``) holds only its rigid bodies;
everything that makes the robot move — motors and their lag, servo limits,
tyre/ground friction, drag — is a *pure* function here:

    law(params, v_x, v_y, omega, act, u) -> Wrench(F_x, F_y, tau_z, act_dot)

given the body-frame planar velocity of the base frame ``B`` (``v_x``, ``v_y``
in m/s along B's x/y axes, ``omega`` the yaw rate in rad/s), the actuator state
``act`` (a tuple, see each law) and the command ``u`` (the nominal model's
control units). It returns the wrench on the base body, expressed in ``B`` and
taken about ``B``'s origin (which is the robot's centre of mass in every model
file), and the time derivative of the actuator state. The Pinocchio plants in
:mod:`resdob.dynamics.plants` and the sim's Drake world both apply exactly
these functions. Wind and other external accelerations are not part of a law;
they act as ``mass · a_W`` at the centre of mass.

The laws use plain ``math`` on Python floats by default (one call is a few
microseconds, which keeps a plant step fast); with ``xp=ARRAY_OPS`` the same
code runs on numpy arrays, one element per robot, for batched plants.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import numpy as np

from resdob.core import InvalidInputError, option
from resdob.dynamics.limits import STEER_LIMIT_RAD

GRAVITY = 9.81
"""m/s², for normal loads (the planar world has no vertical dynamics)."""


class Wrench(NamedTuple):
    """Body-frame planar wrench about ``B``'s origin and the actuator-state rate.

    Floats for one robot; arrays of shape ``(N,)`` when a law runs on a batch.
    """

    F_x: Any
    F_y: Any
    tau_z: Any
    act_dot: tuple[Any, ...]


def _positive(obj: object, *skip: str) -> None:
    for fld in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, fld.name)
        if fld.name in skip or not isinstance(value, (int, float)):
            continue
        if not math.isfinite(value) or value <= 0:
            raise InvalidInputError(f"{type(obj).__name__}: {fld.name} must be finite and > 0, got {value!r}")


class Ops(NamedTuple):
    """The elementary functions a force law uses: ``math`` on floats, numpy on arrays.

    Passing :data:`ARRAY_OPS` evaluates a law on whole batches (one element per
    robot) with the same code as the scalar plant, so there is one physics
    definition whether one robot or thousands are stepped.
    """

    tanh: Callable[[Any], Any]
    atan: Callable[[Any], Any]
    atan2: Callable[[Any, Any], Any]
    sqrt: Callable[[Any], Any]
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    abs: Callable[[Any], Any]
    minimum: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]


SCALAR_OPS = Ops(math.tanh, math.atan, math.atan2, math.sqrt, math.cos, math.sin, abs, min, max)
"""Ops on Python floats (fast path of the single-robot plants)."""

ARRAY_OPS = Ops(np.tanh, np.arctan, np.arctan2, np.sqrt, np.cos, np.sin, np.abs, np.minimum, np.maximum)
"""Ops on numpy arrays (batched plants)."""


def clip_to_circle(f_x: Any, f_y: Any, limit: Any, xp: Ops = SCALAR_OPS) -> tuple[Any, Any]:
    """Scale ``(f_x, f_y)`` down to magnitude ``limit`` when it is larger (no change inside)."""
    mag = xp.sqrt(f_x * f_x + f_y * f_y)
    scale = xp.minimum(1.0, limit / xp.maximum(mag, 1e-300))
    return f_x * scale, f_y * scale


def _clip(x: Any, lo: Any, hi: Any, xp: Ops = SCALAR_OPS) -> Any:
    return xp.minimum(xp.maximum(x, lo), hi)


def _soft_sat(x: Any, limit: float, xp: Ops = SCALAR_OPS) -> Any:
    """Smooth saturation ``limit·tanh(x/limit)``: slope 1 at 0, never beyond ``limit``."""
    return limit * xp.tanh(x / limit)


def friction_circle(f_x: Any, f_y: Any, limit: float) -> tuple[Any, Any]:
    """Scale a raw tyre/ground force into the friction circle ``|F| ≤ limit``.

    Smooth (a p-norm blend, p = 4): forces well inside pass unchanged, large
    ones approach ``limit`` in their own direction, so a skid keeps its heading.
    Works on floats and arrays alike.
    """
    r2 = (f_x * f_x + f_y * f_y) / (limit * limit)
    scale = (1.0 + r2 * r2) ** -0.25
    return f_x * scale, f_y * scale


def generalized_force(
    w: Wrench, cos_theta: Any, sin_theta: Any, mass: float = 0.0, a_W: tuple[Any, Any] = (0.0, 0.0)
) -> tuple[Any, Any, Any]:
    """Generalized force on the planar base joints ``(x, y, yaw)`` for body wrench ``w``.

    Rotates ``(F_x, F_y)`` from B to the world and adds the external
    acceleration ``a_W`` (wind) as ``mass·a_W`` at the centre of mass, which
    every model file puts on the yaw axis (so it adds no torque). This is what
    both engines apply: Pinocchio's ``aba`` here, Drake's applied-generalized-
    force input port in the sim.
    """
    return (
        cos_theta * w.F_x - sin_theta * w.F_y + mass * a_W[0],
        sin_theta * w.F_x + cos_theta * w.F_y + mass * a_W[1],
        w.tau_z,
    )


# --------------------------------------------------------------------------- Point


@dataclass(frozen=True)
class PointParams:
    """Physics of the Point robot: a thrust-driven puck with a yaw-rate servo.

    Actuator state ``act = (a_v, a_omega)``: the two commands after the drive
    electronics' first-order lag ``tau_act``.
    """

    mass: float = option(1.0, help="Total mass (kg); must equal the model file's.")
    v_max: float = option(1.0, help="Speed the drive servo targets at c_v = 1 (m/s).")
    k_drive: float = option(8.0, help="Drive speed-servo gain (1/s): force = mass·k_drive·(v_target − v_x).")
    f_max: float = option(6.0, help="Drive force limit (N).")
    omega_max: float = option(2.5, help="Yaw rate the turn servo targets at c_omega = 1 (rad/s).")
    k_yaw: float = option(15.0, help="Yaw servo gain (1/s): torque = inertia·k_yaw·(omega_target − omega).")
    yaw_inertia: float = option(0.005, help="Yaw inertia the servo gain is scaled by (kg·m²).")
    tau_max: float = option(0.15, help="Yaw torque limit (N·m).")
    tau_act: float = option(0.03, help="Actuator command lag time constant (s).")
    drag: float = option(0.5, help="Viscous ground drag on both axes (N·s/m).")
    c_lateral: float = option(50.0, help="Lateral ground stiffness (N per m/s of side slip).")
    mu: float = option(0.8, help="Ground friction coefficient (lateral force ≤ mu·mass·g).")

    def __post_init__(self) -> None:
        _positive(self)


def point_wrench(
    p: PointParams, v_x: Any, v_y: Any, omega: Any, act: tuple[Any, ...], u: tuple[Any, ...], xp: Ops = SCALAR_OPS
) -> Wrench:
    """Point robot force law; ``u = (c_v, c_omega)`` clipped to [-1, 1]."""
    a_v, a_w = act[0], act[1]
    c_v = _clip(u[0], -1.0, 1.0, xp)
    c_w = _clip(u[1], -1.0, 1.0, xp)
    f_drive = _soft_sat(p.mass * p.k_drive * (p.v_max * a_v - v_x), p.f_max, xp)
    tau = _soft_sat(p.yaw_inertia * p.k_yaw * (p.omega_max * a_w - omega), p.tau_max, xp)
    _, f_lat = friction_circle(0.0 * v_y, -p.c_lateral * v_y, p.mu * p.mass * GRAVITY)
    return Wrench(
        f_drive - p.drag * v_x,
        f_lat - p.drag * v_y,
        tau,
        ((c_v - a_v) / p.tau_act, (c_w - a_w) / p.tau_act),
    )


# --------------------------------------------------------------------------- Car


@dataclass(frozen=True)
class CarParams:
    """Physics of the differential-drive Car: two driven wheels on the axle
    through ``B`` (at ``y = ±track/2``) and a passive rear caster.

    Actuator state ``act = (w_l, w_r)``: wheel spin rates (rad/s). Each wheel's
    motor is a torque-limited speed servo; the tyre force follows the slip
    velocity ``r·w − v_contact`` and saturates in the friction circle, so the
    wheels spin up and the car skids when the motors ask for more than
    ``mu·N``. The caster is a viscous drag at ``x = caster_x``, which resists
    yaw and so costs the car some yaw rate in turns.
    """

    mass: float = option(1.25, help="Total mass (kg); must equal the model file's.")
    wheel_radius: float = option(0.05, help="Wheel radius (m).")
    track: float = option(0.2, help="Distance between the wheels (m).")
    wheel_inertia: float = option(5e-4, help="Spin inertia of wheel + rotor, reflected to the wheel (kg·m²).")
    w_max: float = option(20.0, help="Wheel speed the servo targets at a command of 1 (rad/s).")
    k_motor: float = option(0.05, help="Motor speed-servo gain (N·m per rad/s).")
    torque_max: float = option(0.2, help="Motor torque limit (N·m).")
    c_long: float = option(30.0, help="Longitudinal tyre stiffness (N per m/s of slip).")
    c_lat: float = option(20.0, help="Lateral tyre stiffness (N per m/s of side slip).")
    mu: float = option(0.5, help="Tyre friction coefficient.")
    caster_x: float = option(-0.1, help="Caster position along B's x axis (m, negative: behind).")
    caster_drag: float = option(0.3, help="Viscous drag at the caster (N·s/m).")

    def __post_init__(self) -> None:
        _positive(self, "caster_x")
        if not math.isfinite(self.caster_x):
            raise InvalidInputError("CarParams: caster_x must be finite")


def car_wrench(
    p: CarParams, v_x: Any, v_y: Any, omega: Any, act: tuple[Any, ...], u: tuple[Any, ...], xp: Ops = SCALAR_OPS
) -> Wrench:
    """Car force law; ``u = (c_l, c_r)`` clipped to [-1, 1]."""
    half = 0.5 * p.track
    r = p.wheel_radius
    limit = 0.5 * p.mu * p.mass * GRAVITY  # static load shared by the two wheels (CoM on the axle)
    f_x: Any = 0.0
    f_y: Any = 0.0
    tau: Any = 0.0
    rates = []
    for w, c, y in ((act[0], u[0], half), (act[1], u[1], -half)):
        v_cx = v_x - omega * y  # contact-point velocity: v + ω × p, p = (0, y)
        fx, fy = friction_circle(p.c_long * (r * w - v_cx), -p.c_lat * v_y, limit)
        torque = _soft_sat(p.k_motor * (p.w_max * _clip(c, -1.0, 1.0, xp) - w), p.torque_max, xp)
        rates.append((torque - r * fx) / p.wheel_inertia)
        f_x += fx
        f_y += fy
        tau -= y * fx
    # Caster drag at (caster_x, 0): velocity (v_x, v_y + ω·caster_x).
    cx = -p.caster_drag * v_x
    cy = -p.caster_drag * (v_y + omega * p.caster_x)
    return Wrench(f_x + cx, f_y + cy, tau + p.caster_x * cy, (rates[0], rates[1]))


# --------------------------------------------------------------------------- F1/10


@dataclass(frozen=True)
class F110Params:
    """Physics of the F1/10 car: a dynamic single-track (bicycle) model.

    Base values from the F1TENTH gym simulator (mass, l_f, l_r, I_z, μ, C_Sf,
    C_Sr, steering limits). Tyres: Pacejka-style lateral force
    ``F_y = μ·F_z·sin(C·atan(B·α − E·(B·α − atan(B·α))))`` with ``B = C_S/C`` so
    the cornering stiffness at small slip equals the F1TENTH linear model's
    ``μ·F_z·C_S``. The slip angle is taken in each wheel's frame against a
    regularised speed ``sqrt(v_long² + v_eps²)``, which keeps it finite at
    standstill and in reverse. Axle loads include the quasi-static
    longitudinal load transfer ``h_cg·F_m/L`` of the motor force (as the
    F1TENTH single-track model does with its acceleration input).

    Actuator state ``act = (delta, F_m)``: front-wheel steering angle (rad)
    and rear-axle motor force (N). Servo: P-loop with gain ``k_servo`` and rate
    limit ``steer_rate_max``. Motor (VESC speed mode): force command
    ``mass·k_speed·(v_cmd − v_x)`` limited to the torque–speed line
    ``f_max·(1 − v_x/v_no_load)`` (and ``−f_brake``), reached through the
    first-order current lag ``tau_motor``; the rear tyre then bounds the sum of
    drive and side force by its friction circle ``μ·F_zr``.
    """

    mass: float = option(3.74, help="Total mass (kg); must equal the model file's.")
    l_f: float = option(0.15875, help="CoM to front axle (m).")
    l_r: float = option(0.17145, help="CoM to rear axle (m).")
    inertia_z: float = option(0.04712, help="Yaw inertia about the CoM (kg·m²); must equal the model file's.")
    mu: float = option(1.0489, help="Tyre friction coefficient.")
    c_sf: float = option(4.718, help="Front cornering stiffness per unit normal load and μ (1/rad).")
    c_sr: float = option(5.4562, help="Rear cornering stiffness per unit normal load and μ (1/rad).")
    pacejka_c: float = option(1.6, help="Pacejka shape factor C.")
    pacejka_e: float = option(-0.5, help="Pacejka curvature factor E.")
    h_cg: float = option(0.074, help="Centre-of-mass height for longitudinal load transfer (m), F1TENTH's value.")
    v_eps: float = option(0.2, help="Slip-angle speed regularisation (m/s).")
    steer_max: float = option(STEER_LIMIT_RAD, help="Steering angle limit (rad), the servo's (resdob.dynamics.limits).")
    steer_rate_max: float = option(3.2, help="Steering rate limit (rad/s).")
    k_servo: float = option(20.0, help="Servo position-loop gain (1/s).")
    k_speed: float = option(3.0, help="VESC speed-loop gain (1/s): force = mass·k_speed·(v_cmd − v_x).")
    f_max: float = option(35.6, help="Stall drive force (N), mass·9.51 m/s² as F1TENTH's a_max.")
    f_brake: float = option(35.6, help="Braking force limit (N).")
    v_no_load: float = option(20.0, help="No-load speed of the torque-speed line (m/s).")
    tau_motor: float = option(0.02, help="Motor current-loop lag (s).")
    rolling: float = option(0.01, help="Rolling-resistance coefficient (force = rolling·mass·g).")
    drag: float = option(0.1, help="Aerodynamic drag coefficient (N per (m/s)²).")

    def __post_init__(self) -> None:
        _positive(self, "pacejka_e")
        if not math.isfinite(self.pacejka_e):
            raise InvalidInputError("F110Params: pacejka_e must be finite")

    @property
    def wheelbase(self) -> float:
        """``l_f + l_r`` (m)."""
        return self.l_f + self.l_r

    def axle_loads(self, f_drive: Any, xp: Ops = SCALAR_OPS) -> tuple[Any, Any]:
        """Front and rear axle loads (N) under drive force ``f_drive`` (load moves rearwards)."""
        shift = self.h_cg * f_drive / self.wheelbase
        return xp.maximum(self.load_front - shift, 0.0), xp.maximum(self.load_rear + shift, 0.0)

    @property
    def load_front(self) -> float:
        """Static front axle load (N)."""
        return self.mass * GRAVITY * self.l_r / self.wheelbase

    @property
    def load_rear(self) -> float:
        """Static rear axle load (N)."""
        return self.mass * GRAVITY * self.l_f / self.wheelbase


def pacejka_lateral(alpha: Any, load: float, mu: float, c_s: float, c: float, e: float, xp: Ops = SCALAR_OPS) -> Any:
    """Pacejka-style lateral tyre force (N) for slip angle ``alpha`` (rad)."""
    b = c_s / c
    ba = b * alpha
    return mu * load * xp.sin(c * xp.atan(ba - e * (ba - xp.atan(ba))))


def f110_wrench(
    p: F110Params, v_x: Any, v_y: Any, omega: Any, act: tuple[Any, ...], u: tuple[Any, ...], xp: Ops = SCALAR_OPS
) -> Wrench:
    """F1/10 force law; ``u = (c_v, s)`` with ``s = tan(δ_cmd)``."""
    delta, f_m = act[0], act[1]
    # Servo: command clipped to the steering range, P-loop, rate limit.
    delta_cmd = _clip(xp.atan(u[1]), -p.steer_max, p.steer_max, xp)
    delta_dot = _clip(p.k_servo * (delta_cmd - delta), -p.steer_rate_max, p.steer_rate_max, xp)
    # Motor: speed loop → force command on the torque-speed line → current lag.
    f_avail = xp.maximum(p.f_max * (1.0 - v_x / p.v_no_load), 0.0)
    f_cmd = _clip(p.mass * p.k_speed * (u[0] - v_x), -p.f_brake, f_avail, xp)
    f_m_dot = (f_cmd - f_m) / p.tau_motor
    eps2 = p.v_eps * p.v_eps
    load_f, load_r = p.axle_loads(f_m, xp)
    # Front tyre, in the steered wheel frame.
    cd, sd = xp.cos(delta), xp.sin(delta)
    vyf = v_y + p.l_f * omega
    v_long = cd * v_x + sd * vyf
    v_lat = -sd * v_x + cd * vyf
    alpha_f = -xp.atan2(v_lat, xp.sqrt(v_long * v_long + eps2))
    fyf = pacejka_lateral(alpha_f, load_f, p.mu, p.c_sf, p.pacejka_c, p.pacejka_e, xp)
    # Rear tyre: drive force and side force share the friction circle.
    vyr = v_y - p.l_r * omega
    alpha_r = -xp.atan2(vyr, xp.sqrt(v_x * v_x + eps2))
    fyr = pacejka_lateral(alpha_r, load_r, p.mu, p.c_sr, p.pacejka_c, p.pacejka_e, xp)
    fxr, fyr = clip_to_circle(f_m, fyr, p.mu * load_r, xp)
    resist = p.rolling * p.mass * GRAVITY * xp.tanh(v_x / 0.05) + p.drag * v_x * xp.abs(v_x)
    return Wrench(
        fxr - sd * fyf - resist,
        cd * fyf + fyr,
        p.l_f * cd * fyf - p.l_r * fyr,
        (delta_dot, f_m_dot),
    )
