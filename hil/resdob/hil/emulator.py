"""An emulated F1/10 car on the far end of the bus: plant + VESC + the bridge firmware's own code.

The bridge is not imitated here: it is the firmware's C core
(``firmware_bridge/firmware/core``) loaded through
:mod:`resdob.firmware_bridge.firmware`. It obeys SERVO_CMD and ESTOP, watches
the motor commands, latches an e-stop (its own command watchdog included) and
sends CAR_HEARTBEAT, IMU, POSE and TWIST at the telemetry rate (50 Hz). Python
adds what is not the bridge: the VESC (SET_RPM, SET_CURRENT_BRAKE, its 1000 ms
timeout, STATUS and STATUS_5), the sensors feeding the firmware, the servo
turning the firmware's pulse into a steering angle, and the world behind it:
any :class:`resdob.core.Plant` in the nominal F1/10 control layout
``[c_v, tan δ]`` (the dynamics package's F110Plant with model error and wind
for real runs).

Two ways to run it: stepped (:meth:`CarEmulator.poll` and
:meth:`CarEmulator.advance_to` on a shared :class:`~resdob.core.ManualClock`,
deterministic, for tests and CI logs), or as a thread in real time
(:meth:`CarEmulator.start`). A :class:`FaultPlan` makes the bus and the
sensors misbehave on purpose.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from resdob.core import Clock, FloatArray, InvalidInputError, Plant, TimeNs, option, seconds_to_ns
from resdob.firmware_bridge import (
    ERPM_PER_MPS,
    HOST_TX,
    CanFrame,
    Codec,
    FrameRejected,
    servo_to_steering,
)
from resdob.firmware_bridge.firmware import BridgeConfig, BridgeFirmware
from resdob.hil.transport import Transport

MS = 1_000_000
SERVO_PULSE_MIN_NS = 1_000_000
"""A hobby servo's pulse for position 0 (1.0 ms); position 1 is 2.0 ms (the VESC servo output's range)."""
SERVO_PULSE_SPAN_NS = 1_000_000


def _windows(name: str, flat: tuple[float, ...]) -> tuple[tuple[int, int], ...]:
    if len(flat) % 2:
        raise InvalidInputError(f"FaultPlan.{name}: need start/end pairs in seconds, got {flat}")
    pairs = tuple((seconds_to_ns(flat[i]), seconds_to_ns(flat[i + 1])) for i in range(0, len(flat), 2))
    if any(not (0 <= a < b) for a, b in pairs):
        raise InvalidInputError(f"FaultPlan.{name}: each window needs 0 ≤ start < end, got {flat}")
    return pairs


@dataclass(frozen=True)
class EmulatorConfig:
    """Firmware rates and the emulated car's start."""

    telemetry_hz: float = option(50.0, help="Telemetry rate of STATUS/IMU/POSE/TWIST (Hz).")
    physics_dt_ms: float = option(2.0, help="Plant integration step (ms).")
    command_timeout_ms: float = option(1000.0, help="VESC timeout: motor off this long after the last command (ms).")
    watchdog_ms: float = option(
        1000.0, help="Bridge firmware watchdog: SERVO_CMD silence that centres the servo and latches the e-stop (ms)."
    )
    controller_id: int = option(0, help="VESC controller id of the drive motor.")
    battery_v: float = option(16.8, help="Reported input voltage (V).")
    x0: tuple[float, ...] = option(
        (-1.5, 0.0, -math.pi / 2, 0.0, 0.0, 0.0),
        help="Start state [x, y, theta, v_x, v_y, omega]: the west goal, facing south (counter-clockwise commute).",
    )

    def __post_init__(self) -> None:
        if not (1.0 <= self.telemetry_hz <= 1000.0):
            raise InvalidInputError(f"EmulatorConfig: telemetry_hz must be in [1, 1000], got {self.telemetry_hz}")
        if not (0.1 <= self.physics_dt_ms <= 20.0):
            raise InvalidInputError(f"EmulatorConfig: physics_dt_ms must be in [0.1, 20], got {self.physics_dt_ms}")
        if not self.command_timeout_ms > 0:
            raise InvalidInputError("EmulatorConfig: command_timeout_ms must be > 0")
        if len(self.x0) != 6 or not all(math.isfinite(v) for v in self.x0):
            raise InvalidInputError(f"EmulatorConfig: x0 must be 6 finite numbers, got {self.x0}")
        self.bridge_config()  # validates the firmware's share

    def bridge_config(self) -> BridgeConfig:
        """The bridge firmware's settings for this car."""
        return BridgeConfig(
            telemetry_hz=self.telemetry_hz,
            watchdog_ms=self.watchdog_ms,
            vesc_timeout_ms=self.command_timeout_ms,
            controller_id=self.controller_id,
        )


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject, each as windows of emulator time (flat start/end pairs, seconds)."""

    dropout_s: tuple[float, ...] = option((), help="Windows with no telemetry at all (pairs, s).")
    delay_s: tuple[float, ...] = option((), help="Windows whose telemetry is sent late (pairs, s).")
    delay_ms: float = option(0.0, help="How late telemetry is sent inside delay windows (ms).")
    wrong_dlc_s: tuple[float, ...] = option((), help="Windows where POSE goes out one byte short (pairs, s).")
    unknown_id_s: tuple[float, ...] = option((), help="Windows with an extra frame on an unknown id each tick.")
    nan_yaw_s: tuple[float, ...] = option((), help="Windows where the IMU reports a NaN yaw rate (pairs, s).")
    flood_at_s: float = option(-1.0, help="Time of a burst of junk frames (s; < 0 for none).")
    flood_frames: int = option(5000, help="Frames in the burst.")
    estop_at_s: float = option(-1.0, help="Time the car's own e-stop button is pressed (s; < 0 for none).")

    def __post_init__(self) -> None:
        for name in ("dropout_s", "delay_s", "wrong_dlc_s", "unknown_id_s", "nan_yaw_s"):
            _windows(name, getattr(self, name))
        if self.delay_ms < 0 or self.flood_frames < 0:
            raise InvalidInputError("FaultPlan: delay_ms and flood_frames must be ≥ 0")

    def active(self, name: str, t_ns: TimeNs) -> bool:
        """Whether window list ``name`` covers ``t_ns``."""
        return any(a <= t_ns < b for a, b in _windows(name, getattr(self, name)))


@dataclass
class EmulatorStats:
    """What the emulated car saw and did: bus counts, VESC commands, faults, the firmware's counters."""

    commands: int = 0
    rejected: int = 0
    telemetry_sent: int = 0
    timeouts: int = 0
    estops: int = 0
    brake_frames: int = 0
    rpm_frames: int = 0
    faults_injected: dict[str, int] = field(default_factory=dict)
    firmware: dict[str, int] = field(default_factory=dict)


