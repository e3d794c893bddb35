"""Transports: where CAN frames come from and go to, behind one small interface.

A :class:`Transport` sends and receives :class:`~resdob.firmware_bridge.CanFrame`
objects. The base class does everything transports share — stamping received
frames on the injected clock, counting, and handing every frame to *taps*
(the MCAP recorder is one) — so a plugin only implements ``name``,
``is_virtual``, ``_send``, ``_recv`` and ``_close``.

Received frames carry the time the bus stamped them (``bus_timestamps``:
python-can's ``msg.timestamp``, the sender's time on the virtual bus, the
kernel's receive time on SocketCAN), mapped onto the harness clock, so a frame
that waited in a queue reads as old as it is; a transport without bus times is
stamped when it is read. Plugins register by name with :func:`register_transport`, or
from another distribution through the ``resdob.hil.transports`` entry-point
group; :func:`open_transport` builds one by name.

Built in: ``can`` (python-can, any interface it supports: ``virtual`` in tests
and CI, ``socketcan`` on the car) and ``mcap`` (replays the received frames of
a recorded log).
"""

from __future__ import annotations

import abc
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar, Literal

from resdob.core import Clock, InvalidInputError, MonotonicClock, ResdobError, TimeNs
from resdob.firmware_bridge import CanFrame

Direction = Literal["rx", "tx"]
Tap = Callable[[Direction, CanFrame], None]


class TransportError(ResdobError):
    """The bus failed (driver error, closed bus)."""


@dataclass
class TransportStats:
    """Counters every transport keeps.

    Attributes:
        tx: Frames sent.
        rx: Frames received.
        tx_errors: Sends the driver refused.
    """

    tx: int = 0
    rx: int = 0
    tx_errors: int = 0
    rx_invalid: int = 0
    """Frames the driver delivered that are not CAN frames (an out-of-range id): dropped, counted."""
    rx_dropped: int = 0
    """Frames read off the bus and discarded unread by :meth:`Transport.drain_newest` (a backlog)."""


class Transport(abc.ABC):
    """A CAN frame source/sink.

    Args:
        clock: Stamps received frames (``t_ns``) and sent frames without a time.

    Attributes:
        name: Human-readable name, e.g. ``"can:virtual:ch0"``.
    """

    kind: ClassVar[str] = ""
    stamps_rx: ClassVar[bool] = True
    """Whether received frames get a time on this clock (a replayer keeps the logged one)."""
    bus_timestamps: ClassVar[bool] = False
    """Whether ``_recv`` returns frames stamped with the bus's time on this clock (kept if not later
    than now); otherwise a frame is stamped when it is read."""

    def __init__(self, clock: Clock | None = None) -> None:
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.stats = TransportStats()
        self.taps: list[Tap] = []
        self._closed = False
        self._lock = threading.Lock()

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """Name shown in logs and errors."""

    @property
    @abc.abstractmethod
    def is_virtual(self) -> bool:
        """True when no real vehicle can be moved through it.

        No default: the harness refuses a non-virtual transport unless armed, so a
        transport that forgot to say what it is must not pass as virtual.
        """

    @abc.abstractmethod
    def _send(self, frame: CanFrame) -> None:
        """Put one frame on the bus (raise :class:`TransportError` on failure)."""

    @abc.abstractmethod
    def _recv(self, timeout_s: float) -> CanFrame | None:
        """Take one frame off the bus, waiting at most ``timeout_s``."""

    def _close(self) -> None:  # noqa: B027 - optional hook
        """Release the driver."""

    def send(self, frame: CanFrame, *, stamp: bool = True) -> CanFrame:
        """Send ``frame``; returns it stamped with the clock's send time (taps and logs see that one).

        Args:
            frame: The frame.
            stamp: With ``False`` the frame keeps its own time (an emulator replaying a
                frame that waited in a queue).
        """
        if self._closed:
            raise TransportError(f"{self.name}: send on a closed transport")
        stamped = frame.with_time(self.clock.now_ns()) if stamp else frame
        try:
            self._send(stamped)
        except TransportError:
            self.stats.tx_errors += 1
            raise
        self.stats.tx += 1
        for tap in self.taps:
            tap("tx", stamped)
        return stamped

    def recv(self, timeout_s: float = 0.0) -> CanFrame | None:
        """Next received frame stamped with the receive time, or ``None`` after ``timeout_s``."""
        if self._closed:
            raise TransportError(f"{self.name}: recv on a closed transport")
        frame = self._recv(max(0.0, float(timeout_s)))
        if frame is None:
            return None
        frame = self._stamp(frame)
        self.stats.rx += 1
        for tap in self.taps:
            tap("rx", frame)
        return frame

    def drain(self, max_frames: int) -> tuple[list[CanFrame], bool]:
        """Every frame waiting now, up to ``max_frames``.

        Returns:
            The frames, and whether more were left waiting (a flood).
        """
        frames: list[CanFrame] = []
        while len(frames) < max_frames:
            frame = self.recv(0.0)
            if frame is None:
                return frames, False
            frames.append(frame)
        return frames, True

    def drain_newest(self, max_frames: int, *, keep_id: int | None = None) -> tuple[list[CanFrame], int, bool]:
        """What is waiting now, bounded: the newest ``max_frames`` of at most ``2 * max_frames``.

        A backlog is old news for a control loop (the next telemetry supersedes it), so
        the older surplus is discarded unread — untapped, counted in ``stats.rx_dropped``
        — except frames on ``keep_id`` (the car's e-stop), which are always kept.

        Returns:
            The kept frames in arrival order, how many were discarded, and whether more
            were still waiting.
        """
        frames, more = self.drain_raw(2 * max_frames)
        surplus = len(frames) - max_frames
        if surplus <= 0:
            kept = frames
        else:
            old, new = frames[:surplus], frames[surplus:]
            kept = [f for f in old if f.arbitration_id == keep_id] + new
        dropped = len(frames) - len(kept)
        self.stats.rx_dropped += dropped
        self.stats.rx += len(kept)
        for frame in kept:
            for tap in self.taps:
                tap("rx", frame)
        return kept, dropped, more

    def drain_raw(self, max_frames: int) -> tuple[list[CanFrame], bool]:
        """Up to ``max_frames`` waiting frames, stamped but not counted or tapped (see :meth:`drain_newest`)."""
        if self._closed:
            raise TransportError(f"{self.name}: recv on a closed transport")
        out: list[CanFrame] = []
        while len(out) < max_frames:
            frame = self._recv(0.0)
            if frame is None:
                return out, False
            out.append(self._stamp(frame))
        return out, True

    def _stamp(self, frame: CanFrame) -> CanFrame:
        if not self.stamps_rx:
            return frame
        now = self.clock.now_ns()
        # a bus time later than now (a skewed or spoofed stamp) must not make a frame look fresh
        t = min(frame.t_ns, now) if self.bus_timestamps else now
        return frame if t == frame.t_ns else frame.with_time(t)

    def close(self) -> None:
        """Close the driver (idempotent)."""
        if not self._closed:
            self._closed = True
            self._close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def __enter__(self) -> Transport:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_REGISTRY: dict[str, type[Transport]] = {}


