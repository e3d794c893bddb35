"""F1TENTH drive-command conversions (the stack's VESC driver constants).

A drive command is a speed ``v`` (m/s) and a steering angle ``δ`` (rad, positive
left). The F1TENTH VESC driver turns them into a motor ERPM and a servo
position; these functions are that mapping and its inverse. The servo figures
are defined once in :mod:`resdob.dynamics.limits` (the simulator and the
filter's model read the same ones) and re-exported here.
"""

from __future__ import annotations

import math
from typing import Final

from resdob.core import InvalidInputError
from resdob.dynamics.limits import (
    SERVO_GAIN,
    SERVO_MAX,
    SERVO_MIN,
    SERVO_OFFSET,
    STEER_LIMIT_RAD,
    STEER_MAX_RAD,
    STEER_MIN_RAD,
)

ERPM_PER_MPS: Final = 4614.0
"""``speed_to_erpm_gain``: motor electrical RPM per m/s of car speed."""

WHEELBASE_M: Final = 0.25
"""Wheelbase from the F1TENTH odometry config."""


def _finite(name: str, value: float) -> float:
    v = float(value)
    if not math.isfinite(v):
        raise InvalidInputError(f"f1tenth: {name} must be finite, got {value!r}")
    return v


def speed_to_erpm(speed_mps: float) -> int:
    """Motor ERPM for a car speed, rounded to the integer the VESC takes."""
    return round(ERPM_PER_MPS * _finite("speed", speed_mps))


def erpm_to_speed(erpm: float) -> float:
    """Car speed in m/s for a motor ERPM."""
    return _finite("erpm", erpm) / ERPM_PER_MPS


def steering_to_servo(steer_rad: float) -> float:
    """Servo position for a steering angle, clamped to [0.15, 0.85]."""
    pos = SERVO_GAIN * _finite("steering", steer_rad) + SERVO_OFFSET
    return min(SERVO_MAX, max(SERVO_MIN, pos))


def servo_to_steering(position: float) -> float:
    """Steering angle for a servo position (clamped to [0.15, 0.85] first)."""
    pos = min(SERVO_MAX, max(SERVO_MIN, _finite("servo position", position)))
    return (pos - SERVO_OFFSET) / SERVO_GAIN


__all__ = [
    "ERPM_PER_MPS",
    "SERVO_GAIN",
    "SERVO_MAX",
    "SERVO_MIN",
    "SERVO_OFFSET",
    "STEER_LIMIT_RAD",
    "STEER_MAX_RAD",
    "STEER_MIN_RAD",
    "WHEELBASE_M",
    "erpm_to_speed",
    "servo_to_steering",
    "speed_to_erpm",
    "steering_to_servo",
]