class CarEmulator:
    """The emulated car. Send and receive through ``transport``; the world is ``plant``.

    The bridge is the firmware's own C core (:class:`~resdob.firmware_bridge.firmware.BridgeFirmware`):
    every frame on the bus goes to it, its servo pulse steers the plant, its
    e-stop relay output gates the motor and its telemetry frames are what the
    harness receives. Around it, in Python: the VESC (motor commands, its 1000 ms
    timeout, STATUS/STATUS_5), the sensors (the plant's state as the localisation
    and IMU would report it) and the fault injection (what a bus or sensor fault
    does to the frames on the wire).

    Args:
        transport: Its end of the bus (its own python-can bus on the shared channel).
        plant: The world, ``u = [c_v, tan δ]``.
        clock: Time source (a shared ManualClock when stepped).
        config: Rates and start state.
        faults: Faults to inject.

    Raises:
        FirmwareUnavailable: The firmware's host library is missing and cannot be built.
    """

    name = "emulator"

    def __init__(
        self,
        transport: Transport,
        plant: Plant,
        clock: Clock,
        config: EmulatorConfig | None = None,
        faults: FaultPlan | None = None,
    ) -> None:
        self.transport = transport
        self.plant = plant
        self.clock = clock
        self.config = config or EmulatorConfig()
        self.faults = faults or FaultPlan()
        self.codec = Codec(controller_id=self.config.controller_id, accept=HOST_TX)
        self._stats = EmulatorStats()
        self._t0 = clock.now_ns()
        self._t = self._t0
        self.firmware = BridgeFirmware(self.config.bridge_config(), self._t0)
        self.plant.reset(np.asarray(self.config.x0, dtype=np.float64), self._t0)
        self._period = seconds_to_ns(1.0 / self.config.telemetry_hz)
        self._dt = max(1, round(self.config.physics_dt_ms * MS))
        self._vesc_timeout = round(self.config.command_timeout_ms * MS)
        self._position_lsb = float(self.codec.message("SERVO_CMD").get_signal_by_name("position").scale)
        self._estop_id = self.codec.bus_id("ESTOP")
        self._pose_id = self.codec.bus_id("POSE")
        self._speed_cmd = 0.0
        self._braking = False
        self._last_motor_cmd: TimeNs | None = None
        self._estop_pressed = False
        self._flooded = False
        self._tach = 0.0
        self._prev_vx = float(self.config.x0[3])
        self._delayed: deque[tuple[TimeNs, CanFrame]] = deque()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.error: BaseException | None = None
        self.lock = threading.Lock()

    # --- what the bus and the world see -----------------------------------------------------
    @property
    def mode(self) -> str:
        """The firmware's CAR_HEARTBEAT mode: ``idle``, ``driving``, ``timeout`` or ``estop``.

        ``timeout`` is the VESC's motor timeout (mirrored by the bridge) or the
        bridge's own command watchdog, which also latches the e-stop.
        """
        return self.firmware.mode(self._t)

    @property
    def stats(self) -> EmulatorStats:
        """What the car saw and did (the firmware's counters refreshed on each read)."""
        fw = self.firmware.stats()
        self._stats.estops = fw["estop_latches"]
        self._stats.firmware = fw
        return self._stats

    @property
    def state(self) -> FloatArray:
        """The plant's true state (the harness only sees telemetry)."""
        with self.lock:
            return np.asarray(self.plant.state, dtype=np.float64).copy()

    @property
    def estopped(self) -> bool:
        """Whether the firmware's e-stop is latched."""
        return self.firmware.estopped

    @property
    def servo_position(self) -> float:
        """The servo's position (0–1) for the firmware's pulse: 1.0–2.0 ms, resolved in protocol LSBs."""
        counts = (self.firmware.servo_pulse_ns - SERVO_PULSE_MIN_NS) * 10_000 // SERVO_PULSE_SPAN_NS
        return counts * self._position_lsb

    def _rel(self, t_ns: TimeNs) -> TimeNs:
        return t_ns - self._t0

    def poll(self) -> int:
        """Hand every frame waiting on the bus to the firmware and the VESC; returns how many the firmware accepted."""
        accepted = 0
        while True:
            frame = self.transport.recv(0.0)
            if frame is None:
                return accepted
            if self.firmware.receive(frame) is not None:
                self._stats.rejected += 1
                continue
            accepted += 1
            self._stats.commands += 1
            self._vesc_receive(frame)

    def _vesc_receive(self, frame: CanFrame) -> None:
        """The VESC on the same bus: it obeys its own two commands and ignores the rest."""
        if not frame.is_extended_id:
            return
        try:
            dec = self.codec.decode(frame)
        except FrameRejected:
            return
        if dec.name == "VESC_SET_RPM":
            self._stats.rpm_frames += 1
            self._speed_cmd = dec["erpm"] / ERPM_PER_MPS
            self._braking = False
            self._last_motor_cmd = frame.t_ns
        elif dec.name == "VESC_SET_CURRENT_BRAKE":
            self._stats.brake_frames += 1
            self._speed_cmd = 0.0
            self._braking = True
            self._last_motor_cmd = frame.t_ns

    def _motor_driving(self) -> bool:
        """VESC within its timeout, not braking, and the bridge's e-stop relay closed."""
        vesc_on = self._last_motor_cmd is not None and self._t - self._last_motor_cmd <= self._vesc_timeout
        return vesc_on and not self._braking and self.firmware.motor_enabled

    def _control(self) -> FloatArray:
        tan_d = math.tan(servo_to_steering(self.servo_position))
        return np.array([self._speed_cmd if self._motor_driving() else 0.0, tan_d])

    def advance_to(self, t_ns: TimeNs) -> None:
        """Integrate the plant up to ``t_ns``, running the firmware's main loop at every physics step."""
        while self._t < t_ns:
            self._tick(self._t)
            dt = min(self._dt, t_ns - self._t, max(1, self.firmware.next_telemetry_ns - self._t))
            before = self.mode
            with self.lock:
                self.plant.step(self._control(), dt)
            self._t += dt
            if before == "driving" and self.mode == "timeout":
                self._stats.timeouts += 1
            self._release_delayed(self._t)
        self._tick(self._t)
        self._release_delayed(self._t)

    def _release_delayed(self, t_ns: TimeNs) -> None:
        while self._delayed and self._delayed[0][0] <= t_ns:
            _, frame = self._delayed.popleft()
            self.transport.send(frame.with_time(t_ns))

    def _inject(self, what: str) -> None:
        self._stats.faults_injected[what] = self._stats.faults_injected.get(what, 0) + 1

    def _tick(self, t_ns: TimeNs) -> None:
        """One pass of the firmware's main loop at ``t_ns``, with the sensors and faults around it."""
        rel = self._rel(t_ns)
        f = self.faults
        fw = self.firmware
        if f.estop_at_s >= 0 and rel >= seconds_to_ns(f.estop_at_s) and not self._estop_pressed:
            self._estop_pressed = True
            self._inject("estop")
            fw.set_estop_button(t_ns, True)
        due = fw.next_telemetry_ns <= t_ns
        vesc: list[CanFrame] = []
        if due:
            self._send_now(fw.transmit(t_ns))  # an e-stop announced before this tick's telemetry
            if f.flood_at_s >= 0 and rel >= seconds_to_ns(f.flood_at_s) and not self._flooded:
                self._flooded = True
                self._inject("flood")
                for k in range(f.flood_frames):
                    self.transport.send(CanFrame(0x7F0, bytes([k & 0xFF]), False, t_ns))
            vesc = self._sample(t_ns, dropped=f.active("dropout_s", rel))
        fw.tick(t_ns)
        out = fw.transmit(t_ns)
        self._send_now([fr for fr in out if fr.arbitration_id == self._estop_id])
        if due:
            self._send_telemetry(t_ns, vesc + [fr for fr in out if fr.arbitration_id != self._estop_id])

    def _send_now(self, frames: list[CanFrame]) -> None:
        for fr in frames:
            self.transport.send(fr)

    def _send_telemetry(self, t_ns: TimeNs, frames: list[CanFrame]) -> None:
        rel = self._rel(t_ns)
        f = self.faults
        if f.active("dropout_s", rel):
            self._inject("dropout")
            return
        if f.active("wrong_dlc_s", rel):
            self._inject("wrong_dlc")
            frames = [
                CanFrame(fr.arbitration_id, fr.data[:-1], False, t_ns) if fr.arbitration_id == self._pose_id else fr
                for fr in frames
            ]
        if f.active("unknown_id_s", rel):
            self._inject("unknown_id")
            frames.append(CanFrame(0x5A5, bytes(8), False, t_ns))
        if f.active("delay_s", rel) and f.delay_ms > 0:
            self._inject("delay")
            due = t_ns + round(f.delay_ms * MS)
            self._delayed.extend((due, fr) for fr in frames)
            return
        self._send_now(frames)
        self._stats.telemetry_sent += 1

    def _sample(self, t_ns: TimeNs, *, dropped: bool) -> list[CanFrame]:
        """Hand the sensors' samples to the firmware; returns the VESC's own STATUS frames."""
        x = np.asarray(self.plant.state, dtype=np.float64)
        px, py, th, vx, vy, om = (float(v) for v in x)
        nan_yaw = self.faults.active("nan_yaw_s", self._rel(t_ns))
        if nan_yaw and not dropped:
            self._inject("nan_yaw")
        period_s = self._period / 1e9
        accel = (vx - self._prev_vx) / period_s
        self._prev_vx = vx
        fw = self.firmware
        fw.set_pose(t_ns, px, py, math.atan2(math.sin(th), math.cos(th)))
        fw.set_twist(t_ns, vx, vy, om)
        fw.set_imu(t_ns, math.nan if nan_yaw else om, accel)
        c = self.codec
        erpm = round(ERPM_PER_MPS * vx)
        self._tach += erpm * period_s / 60.0 * 3.0  # 3 tachometer counts per electrical revolution (VESC)
        duty = max(-1.0, min(1.0, vx / 20.0))
        driving = self.mode == "driving"
        current = max(-3276.8, min(3276.7, 2.0 * (self._speed_cmd - vx) if driving else 0.0))
        return [
            c.encode("VESC_STATUS", {"erpm": erpm, "current": current, "duty": duty}, t_ns),
            c.encode(
                "VESC_STATUS_5", {"tachometer": round(self._tach), "v_in": self.config.battery_v, "reserved": 0}, t_ns
            ),
        ]

    # --- real-time thread ---------------------------------------------------------------
    def start(self) -> None:
        """Run in a daemon thread, in real time on ``clock`` (a monotonic clock)."""
        if self._thread is not None:
            raise InvalidInputError("CarEmulator: already started")
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="car-emulator", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                self.poll()
                now = self.clock.now_ns()
                self.advance_to(now)
                wake = min(self.firmware.next_telemetry_ns, now + self._dt)
                delay = (wake - self.clock.now_ns()) / 1e9
                if delay > 0:
                    time.sleep(min(delay, 0.002))
        except BaseException as err:  # surfaced by stop()
            self.error = err

    def stop(self) -> None:
        """Stop the thread and re-raise anything it died of."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5.0)
            self._thread = None
        if self.error is not None:
            err, self.error = self.error, None
            raise err
