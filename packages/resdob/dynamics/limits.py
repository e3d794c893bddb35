"""The F1/10 car's actuator limits, defined once from the F1TENTH stack's figures.

The simulator's plant (:class:`~resdob.dynamics.F110Params`), the filter's
nominal model (:class:`~resdob.dynamics.F110Nominal`) and the car emulator all
read these, so a policy pre-trained in the simulator, the safety filter and the
emulated car agree on what the car can do. The CAN side
(:mod:`resdob.firmware_bridge.f1tenth`) re-exports the servo figures.

Steering: the F1TENTH VESC driver maps a steering angle δ to a servo position
``SERVO_GAIN·δ + SERVO_OFFSET`` and clamps it to ``[SERVO_MIN, SERVO_MAX]``,
which allows δ ∈ [STEER_MIN_RAD, STEER_MAX_RAD] ≈ [−0.263, +0.313] rad, not
symmetric about straight ahead. Everything that needs one bound uses the
symmetric ``STEER_LIMIT_RAD`` (≈ 0.263 rad), the largest angle the servo delivers
to both sides, so a turn the filter plans to one side is never clipped.

Speed: the speed command of the VESC's speed loop, in m/s of car speed.
"""

from __future__ import annotations

from typing import Final

SERVO_GAIN: Final = -1.2135
"""``steering_angle_to_servo_gain``: servo position per rad of steering."""

SERVO_OFFSET: Final = 0.5304
"""``steering_angle_to_servo_offset``: servo position for straight ahead."""

SERVO_MIN: Final = 0.15
"""Lowest servo position the driver sends (full left lock)."""

SERVO_MAX: Final = 0.85
"""Highest servo position the driver sends (full right lock)."""

STEER_MIN_RAD: Final = (SERVO_MAX - SERVO_OFFSET) / SERVO_GAIN
"""Most negative (right) steering angle the servo clamp allows, ≈ −0.263 rad."""

STEER_MAX_RAD: Final = (SERVO_MIN - SERVO_OFFSET) / SERVO_GAIN
"""Most positive (left) steering angle the servo clamp allows, ≈ +0.313 rad."""

STEER_LIMIT_RAD: Final = min(-STEER_MIN_RAD, STEER_MAX_RAD)
"""Largest steering angle the servo delivers to both sides, ≈ 0.263 rad: the plant's and the model's ±bound."""

V_CMD_MIN: Final = -1.0
"""Lowest speed command (m/s): the car reverses slowly."""

V_CMD_MAX: Final = 3.0
"""Highest speed command (m/s)."""
