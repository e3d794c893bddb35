"""Typed helpers over :class:`~resdob.firmware_bridge.codec.Codec`: drive commands and telemetry.

These name the protocol's intent (``drive``, ``brake``, ``estop``) so that
neither the harness nor the emulator ever spells a signal name or a scaling.
"""

from __future__ import annotations

from dataclasses import dataclass

from resdob.core import InvalidInputError, TimeNs
from resdob.firmware_bridge.codec import CAR_MODES, ESTOP_REASONS, ESTOP_SOURCES, HOST_MODES, CanFrame, Codec
from resdob.firmware_bridge.f1tenth import (
    SERVO_MAX,
    SERVO_MIN,
    erpm_to_speed,
    servo_to_steering,
    speed_to_erpm,
    steering_to_servo,
)


@dataclass(frozen=True)
class DriveCommand:
    """What the host asks of the car in one control period.

    Attributes:
        speed_mps: Target speed (m/s), sent as SET_RPM.
        steer_rad: Steering angle (rad, positive left), sent as SERVO_CMD.
        brake_current_a: When > 0, SET_CURRENT_BRAKE is sent instead of SET_RPM.
    """

    speed_mps: float
    steer_rad: float
    brake_current_a: float = 0.0


def encode_drive(codec: Codec, cmd: DriveCommand, counter: int, t_ns: TimeNs) -> list[CanFrame]:
    """Frames for one drive command: motor (RPM or brake) then servo."""
    if cmd.brake_current_a > 0.0:
        motor = codec.encode("VESC_SET_CURRENT_BRAKE", {"current": cmd.brake_current_a}, t_ns)
    else:
        motor = codec.encode("VESC_SET_RPM", {"erpm": speed_to_erpm(cmd.speed_mps)}, t_ns)
    servo = codec.encode("SERVO_CMD", {"position": steering_to_servo(cmd.steer_rad), "counter": counter & 0xFF}, t_ns)
    return [motor, servo]


def encode_host_heartbeat(codec: Codec, counter: int, mode: str, t_ns: TimeNs) -> CanFrame:
    """The host's per-period heartbeat."""
    return codec.encode("HOST_HEARTBEAT", {"counter": counter & 0xFF, "mode": HOST_MODES[mode]}, t_ns)


def encode_car_heartbeat(codec: Codec, counter: int, mode: str, t_ns: TimeNs) -> CanFrame:
    """The car bridge's heartbeat."""
    return codec.encode("CAR_HEARTBEAT", {"counter": counter & 0xFF, "mode": CAR_MODES[mode]}, t_ns)


def encode_estop(codec: Codec, *, engaged: bool, source: str, reason: str, counter: int, t_ns: TimeNs) -> CanFrame:
    """An e-stop frame (``engaged=False`` from the host clears a latched e-stop)."""
    if source not in ESTOP_SOURCES or reason not in ESTOP_REASONS:
        raise InvalidInputError(f"encode_estop: unknown source {source!r} or reason {reason!r}")
    return codec.encode(
        "ESTOP",
        {
            "engaged": 1 if engaged else 0,
            "source": ESTOP_SOURCES[source],
            "reason": ESTOP_REASONS[reason],
            "counter": counter & 0xFF,
        },
        t_ns,
    )


def decode_servo_steering(position: float) -> float:
    """Steering angle commanded by a SERVO_CMD position."""
    return servo_to_steering(min(SERVO_MAX, max(SERVO_MIN, position)))


def decode_rpm_speed(erpm: float) -> float:
    """Speed commanded by a SET_RPM value."""
    return erpm_to_speed(erpm)


def reason_name(code: float) -> str:
    """Name of an e-stop reason code (``"unknown"`` for codes outside the table)."""
    for name, value in ESTOP_REASONS.items():
        if value == int(code):
            return name
    return "unknown"
