"""The car-side bridge firmware's own C core, run on the host through ctypes.

The C sources live beside this package in ``firmware_bridge/firmware/core``
(docs/HIL.md, "Bridge firmware"); ``make firmware`` builds them into the shared
library ``firmware_bridge/firmware/build/host/libresdob_bridge.so``. The emulator
(:mod:`resdob.hil.emulator`) runs its car side on this class, so the harness,
the tests and the CI logs exercise the firmware's code, not a Python copy of it.

Finding the library: ``$RESDOB_BRIDGE_LIB`` when set (it must exist), else the
checkout's build, which is (re)built with ``make`` on first use when it is
missing or older than the sources. Without a checkout or a C compiler,
:class:`FirmwareUnavailable` says what to do.
"""

from __future__ import annotations

import ctypes
import functools
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from resdob.core import InvalidInputError, ResdobError, TimeNs, option
from resdob.firmware_bridge.codec import CAR_MODES, ESTOP_REASONS, CanFrame

FIRMWARE_DIR: Final = Path(__file__).resolve().parents[2] / "firmware"
"""The firmware tree of a checkout (absent from a wheel)."""

LIBRARY_ENV: Final = "RESDOB_BRIDGE_LIB"
LIBRARY_NAME: Final = "libresdob_bridge.so"
_FLAG_EXTENDED: Final = 0x01
_FLAG_REMOTE: Final = 0x02
_MODES: Final = {v: k for k, v in CAR_MODES.items()}
_REASONS: Final = {v: k for k, v in ESTOP_REASONS.items()}
MS: Final = 1_000_000


class FirmwareUnavailable(ResdobError):
    """The bridge firmware's host library cannot be found or built."""


class _Frame(ctypes.Structure):
    _fields_ = [
        ("id", ctypes.c_uint32),
        ("dlc", ctypes.c_uint8),
        ("flags", ctypes.c_uint8),
        ("data", ctypes.c_uint8 * 8),
    ]


class _Config(ctypes.Structure):
    _fields_ = [
        ("telemetry_period_ns", ctypes.c_int64),
        ("watchdog_ns", ctypes.c_int64),
        ("vesc_timeout_ns", ctypes.c_int64),
        ("sensor_timeout_ns", ctypes.c_int64),
        ("controller_id", ctypes.c_uint8),
    ]


_P = ctypes.c_void_p
_I64 = ctypes.c_int64
_SIGNATURES: Final = {
    "bridge_sizeof": ([], ctypes.c_size_t),
    "bridge_init": ([_P, ctypes.POINTER(_Config), _I64], ctypes.c_int),
    "bridge_on_frame": ([_P, ctypes.POINTER(_Frame), _I64], ctypes.c_int),
    "bridge_tick": ([_P, _I64], None),
    "bridge_pop_tx": ([_P, ctypes.POINTER(_Frame)], ctypes.c_bool),
    "bridge_set_pose": ([_P, _I64, ctypes.c_double, ctypes.c_double, ctypes.c_double], None),
    "bridge_set_twist": ([_P, _I64, ctypes.c_double, ctypes.c_double, ctypes.c_double], None),
    "bridge_set_imu": ([_P, _I64, ctypes.c_float, ctypes.c_double], None),
    "bridge_set_estop_button": ([_P, _I64, ctypes.c_bool], None),
    "bridge_uart_byte": ([_P, _I64, ctypes.c_uint8], None),
    "bridge_servo_pulse_ns": ([_P], ctypes.c_uint32),
    "bridge_motor_enabled": ([_P], ctypes.c_bool),
    "bridge_estop_latched": ([_P], ctypes.c_bool),
    "bridge_estop_reason": ([_P], ctypes.c_uint8),
    "bridge_mode": ([_P, _I64], ctypes.c_uint8),
    "bridge_next_telemetry_ns": ([_P], _I64),
    "bridge_stat": ([_P, ctypes.c_int], ctypes.c_uint32),
    "bridge_stat_count": ([], ctypes.c_int),
    "bridge_stat_name": ([ctypes.c_int], ctypes.c_char_p),
    "bridge_rx_name": ([ctypes.c_int], ctypes.c_char_p),
    "bridge_steering_to_pulse_ns": ([ctypes.c_double], ctypes.c_uint32),
    "bridge_position_raw_to_pulse_ns": ([ctypes.c_uint16], ctypes.c_uint32),
    "bridge_crc8": ([ctypes.c_char_p, ctypes.c_size_t], ctypes.c_uint8),
}


def library_path() -> Path:
    """Where the host library is (or will be built)."""
    env = os.environ.get(LIBRARY_ENV)
    if env:
        return Path(env)
    return FIRMWARE_DIR / "build" / "host" / LIBRARY_NAME


