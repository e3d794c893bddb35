"""The one place CAN payloads are packed and unpacked: the DBC file, through cantools.

Every frame that crosses the bus between the car computer (HOST), the VESC motor
controller and the car-side bridge firmware is described in ``resdob.dbc``. This
module adds what a DBC cannot say: the VESC controller id in the low byte of the
extended id, strict checks on the way in (unknown id, wrong length, non-finite or
out-of-range value → :class:`FrameRejected`, never a silently wrong number), and
value checks on the way out.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, Final, Literal

import cantools
import cantools.database

from resdob.core import InvalidInputError, TimeNs

DBC_RESOURCE: Final = "resdob.dbc"

VESC_CMD_SET_DUTY: Final = 0
VESC_CMD_SET_CURRENT: Final = 1
VESC_CMD_SET_CURRENT_BRAKE: Final = 2
VESC_CMD_SET_RPM: Final = 3
VESC_CMD_SET_POS: Final = 4
VESC_CMD_STATUS: Final = 9
VESC_CMD_STATUS_5: Final = 27

VESC_MESSAGES: Final = ("VESC_SET_RPM", "VESC_SET_CURRENT_BRAKE", "VESC_STATUS", "VESC_STATUS_5")
"""DBC messages whose extended id carries the VESC controller id in its low byte."""

HOST_TX: Final = ("VESC_SET_RPM", "VESC_SET_CURRENT_BRAKE", "SERVO_CMD", "HOST_HEARTBEAT", "ESTOP")
"""Messages the car computer sends."""

CAR_TX: Final = ("VESC_STATUS", "VESC_STATUS_5", "CAR_HEARTBEAT", "IMU", "POSE", "TWIST", "ESTOP")
"""Messages the car (VESC + bridge firmware) sends."""

RejectReason = Literal["unknown_id", "bad_dlc", "non_finite", "out_of_range", "decode_error", "remote_frame"]

ESTOP_REASONS: Final = {
    "none": 0,
    "operator": 1,
    "stale_telemetry": 2,
    "deadline": 3,
    "invalid_frame": 4,
    "heartbeat_lost": 5,
    "command_timeout": 6,
    "shutdown": 7,
    "fault": 8,
}
ESTOP_SOURCES: Final = {"host": 0, "car": 1, "remote": 2}
HOST_MODES: Final = {"idle": 0, "running": 1, "braking": 2, "estop": 3}
CAR_MODES: Final = {"idle": 0, "driving": 1, "timeout": 2, "estop": 3}


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame as it is on the bus (no decoding).

    Attributes:
        arbitration_id: 11-bit or 29-bit id.
        data: Payload, 0–8 bytes.
        is_extended_id: Whether ``arbitration_id`` is a 29-bit id.
        t_ns: Receive or send time, integer ns (the harness's clock).
        is_remote_frame: RTR frames carry no data and are never acted upon.
    """

    arbitration_id: int
    data: bytes
    is_extended_id: bool
    t_ns: TimeNs = 0
    is_remote_frame: bool = False

    def __post_init__(self) -> None:
        limit = 1 << (29 if self.is_extended_id else 11)
        if not (0 <= int(self.arbitration_id) < limit):
            raise InvalidInputError(f"CanFrame: id {self.arbitration_id:#x} out of range for its id format")
        if len(self.data) > 8:
            raise InvalidInputError(f"CanFrame: classic CAN payload is at most 8 bytes, got {len(self.data)}")

    @property
    def dlc(self) -> int:
        """Payload length in bytes."""
        return len(self.data)

    def with_time(self, t_ns: TimeNs) -> CanFrame:
        """The same frame stamped with ``t_ns``."""
        return CanFrame(self.arbitration_id, self.data, self.is_extended_id, int(t_ns), self.is_remote_frame)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready form used in logs (payload as hex)."""
        return {
            "id": self.arbitration_id,
            "extended": self.is_extended_id,
            "dlc": self.dlc,
            "data": self.data.hex(),
            "t_ns": self.t_ns,
        }

    @classmethod
    def from_json(cls, obj: Mapping[str, Any]) -> CanFrame:
        """Inverse of :meth:`to_json`."""
        return cls(int(obj["id"]), bytes.fromhex(str(obj["data"])), bool(obj["extended"]), int(obj.get("t_ns", 0)))


class FrameRejected(InvalidInputError):
    """A received frame that must not be acted upon.

    Attributes:
        reason: Machine-readable reason (counted by the harness).
        frame: The offending frame.
    """

    def __init__(self, reason: RejectReason, frame: CanFrame, detail: str) -> None:
        super().__init__(f"rejected CAN frame id={frame.arbitration_id:#x} dlc={frame.dlc} ({reason}): {detail}")
        self.reason: RejectReason = reason
        self.frame = frame


@dataclass(frozen=True)
class Decoded:
    """A frame decoded into physical values.

    Attributes:
        name: DBC message name, e.g. ``"VESC_STATUS"``.
        signals: Physical values by signal name (floats; enums as their integer).
        t_ns: The frame's time.
        controller_id: VESC controller id for VESC messages, else ``None``.
    """

    name: str
    signals: Mapping[str, float]
    t_ns: TimeNs
    controller_id: int | None = None

    def __getitem__(self, key: str) -> float:
        return self.signals[key]


@dataclass(frozen=True)
class _Entry:
    message: Any  # cantools Message
    lsb: dict[str, float] = field(default_factory=dict)


def load_database() -> cantools.database.can.Database:
    """The project DBC, parsed strictly (overlapping signals are an error)."""
    text = resources.files("resdob.firmware_bridge").joinpath(DBC_RESOURCE).read_text(encoding="utf-8")
    db = cantools.database.load_string(text, database_format="dbc", strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


class Codec:
    """Encode and decode the project's CAN frames.

    Args:
        controller_id: VESC controller id (0–255) of the drive motor; VESC frames
            from any other controller are rejected as unknown.
        accept: Message names this end accepts on receive (default: all).
            The harness passes :data:`CAR_TX`, the car emulator :data:`HOST_TX`,
            so a frame meant for the other side is rejected and counted.
    """

    def __init__(self, controller_id: int = 0, accept: tuple[str, ...] | None = None) -> None:
        if not (0 <= int(controller_id) <= 0xFF):
            raise InvalidInputError(f"Codec: VESC controller id must be 0..255, got {controller_id}")
        self.controller_id = int(controller_id)
        self.db = load_database()
        self._by_name: dict[str, _Entry] = {}
        self._by_bus_id: dict[tuple[bool, int], _Entry] = {}
        accept_set = set(accept) if accept is not None else None
        for msg in self.db.messages:
            lsb = {s.name: float(s.scale) if not s.is_float else 0.0 for s in msg.signals}
            entry = _Entry(msg, lsb)
            self._by_name[msg.name] = entry
            if accept_set is None or msg.name in accept_set:
                self._by_bus_id[(bool(msg.is_extended_frame), self.bus_id(msg.name))] = entry
        if accept_set is not None and not accept_set <= set(self._by_name):
            raise InvalidInputError(f"Codec: unknown message names {sorted(accept_set - set(self._by_name))}")

    @property
    def message_names(self) -> tuple[str, ...]:
        """Every message in the DBC."""
        return tuple(self._by_name)

    def message(self, name: str) -> Any:
        """The cantools message ``name``."""
        try:
            return self._by_name[name].message
        except KeyError:
            raise InvalidInputError(f"Codec: no message {name!r} in the DBC") from None

    def bus_id(self, name: str) -> int:
        """The arbitration id ``name`` has on this bus (VESC ids carry ``controller_id``)."""
        msg = self.message(name)
        if name in VESC_MESSAGES:
            return int(msg.frame_id) | self.controller_id
        return int(msg.frame_id)

    def bus_database(self, *, cantools_decode_compat: bool = False) -> cantools.database.can.Database:
        """The DBC with the VESC messages at this controller's ids, as other CAN tools need it.

        ``resdob.dbc`` holds controller 0's ids; a DBC cannot say that the low byte
        is the controller id, so tools that only read a DBC (SavvyCAN, cantools,
        Vector tools) need one generated for the configured id.

        Args:
            cantools_decode_compat: Declare the VESC messages whose id is ≤ 0x7FF
                (SET_RPM, SET_CURRENT_BRAKE: 0x2xx/0x3xx for every controller) as
                standard frames. Only for ``cantools decode``, whose candump reader
                looks every id ≤ 0x7FF up as an 11-bit id and so never finds these
                extended frames; such a DBC misdescribes the bus for anything else.

        Raises:
            InvalidInputError: In compat mode, a VESC id collides with one of the
                project's own 11-bit ids (controller ids 0x10–0x13).
        """
        db = load_database()
        taken = {int(m.frame_id) for m in db.messages if not m.is_extended_frame}
        for msg in db.messages:
            if msg.name not in VESC_MESSAGES:
                continue
            msg.frame_id = self.bus_id(msg.name)
            if cantools_decode_compat and msg.frame_id <= 0x7FF:
                if msg.frame_id in taken:
                    raise InvalidInputError(
                        f"Codec: {msg.name} at controller id {self.controller_id} has id {msg.frame_id:#x}, "
                        "which an 11-bit project frame uses; no cantools-compatible DBC exists for this id"
                    )
                msg.is_extended_frame = False
        db.refresh()
        return db

    def dbc_text(self, *, cantools_decode_compat: bool = False) -> str:
        """:meth:`bus_database` as DBC text (see there for ``cantools_decode_compat``)."""
        text: str = self.bus_database(cantools_decode_compat=cantools_decode_compat).as_dbc_string()
        return text

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """``(minimum, maximum)`` of a signal in physical units, from the DBC."""
        sig = self.message(name).get_signal_by_name(signal)
        return float(sig.minimum), float(sig.maximum)

    def encode(
        self, name: str, signals: Mapping[str, float], t_ns: TimeNs = 0, *, allow_invalid: bool = False
    ) -> CanFrame:
        """Encode physical ``signals`` of message ``name`` into a frame.

        Args:
            name: DBC message name.
            signals: A value for every signal of the message.
            t_ns: Time stamped on the frame.
            allow_invalid: Skip the finite/range checks (fault injection only:
                lets the emulator send a NaN yaw rate like a faulty IMU would).

        Raises:
            InvalidInputError: Missing/unknown signal, non-finite or out-of-range value.
        """
        msg = self.message(name)
        expected = {s.name for s in msg.signals}
        if set(signals) != expected:
            raise InvalidInputError(f"Codec.encode({name}): need signals {sorted(expected)}, got {sorted(signals)}")
        values: dict[str, float | int] = {}
        for sig in msg.signals:
            v = float(signals[sig.name])
            if not allow_invalid:
                if not math.isfinite(v):
                    raise InvalidInputError(f"Codec.encode({name}): {sig.name} is not finite ({v})")
                half = 0.5 * float(sig.scale) if not sig.is_float else 0.0
                if v < float(sig.minimum) - half or v > float(sig.maximum) + half:
                    raise InvalidInputError(
                        f"Codec.encode({name}): {sig.name}={v} outside [{sig.minimum}, {sig.maximum}] {sig.unit or ''}"
                    )
            values[sig.name] = (
                v if sig.is_float else _to_raw(v, float(sig.scale), float(sig.offset), sig.length, sig.is_signed)
            )
        data = msg.encode(values, scaling=False, strict=False)
        return CanFrame(self.bus_id(name), bytes(data), bool(msg.is_extended_frame), int(t_ns))

    def decode(self, frame: CanFrame) -> Decoded:
        """Decode a received frame, or reject it.

        Raises:
            FrameRejected: Unknown id (or not accepted here), remote frame, wrong
                payload length, non-finite value, value outside the DBC range.
        """
        if frame.is_remote_frame:
            raise FrameRejected("remote_frame", frame, "remote frames are not part of the protocol")
        entry = self._by_bus_id.get((frame.is_extended_id, frame.arbitration_id))
        if entry is None:
            kind = "extended" if frame.is_extended_id else "standard"
            raise FrameRejected("unknown_id", frame, f"no accepted {kind} message with this id")
        msg = entry.message
        if frame.dlc != msg.length:
            raise FrameRejected("bad_dlc", frame, f"{msg.name} has length {msg.length}")
        try:
            raw = msg.decode(frame.data, decode_choices=False, scaling=True)
        except Exception as err:  # cantools raises several types on malformed payloads
            raise FrameRejected("decode_error", frame, f"{msg.name}: {err}") from err
        out: dict[str, float] = {}
        for sig in msg.signals:
            v = float(raw[sig.name])
            if not math.isfinite(v):
                raise FrameRejected("non_finite", frame, f"{msg.name}.{sig.name} = {v}")
            half = 0.5 * entry.lsb[sig.name]
            if v < float(sig.minimum) - half or v > float(sig.maximum) + half:
                raise FrameRejected(
                    "out_of_range", frame, f"{msg.name}.{sig.name} = {v} outside [{sig.minimum}, {sig.maximum}]"
                )
            out[sig.name] = v
        cid = frame.arbitration_id & 0xFF if msg.name in VESC_MESSAGES else None
        return Decoded(msg.name, out, frame.t_ns, cid)


def _to_raw(value: float, scale: float, offset: float, bits: int, signed: bool) -> int:
    """Nearest raw integer of a physical value (rounded, not truncated), saturated to ``bits``.

    Saturation only matters with ``allow_invalid``; checked values are in range.
    """
    if not math.isfinite(value):
        return 0
    raw = round((value - offset) / scale)
    lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if signed else (0, (1 << bits) - 1)
    return max(lo, min(hi, raw))
