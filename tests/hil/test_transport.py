"""Transports back to back on python-can's virtual bus, the registry, and the MCAP replayer."""

from __future__ import annotations

import pytest

from resdob.core import InvalidInputError, ManualClock
from resdob.firmware_bridge import CanFrame, Codec
from resdob.hil.log import McapRecorder
from resdob.hil.transport import (
    CanBusTransport,
    McapReplayTransport,
    Transport,
    TransportError,
    open_transport,
    register_transport,
    transport_kinds,
)


def test_virtual_back_to_back(channel: str) -> None:
    clock = ManualClock(5)
    a = open_transport("can", interface="virtual", channel=channel, clock=clock)
    b = CanBusTransport("virtual", channel, clock=clock)
    seen: list[tuple[str, CanFrame]] = []
    b.taps.append(lambda d, f: seen.append((d, f)))
    try:
        assert a.is_virtual and a.name == f"can:virtual:{channel}"
        frame = Codec(controller_id=7).encode("VESC_SET_RPM", {"erpm": -300})
        sent = a.send(frame)
        assert sent.t_ns == 5  # stamped with the clock on send
        clock.advance(10)
        got = b.recv(0.1)
        assert got is not None
        assert (got.arbitration_id, got.data, got.is_extended_id) == (0x307, frame.data, True)
        assert got.t_ns == 15  # stamped on receive
        assert b.recv(0.0) is None
        assert seen == [("rx", got)]
        assert (a.stats.tx, b.stats.rx) == (1, 1)
    finally:
        a.close()
        b.close()
    with pytest.raises(TransportError):
        a.send(frame)
    a.close()  # idempotent


def test_channels_are_isolated(channel: str) -> None:
    with CanBusTransport("virtual", channel + "-a") as a, CanBusTransport("virtual", channel + "-b") as b:
        a.send(CanFrame(0x100, b"\x01\x02\x03", False))
        assert b.recv(0.01) is None


def test_drain_reports_a_flood(channel: str) -> None:
    with CanBusTransport("virtual", channel) as a, CanBusTransport("virtual", channel) as b:
        for k in range(40):
            a.send(CanFrame(0x123, bytes([k]), False))
        frames, more = b.drain(16)
        assert len(frames) == 16 and more
        frames, more = b.drain(100)
        assert len(frames) == 24 and not more
        assert [f.data[0] for f in frames] == list(range(16, 40))


def test_registry_and_plugins(channel: str) -> None:
    assert {"can", "mcap"} <= set(transport_kinds())
    with pytest.raises(InvalidInputError, match="unknown transport"):
        open_transport("carrier-pigeon")

    @register_transport("loopback-test")
    class Loopback(Transport):
        def __init__(self, clock=None) -> None:
            super().__init__(clock)
            self.q: list[CanFrame] = []

        @property
        def name(self) -> str:
            return "loopback"

        def _send(self, frame: CanFrame) -> None:
            self.q.append(frame)

        def _recv(self, timeout_s: float) -> CanFrame | None:
            return self.q.pop(0) if self.q else None

    lb = open_transport("loopback-test", clock=ManualClock(3))
    lb.send(CanFrame(1, b"", False))
    got = lb.recv()
    assert got is not None and got.t_ns == 3 and lb.stats.rx == 1


def test_bad_interface_is_a_clear_error() -> None:
    with pytest.raises(TransportError, match="cannot open CAN interface"):
        CanBusTransport("no-such-interface-xyz", "can0")


def test_mcap_replayer_gates_on_logged_time(tmp_path) -> None:
    path = tmp_path / "frames.mcap"
    with McapRecorder(path) as rec:
        for k in range(5):
            rec.frame("rx", CanFrame(0x212, bytes([k] * 7), False, 100 * k))
        rec.frame("tx", CanFrame(0x100, b"\x00\x00\x00", False, 50))
    clock = ManualClock(0)
    tr = McapReplayTransport(path, clock=clock)
    assert tr.remaining == 5 and tr.is_virtual
    assert tr.recv().t_ns == 0  # logged time kept, not restamped
    assert tr.recv() is None  # next one is at 100 ns
    clock.set(250)
    frames, more = tr.drain(10)
    assert [f.t_ns for f in frames] == [100, 200] and not more
    tr.send(CanFrame(0x100, b"\x00", False, 1))
    assert len(tr.sent) == 1
    ungated = McapReplayTransport(path)
    assert len(ungated.drain(10)[0]) == 5