def _stale(lib: Path) -> bool:
    if not lib.is_file():
        return True
    built = lib.stat().st_mtime_ns
    return any(src.stat().st_mtime_ns > built for src in (FIRMWARE_DIR / "core").glob("*.[ch]"))


def _build() -> None:
    make = shutil.which("make")
    cc = shutil.which(os.environ.get("CC", "cc"))
    if not (FIRMWARE_DIR / "Makefile").is_file() or make is None or cc is None:
        raise FirmwareUnavailable(
            f"bridge firmware library {library_path()} is missing and cannot be built here "
            f"(needs the checkout's firmware_bridge/firmware, make and a C compiler): run `make firmware` "
            f"in a checkout, or set {LIBRARY_ENV} to a built {LIBRARY_NAME}"
        )
    proc = subprocess.run([make, "-s", "-C", str(FIRMWARE_DIR), "host"], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        raise FirmwareUnavailable(
            f"building the bridge firmware library failed (`make -C {FIRMWARE_DIR} host`): {last}"
        )


@functools.cache
def load_library() -> ctypes.CDLL:
    """The firmware's host library, built first when a checkout's copy is missing or stale."""
    lib_path = library_path()
    if os.environ.get(LIBRARY_ENV):
        if not lib_path.is_file():
            raise FirmwareUnavailable(f"{LIBRARY_ENV}={lib_path}: no such file (build it with `make firmware`)")
    elif _stale(lib_path):
        _build()
    try:
        lib = ctypes.CDLL(str(lib_path))
    except OSError as err:
        raise FirmwareUnavailable(f"cannot load the bridge firmware library {lib_path}: {err}") from err
    for name, (args, res) in _SIGNATURES.items():
        fn = getattr(lib, name)
        fn.argtypes = args
        fn.restype = res
    return lib


@dataclass(frozen=True)
class BridgeConfig:
    """The bridge firmware's build-time settings (``bridge_config_t``)."""

    telemetry_hz: float = option(50.0, help="Rate of CAR_HEARTBEAT, IMU, POSE and TWIST (Hz).")
    watchdog_ms: float = option(
        1000.0, help="SERVO_CMD silence after which the servo centres and the e-stop latches (ms)."
    )
    vesc_timeout_ms: float = option(1000.0, help="The VESC's motor timeout, mirrored in the heartbeat mode (ms).")
    sensor_timeout_ms: float = option(50.0, help="Oldest pose/twist/IMU sample the bridge still sends (ms).")
    controller_id: int = option(0, help="VESC controller id whose motor commands the bridge watches.")

    def __post_init__(self) -> None:
        if not (1.0 <= self.telemetry_hz <= 1000.0):
            raise InvalidInputError(f"BridgeConfig: telemetry_hz must be in [1, 1000], got {self.telemetry_hz}")
        if not (1.0 <= self.watchdog_ms <= 10_000.0):
            raise InvalidInputError(f"BridgeConfig: watchdog_ms must be in [1, 10000], got {self.watchdog_ms}")
        if not (self.vesc_timeout_ms > 0 and self.sensor_timeout_ms > 0):
            raise InvalidInputError("BridgeConfig: vesc_timeout_ms and sensor_timeout_ms must be > 0")
        if not (0 <= int(self.controller_id) <= 0xFF):
            raise InvalidInputError(f"BridgeConfig: controller_id must be 0..255, got {self.controller_id}")

    def to_c(self) -> _Config:
        """The C struct."""
        return _Config(
            round(1e9 / self.telemetry_hz),
            round(self.watchdog_ms * MS),
            round(self.vesc_timeout_ms * MS),
            round(self.sensor_timeout_ms * MS),
            int(self.controller_id),
        )


class BridgeFirmware:
    """One instance of the bridge firmware core, driven with an injected clock.

    Every call takes the time it happens at (integer ns), the way the board's
    main loop passes its clock; nothing here reads wall time.

    Args:
        config: The firmware's settings.
        now_ns: Boot time.
    """

    def __init__(self, config: BridgeConfig | None = None, now_ns: TimeNs = 0) -> None:
        self.config = config or BridgeConfig()
        self._lib = load_library()
        self._mem = ctypes.create_string_buffer(int(self._lib.bridge_sizeof()))
        self._b = ctypes.cast(self._mem, ctypes.c_void_p)
        if self._lib.bridge_init(self._b, ctypes.byref(self.config.to_c()), int(now_ns)) != 0:
            raise InvalidInputError(f"bridge_init refused {self.config}")
        self._stat_names = [self._lib.bridge_stat_name(i).decode() for i in range(int(self._lib.bridge_stat_count()))]
        self._out = _Frame()

    # --- bus ---------------------------------------------------------------------------
    def receive(self, frame: CanFrame, now_ns: TimeNs | None = None) -> str | None:
        """Hand a received frame to the firmware; ``None`` if accepted, else the reject reason."""
        f = _Frame()
        f.id = frame.arbitration_id
        f.dlc = frame.dlc
        f.flags = (_FLAG_EXTENDED if frame.is_extended_id else 0) | (_FLAG_REMOTE if frame.is_remote_frame else 0)
        for i, byte in enumerate(frame.data):
            f.data[i] = byte
        r = int(self._lib.bridge_on_frame(self._b, ctypes.byref(f), int(frame.t_ns if now_ns is None else now_ns)))
        return None if r == 0 else self._lib.bridge_rx_name(r).decode()

    def tick(self, now_ns: TimeNs) -> None:
        """One pass of the main loop: the command watchdog and the telemetry schedule."""
        self._lib.bridge_tick(self._b, int(now_ns))

    def transmit(self, t_ns: TimeNs) -> list[CanFrame]:
        """Every frame the firmware queued, stamped ``t_ns``, in order."""
        out: list[CanFrame] = []
        f = self._out
        while self._lib.bridge_pop_tx(self._b, ctypes.byref(f)):
            out.append(CanFrame(int(f.id), bytes(f.data[: f.dlc]), bool(f.flags & _FLAG_EXTENDED), int(t_ns)))
        return out

    # --- inputs ------------------------------------------------------------------------
    def set_pose(self, now_ns: TimeNs, x: float, y: float, theta: float) -> None:
        """A localisation sample, world frame (m, m, rad)."""
        self._lib.bridge_set_pose(self._b, int(now_ns), x, y, theta)

    def set_twist(self, now_ns: TimeNs, v_x: float, v_y: float, omega: float) -> None:
        """A body-frame twist sample (m/s, m/s, rad/s)."""
        self._lib.bridge_set_twist(self._b, int(now_ns), v_x, v_y, omega)

    def set_imu(self, now_ns: TimeNs, yaw_rate: float, accel_x: float) -> None:
        """An IMU sample (rad/s as float32, m/s²); NaN is how a faulty IMU reports."""
        self._lib.bridge_set_imu(self._b, int(now_ns), yaw_rate, accel_x)

    def set_estop_button(self, now_ns: TimeNs, pressed: bool) -> None:
        """The car's own e-stop button input."""
        self._lib.bridge_set_estop_button(self._b, int(now_ns), bool(pressed))

    def uart(self, now_ns: TimeNs, data: bytes) -> None:
        """Bytes from the localisation link, as the UART receives them."""
        for byte in data:
            self._lib.bridge_uart_byte(self._b, int(now_ns), byte)

    # --- outputs -----------------------------------------------------------------------
    @property
    def servo_pulse_ns(self) -> int:
        """The servo PWM pulse width now (ns; 1–2 ms)."""
        return int(self._lib.bridge_servo_pulse_ns(self._b))

    @property
    def motor_enabled(self) -> bool:
        """The e-stop relay output: False while the e-stop is latched."""
        return bool(self._lib.bridge_motor_enabled(self._b))

    @property
    def estopped(self) -> bool:
        """Whether the e-stop is latched."""
        return bool(self._lib.bridge_estop_latched(self._b))

    @property
    def estop_reason(self) -> str:
        """Why it latched (an ESTOP reason name; ``none`` when not latched)."""
        return _REASONS.get(int(self._lib.bridge_estop_reason(self._b)), "unknown")

    def mode(self, now_ns: TimeNs) -> str:
        """The CAR_HEARTBEAT mode at ``now_ns``: idle, driving, timeout or estop."""
        return _MODES[int(self._lib.bridge_mode(self._b, int(now_ns)))]

    @property
    def next_telemetry_ns(self) -> TimeNs:
        """When the next telemetry set falls due."""
        return int(self._lib.bridge_next_telemetry_ns(self._b))

    def stats(self) -> dict[str, int]:
        """The firmware's counters by name."""
        return {name: int(self._lib.bridge_stat(self._b, i)) for i, name in enumerate(self._stat_names)}


def steering_to_pulse_ns(steer_rad: float) -> int:
    """The firmware's F1TENTH mapping from steering angle to servo pulse (ns)."""
    return int(load_library().bridge_steering_to_pulse_ns(steer_rad))


def position_raw_to_pulse_ns(raw: int) -> int:
    """The firmware's pulse for a SERVO_CMD position in raw counts (clamped)."""
    return int(load_library().bridge_position_raw_to_pulse_ns(raw))


def crc8(data: bytes) -> int:
    """The localisation link's CRC-8 (polynomial 0x07), from the firmware."""
    return int(load_library().bridge_crc8(data, len(data)))
