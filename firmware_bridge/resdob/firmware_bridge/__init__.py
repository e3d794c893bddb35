"""resdob.firmware_bridge: the CAN protocol between the car computer and its firmware.

One DBC file (``resdob.dbc``) describes every frame: the VESC motor controller's
SET_RPM, SET_CURRENT_BRAKE, STATUS and STATUS_5 with their real ids and
scalings, and project frames for the steering servo, IMU yaw rate, pose and
twist from the localisation source, heartbeats with counters and an e-stop.
:class:`Codec` is the only code that packs or unpacks payloads.
"""

from resdob.firmware_bridge.codec import (
    CAR_MODES,
    CAR_TX,
    ESTOP_REASONS,
    ESTOP_SOURCES,
    HOST_MODES,
    HOST_TX,
    VESC_CMD_SET_CURRENT_BRAKE,
    VESC_CMD_SET_RPM,
    VESC_CMD_STATUS,
    VESC_CMD_STATUS_5,
    VESC_MESSAGES,
    CanFrame,
    Codec,
    Decoded,
    FrameRejected,
    load_database,
)
from resdob.firmware_bridge.f1tenth import (
    ERPM_PER_MPS,
    SERVO_GAIN,
    SERVO_MAX,
    SERVO_MIN,
    SERVO_OFFSET,
    STEER_LIMIT_RAD,
    STEER_MAX_RAD,
    STEER_MIN_RAD,
    WHEELBASE_M,
    erpm_to_speed,
    servo_to_steering,
    speed_to_erpm,
    steering_to_servo,
)
from resdob.firmware_bridge.messages import (
    DriveCommand,
    encode_car_heartbeat,
    encode_drive,
    encode_estop,
    encode_host_heartbeat,
    reason_name,
)

__all__ = [
    "CAR_MODES",
    "CAR_TX",
    "ERPM_PER_MPS",
    "ESTOP_REASONS",
    "ESTOP_SOURCES",
    "HOST_MODES",
    "HOST_TX",
    "SERVO_GAIN",
    "SERVO_MAX",
    "SERVO_MIN",
    "SERVO_OFFSET",
    "STEER_LIMIT_RAD",
    "STEER_MAX_RAD",
    "STEER_MIN_RAD",
    "VESC_CMD_SET_CURRENT_BRAKE",
    "VESC_CMD_SET_RPM",
    "VESC_CMD_STATUS",
    "VESC_CMD_STATUS_5",
    "VESC_MESSAGES",
    "WHEELBASE_M",
    "CanFrame",
    "Codec",
    "Decoded",
    "DriveCommand",
    "FrameRejected",
    "encode_car_heartbeat",
    "encode_drive",
    "encode_estop",
    "encode_host_heartbeat",
    "erpm_to_speed",
    "load_database",
    "reason_name",
    "servo_to_steering",
    "speed_to_erpm",
    "steering_to_servo",
]