def register_transport(kind: str) -> Callable[[type[Transport]], type[Transport]]:
    """Class decorator: make a transport available to :func:`open_transport` as ``kind``."""

    def deco(cls: type[Transport]) -> type[Transport]:
        cls.kind = kind
        _REGISTRY[kind] = cls
        return cls

    return deco


def transport_kinds() -> tuple[str, ...]:
    """Registered transport names, including entry-point plugins."""
    for ep in entry_points(group="resdob.hil.transports"):
        if ep.name not in _REGISTRY:
            try:
                _REGISTRY[ep.name] = ep.load()
            except Exception:  # a broken third-party plugin must not break the built-ins
                continue
    return tuple(sorted(_REGISTRY))


def open_transport(kind: str, **kwargs: Any) -> Transport:
    """Build the transport registered as ``kind`` with ``kwargs``."""
    if kind not in transport_kinds():
        raise InvalidInputError(f"unknown transport {kind!r}; known: {', '.join(transport_kinds())}")
    return _REGISTRY[kind](**kwargs)


@register_transport("can")
class CanBusTransport(Transport):
    """A python-can bus: ``virtual`` for tests and the emulator, ``socketcan`` on the car.

    Received frames keep python-can's ``msg.timestamp``: on the ``virtual`` bus both
    ends share one clock and each frame carries its sender's time on it (the bus is
    opened with ``preserve_timestamps``); on a real interface the timestamp is wall
    time and is mapped onto ``clock`` through the current wall/clock offset.

    Args:
        interface: python-can interface name (``virtual``, ``socketcan``, ``pcan``, ...).
        channel: Channel (``can0``; any unique string on ``virtual``).
        bitrate: Bit rate for interfaces that set it (VESC default 500 kbit/s).
        clock: Receive-stamping clock.
        bus_kwargs: Extra keyword arguments for :class:`can.Bus`.
    """

    def __init__(
        self,
        interface: str = "virtual",
        channel: str = "resdob",
        bitrate: int = 500_000,
        clock: Clock | None = None,
        **bus_kwargs: Any,
    ) -> None:
        super().__init__(clock)
        import can

        self._can = can
        self.interface = interface
        self.channel = channel
        self._virtual = interface == "virtual"
        kwargs = dict(bus_kwargs)
        if self._virtual:
            kwargs.setdefault("preserve_timestamps", True)
        else:
            kwargs.setdefault("bitrate", bitrate)
        try:
            self.bus = can.Bus(channel=channel, interface=interface, **kwargs)
        except Exception as err:  # python-can raises many driver-specific types
            raise TransportError(f"cannot open CAN interface {interface!r} channel {channel!r}: {err}") from err

    bus_timestamps: ClassVar[bool] = True

    @property
    def name(self) -> str:
        return f"can:{self.interface}:{self.channel}"

    @property
    def is_virtual(self) -> bool:
        return self._virtual

    def _bus_time_ns(self, timestamp: float) -> TimeNs:
        if self._virtual:
            return round(timestamp * 1e9)
        return self.clock.now_ns() - (time.time_ns() - round(timestamp * 1e9))

    def _send(self, frame: CanFrame) -> None:
        msg = self._can.Message(
            timestamp=frame.t_ns / 1e9,
            arbitration_id=frame.arbitration_id,
            data=frame.data,
            is_extended_id=frame.is_extended_id,
            is_remote_frame=frame.is_remote_frame,
            dlc=frame.dlc,
        )
        try:
            self.bus.send(msg)
        except self._can.CanError as err:
            raise TransportError(f"{self.name}: send failed: {err}") from err

    def _recv(self, timeout_s: float) -> CanFrame | None:
        while True:
            try:
                msg = self.bus.recv(timeout=timeout_s)
            except self._can.CanError as err:
                raise TransportError(f"{self.name}: receive failed: {err}") from err
            if msg is None:
                return None
            t_ns = self._bus_time_ns(float(msg.timestamp))
            try:
                if msg.is_error_frame or msg.is_fd:
                    # error/FD frames are not part of the protocol: surface them with an impossible length
                    return CanFrame(msg.arbitration_id & 0x1FFFFFFF, bytes(msg.data[:8]), True, t_ns, True)
                return CanFrame(
                    int(msg.arbitration_id),
                    bytes(msg.data[: msg.dlc]),
                    bool(msg.is_extended_id),
                    t_ns,
                    bool(msg.is_remote_frame),
                )
            except InvalidInputError:
                # not a CAN frame (an id beyond its format): count it and read on
                self.stats.rx_invalid += 1
                timeout_s = 0.0

    def _close(self) -> None:
        self.bus.shutdown()


