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
        assert got.t_ns == 5  # the bus time: when the sender put it on the bus, not when it was read
        assert b.recv(0.0) is None
        assert seen == [("rx", got)]
        assert (a.stats.tx, b.stats.rx) == (1, 1)
    finally:
        a.close()
        b.close()
    with pytest.raises(TransportError):
        a.send(frame)
    a.close()  # idempotent


def test_a_bus_time_from_the_future_reads_as_now(channel: str) -> None:
    """A skewed or spoofed timestamp must not make a frame look fresher than the moment it is read."""
    with (
        CanBusTransport("virtual", channel, clock=ManualClock(500)) as a,
        CanBusTransport("virtual", channel, clock=ManualClock(80)) as b,
    ):
        a.send(CanFrame(0x123, b"\x01", False))
        got = b.recv(0.1)
        assert got is not None and got.t_ns == 80


def test_out_of_range_ids_from_the_driver_are_counted_not_raised(channel: str) -> None:
    import can

    raw = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        with CanBusTransport("virtual", channel, clock=ManualClock(0)) as b:
            raw.send(can.Message(arbitration_id=0x900, is_extended_id=False, data=b"\x01", timestamp=0.0))
            raw.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x02", timestamp=0.0))
            got = b.recv(0.1)
            assert got is not None and got.arbitration_id == 0x123  # the bad one skipped, the next delivered
            assert b.stats.rx_invalid == 1 and b.stats.rx == 1
    finally:
        raw.shutdown()


def test_drain_newest_keeps_the_newest_and_every_estop(channel: str) -> None:
    with CanBusTransport("virtual", channel) as a, CanBusTransport("virtual", channel) as b:
        for k in range(40):
            a.send(CanFrame(0x10 if k == 3 else 0x123, bytes([k]), False))
        seen: list[int] = []
        b.taps.append(lambda d, f: seen.append(f.data[0]))
        frames, dropped, more = b.drain_newest(16, keep_id=0x10)
        # 32 read (twice the bound), the 16 oldest dropped unread except the e-stop frame
        assert [f.data[0] for f in frames] == [3, *range(16, 32)]
        assert dropped == 15 and more and b.stats.rx_dropped == 15
        assert seen == [f.data[0] for f in frames]  # only what was kept is tapped (logged)
        frames, dropped, more = b.drain_newest(16)
        assert [f.data[0] for f in frames] == list(range(32, 40)) and dropped == 0 and not more


def test_a_transport_must_declare_whether_it_is_virtual() -> None:
    class Forgetful(Transport):
        @property
        def name(self) -> str:
            return "forgetful"

        def _send(self, frame: CanFrame) -> None:
            pass

        def _recv(self, timeout_s: float) -> CanFrame | None:
            return None

    with pytest.raises(TypeError, match="is_virtual"):
        Forgetful()  # type: ignore[abstract]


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
        is_virtual = True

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
