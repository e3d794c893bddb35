"""Standard CAN log files (candump ``.log``, Vector ``.asc``, ``.blf``): export, decode, replay.

A field engineer records the bus with ``candump -l`` or a Vector tool; these
functions meet that workflow with python-can's log readers and writers, which
keep each frame's extended-id flag. That flag matters: the VESC command ids
(SET_RPM ``0x3xx``, SET_CURRENT_BRAKE ``0x2xx``) are small numbers in a 29-bit
id, and a reader that guesses the id format from the number (``cantools decode``
does) takes them for 11-bit frames.

* :func:`export_can` writes the raw frames of an MCAP run log to one of the formats.
* :func:`decode_can_log` decodes a CAN log with the project DBC (generated for the
  controller id) or any DBC file, looking each frame up with its own id format.
* :func:`replay_can_log` drives a fresh harness with the car's frames from a CAN log
  in lock step, recording an MCAP log that ``resdob hil replay --check`` verifies.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import can
import cantools.database
from can.io.blf import BLFParseError

from resdob.core import InvalidInputError, ManualClock, ResdobError
from resdob.firmware_bridge import CAR_TX, ESTOP_SOURCES, VESC_MESSAGES, CanFrame, Codec, FrameRejected
from resdob.hil.log import read_log
from resdob.hil.transport import RecordedFramesTransport

FORMATS: Final = {"log": ".log", "asc": ".asc", "blf": ".blf"}
"""``--format`` name → file suffix (candump ``-l`` log, Vector ASC, Vector BLF)."""

_WRITERS: Final = {"log": can.CanutilsLogWriter, "asc": can.ASCWriter, "blf": can.BLFWriter}
_NS: Final = 1_000_000_000


def can_log_format(path: str | Path) -> str | None:
    """The format name of a CAN log path by its suffix, or ``None`` when it is not one."""
    suffix = Path(path).suffix.lower()
    return next((name for name, s in FORMATS.items() if s == suffix), None)


@dataclass(frozen=True)
class LoggedFrame:
    """One frame read from a CAN log.

    Attributes:
        frame: The frame; ``t_ns`` counts from the log's first frame.
        timestamp_s: The log's own timestamp (epoch seconds in candump logs).
        is_rx: Direction as the log says it (ASC/BLF); candump logs have none (``True``).
        channel: The log's channel name, if any.
    """

    frame: CanFrame
    timestamp_s: float
    is_rx: bool
    channel: str


def export_can(src: str | Path, dst: str | Path, fmt: str | None = None, *, channel: str = "can0") -> int:
    """Write the raw frames of an MCAP run log (``/can/rx`` and ``/can/tx``) to a CAN log.

    Timestamps are the MCAP log times (the wall clock in logs that record the
    run's start; older logs count from 0). Received frames are marked Rx, sent
    ones Tx, where the format has a direction.

    Args:
        src: The ``.mcap`` run log.
        dst: The output file.
        fmt: ``log``, ``asc`` or ``blf``; default: from ``dst``'s suffix.
        channel: Channel name written into the log (candump needs one).

    Returns:
        The number of frames written.

    Raises:
        InvalidInputError: Unknown format, or ``dst`` has no recognisable suffix.
        LogReadError: The MCAP log is truncated or corrupt.
    """
    name = fmt if fmt is not None else can_log_format(dst)
    if name not in _WRITERS:
        raise InvalidInputError(
            f"export-can: format must be one of {', '.join(FORMATS)} (or a {'/'.join(FORMATS.values())} file), "
            f"got {fmt if fmt is not None else Path(dst).suffix or dst!r}"
        )
    log = read_log(src)
    frames: list[tuple[int, bool, CanFrame]] = []
    for direction in ("rx", "tx"):
        for m in log.messages(f"/can/{direction}"):
            frames.append((m.log_time_ns, direction == "rx", CanFrame.from_json(m.data)))
    frames.sort(key=lambda f: f[0])
    out = Path(dst)
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = _WRITERS[name](out) if name != "log" else can.CanutilsLogWriter(out, channel=channel)
    try:
        for t_ns, is_rx, fr in frames:
            writer.on_message_received(
                can.Message(
                    timestamp=t_ns / _NS,
                    arbitration_id=fr.arbitration_id,
                    is_extended_id=fr.is_extended_id,
                    is_remote_frame=fr.is_remote_frame,
                    dlc=fr.dlc,
                    data=fr.data,
                    is_rx=is_rx,
                    channel=channel,
                )
            )
    finally:
        writer.stop()
    return len(frames)


def read_can_log(path: str | Path) -> list[LoggedFrame]:
    """Every data or remote frame of a CAN log (error frames skipped), in file order.

    Raises:
        InvalidInputError: Missing file, unsupported suffix, a line/record python-can
            cannot parse, or no frame at all.
    """
    p = Path(path)
    if not p.is_file():
        raise InvalidInputError(f"{p}: no such CAN log")
    if can_log_format(p) is None:
        raise InvalidInputError(f"{p}: not a CAN log (expected {', '.join(FORMATS.values())})")
    out: list[LoggedFrame] = []
    t0: float | None = None
    try:
        for msg in can.LogReader(p):
            if msg.is_error_frame:
                continue
            t0 = msg.timestamp if t0 is None else t0
            frame = CanFrame(
                int(msg.arbitration_id),
                bytes(msg.data) if not msg.is_remote_frame else b"",
                bool(msg.is_extended_id),
                round((msg.timestamp - t0) * _NS),
                bool(msg.is_remote_frame),
            )
            out.append(LoggedFrame(frame, float(msg.timestamp), bool(msg.is_rx), str(msg.channel or "")))
    except (ValueError, IndexError, KeyError, OSError, EOFError, struct.error, BLFParseError, can.CanError) as err:
        raise InvalidInputError(f"{p}: cannot read as a CAN log: {type(err).__name__}: {err}") from err
    if not out:
        raise InvalidInputError(f"{p}: no CAN frames in the file (or none python-can could parse)")
    return out


def load_dbc(path: str | Path) -> cantools.database.can.Database:
    """A DBC file parsed strictly.

    Raises:
        InvalidInputError: Missing or malformed file.
    """
    p = Path(path)
    try:
        db = cantools.database.load_file(p, database_format="dbc", strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError, ValueError) as err:
        raise InvalidInputError(f"{p}: cannot load the DBC: {err}") from err
    if not isinstance(db, cantools.database.can.Database):
        raise InvalidInputError(f"{p}: not a CAN database")
    return db


@dataclass(frozen=True)
class DecodedFrame:
    """One decoded CAN log line.

    Attributes:
        logged: The frame as read.
        name: DBC message name, or ``None`` when the DBC has no message with this id and format.
        signals: Physical signal values (empty when not decoded).
        error: Why a known message did not decode (wrong length, ...), else ``None``.
    """

    logged: LoggedFrame
    name: str | None
    signals: dict[str, Any]
    error: str | None = None

    def line(self) -> str:
        """candump-like text: time, channel, id (8 hex digits when extended), payload, decoded signals."""
        fr = self.logged.frame
        ident = f"{fr.arbitration_id:08X}" if fr.is_extended_id else f"{fr.arbitration_id:03X}"
        head = f"({self.logged.timestamp_s:.6f}) {self.logged.channel or '-'} {ident}#{fr.data.hex().upper()}"
        if self.name is None:
            kind = "extended" if fr.is_extended_id else "standard"
            return f"{head} :: unknown {kind} id {fr.arbitration_id:#x}"
        if self.error is not None:
            return f"{head} :: {self.name}: {self.error}"
        sig = ", ".join(f"{k}={v:g}" if isinstance(v, float | int) else f"{k}={v}" for k, v in self.signals.items())
        return f"{head} :: {self.name}({sig})"


def decode_can_log(path: str | Path, db: cantools.database.can.Database) -> Iterator[DecodedFrame]:
    """Decode every frame of a CAN log with ``db``, each looked up with its own id format.

    Raises:
        InvalidInputError: The log cannot be read (see :func:`read_can_log`).
    """
    for logged in read_can_log(path):
        fr = logged.frame
        try:
            msg = db.get_message_by_frame_id(fr.arbitration_id, force_extended_id=fr.is_extended_id)
        except KeyError:
            yield DecodedFrame(logged, None, {})
            continue
        try:
            values = msg.decode(fr.data, decode_choices=True, scaling=True)
        except Exception as err:  # cantools raises several types on malformed payloads
            yield DecodedFrame(logged, msg.name, {}, f"{type(err).__name__}: {err}")
            continue
        if not isinstance(values, Mapping):  # a container message: not in the project's DBC
            yield DecodedFrame(logged, msg.name, {}, "container messages are not decoded")
            continue
        yield DecodedFrame(
            logged, msg.name, {k: v if isinstance(v, int | float) else str(v) for k, v in values.items()}
        )


def car_frames(frames: list[LoggedFrame], controller_id: int) -> list[CanFrame]:
    """The frames a host would receive: the car's (VESC telemetry, bridge frames, car-side e-stops).

    Direction is taken from the payload, not the log (candump logs have none):
    a frame counts when the host codec accepts it, and an ESTOP only when its
    source is not the host.
    """
    codec = Codec(controller_id=controller_id, accept=CAR_TX)
    out = []
    for lf in frames:
        try:
            dec = codec.decode(lf.frame)
        except FrameRejected:
            continue
        if dec.name == "ESTOP" and int(dec["source"]) == ESTOP_SOURCES["host"]:
            continue
        out.append(lf.frame)
    return out


def replay_can_log(path: str | Path, spec: Any, record: str | Path) -> dict[str, Any]:
    """Drive the harness with the car's frames of a CAN log in lock step and record an MCAP log.

    The harness runs ``spec``'s method and harness config (a
    :class:`~resdob.hil.session.SessionSpec`) one period at a time on a manual
    clock, from the log's first frame until one stale timeout after its last,
    so the end of the log is seen as stale telemetry and answered by a brake.
    The recorded log times start at the CAN log's first timestamp (epoch
    seconds in candump and BLF logs).

    Returns:
        Steps run, frames delivered and sent, and the record path.

    Raises:
        InvalidInputError: The CAN log cannot be read or holds no frame of the car.
    """
    from resdob.hil.harness import Harness
    from resdob.hil.log import McapRecorder
    from resdob.hil.methods import build_method
    from resdob.hil.session import foxglove_topics
    from resdob.hil.task import CommuteTask

    p = Path(path)
    cid = spec.harness.controller_id
    logged = read_can_log(p)
    frames = car_frames(logged, cid)
    # the log's own clock for the MCAP log times: candump and BLF logs hold epoch times, ASC often 0
    offset = max(0, round(logged[0].timestamp_s * _NS))
    vesc_ids = {Codec(controller_id=cid).bus_id(name) for name in VESC_MESSAGES}
    if not any(f.is_extended_id and f.arbitration_id in vesc_ids for f in frames):
        raise InvalidInputError(f"{p}: no VESC telemetry from controller id {cid} (wrong --controller-id?)")
    clock = ManualClock(0)
    transport = RecordedFramesTransport(sorted(frames, key=lambda f: f.t_ns), clock, f"canlog:{p.name}")
    task = CommuteTask()
    period = spec.harness.period_ns
    method = build_method(spec.method, period, task)
    # lock step on a manual clock: any learning runs inline, as the replay of this log will assume
    meta = {
        **spec.metadata(),
        "can_log": p.name,
        "log_time_offset_ns": offset,
        "start_wall_ns": offset,
        "lockstep": True,
        "learn_in_background": False,
    }
    steps = (transport.end_ns + spec.harness.stale_timeout_ns) // period + 2
    with McapRecorder(record, meta, time_offset_ns=offset, foxglove_topics=foxglove_topics(spec)) as recorder:
        harness = Harness(transport, method, clock, spec.harness, recorder=recorder, task=task)
        try:
            for k in range(int(steps)):
                clock.set(k * period)
                harness.step()
        finally:
            harness.shutdown()
    if transport.remaining:
        raise ResdobError(f"{p}: {transport.remaining} frames were not delivered (internal error)")
    return {"steps": int(steps), "frames_in": len(frames), "frames_out": len(transport.sent), "record": str(record)}