class RecordedFramesTransport(Transport):
    """Delivers recorded frames in the order given; sent frames go nowhere and are kept in :attr:`sent`.

    With a clock, a frame is released only once ``clock.now_ns()`` has reached
    its ``t_ns`` (so a harness fed from it sees the recorded timing); without
    one, frames come out as fast as they are asked for. No bus is involved, so
    it is virtual.

    Args:
        frames: The frames, ``t_ns`` on the consuming clock.
        clock: When given, gates frames by their time.
        name: Name shown for the transport.
    """

    stamps_rx: ClassVar[bool] = False

    def __init__(self, frames: list[CanFrame], clock: Clock | None = None, name: str = "recorded") -> None:
        super().__init__(clock)
        self._gate = clock is not None
        self._frames = list(frames)
        self._next = 0
        self._name = name
        self.sent: list[CanFrame] = []

    @property
    def name(self) -> str:
        return self._name

    @property
    def is_virtual(self) -> bool:
        return True

    @property
    def remaining(self) -> int:
        """Frames not delivered yet."""
        return len(self._frames) - self._next

    @property
    def end_ns(self) -> TimeNs:
        """Time of the latest frame (0 when there are none)."""
        return max((f.t_ns for f in self._frames), default=0)

    def _send(self, frame: CanFrame) -> None:
        self.sent.append(frame)

    def _recv(self, timeout_s: float) -> CanFrame | None:
        if self._next >= len(self._frames):
            return None
        frame = self._frames[self._next]
        if self._gate and frame.t_ns > self.clock.now_ns():
            return None
        self._next += 1
        return frame


@register_transport("mcap")
class McapReplayTransport(RecordedFramesTransport):
    """Replays the frames a recorded run *received*, in log order (see :class:`RecordedFramesTransport`).

    Args:
        path: The MCAP log.
        clock: When given, gates frames by their logged receive time.
        strict: Raise on a truncated log instead of replaying what could be read.
    """

    def __init__(self, path: str | Path, clock: Clock | None = None, strict: bool = True) -> None:
        from resdob.hil.log import read_log

        self.path = Path(path)
        self.log = read_log(self.path, strict=strict)
        try:
            frames = [CanFrame.from_json(m.data) for m in self.log.messages("/can/rx")]
        except (KeyError, TypeError, ValueError, InvalidInputError) as err:
            raise ResdobError(f"{self.path}: a /can/rx record is not a CAN frame ({err})") from err
        super().__init__(frames, clock, f"mcap:{self.path.name}")
