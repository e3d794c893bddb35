"""The harness's view of the car: the newest POSE, TWIST and IMU, kept in their own order and checked.

Telemetry is ordered by its own timestamps (the bus's, see
:mod:`resdob.hil.transport`) and 8-bit counters, never by when the harness
happened to read it, so a reordered or repeated frame can never overwrite a
newer one. A POSE further from the previous one than the car can move in the
time between them (``max_speed_mps · Δt + pose_jump_margin_m``) is implausible:
it is not used, and the harness e-stops on it.
"""

from __future__ import annotations

import math

import numpy as np

from resdob.core import FloatArray, TimeNs
from resdob.firmware_bridge import Decoded
from resdob.hil.harness.config import TELEMETRY, HarnessConfig

REJECT_OUT_OF_ORDER = "out_of_order"
REJECT_POSE_JUMP = "pose_jump"


class TelemetryTracker:
    """Newest accepted telemetry per message, with ordering and plausibility checks.

    Attributes:
        latest: Newest accepted frame per message name (all accepted messages, not only telemetry).
        gaps: Telemetry frames whose counter skipped ahead (frames lost on the way).
    """

    def __init__(self, config: HarnessConfig) -> None:
        self._max_speed = config.max_speed_mps
        self._margin = config.pose_jump_margin_m
        self._window = config.stale_timeout_ns
        self.latest: dict[str, Decoded] = {}
        self.gaps = 0
        self.last_jump: str | None = None

    def offer(self, dec: Decoded) -> str | None:
        """Take ``dec`` if it is newer and plausible; returns ``None`` or why it was refused."""
        prev = self.latest.get(dec.name)
        if prev is not None and dec.name in TELEMETRY:
            if dec.t_ns < prev.t_ns:
                return REJECT_OUT_OF_ORDER
            ahead = (int(dec["counter"]) - int(prev["counter"])) & 0xFF
            # a repeated or older counter within one staleness window is a reordered frame;
            # after longer than that the 8-bit counter may have wrapped and says nothing
            if (ahead == 0 or ahead >= 128) and dec.t_ns - prev.t_ns < self._window:
                return REJECT_OUT_OF_ORDER
            if ahead > 1:
                self.gaps += 1
            if dec.name == "POSE":
                dist = math.hypot(dec["x"] - prev["x"], dec["y"] - prev["y"])
                reach = self._max_speed * (dec.t_ns - prev.t_ns) / 1e9 + self._margin
                if dist > reach:
                    dt_ms = (dec.t_ns - prev.t_ns) / 1e6
                    self.last_jump = f"pose moved {dist:.3f} m in {dt_ms:.1f} ms (the car reaches {reach:.3f} m)"
                    return REJECT_POSE_JUMP
        self.latest[dec.name] = dec
        return None

    def complete(self) -> bool:
        """Whether every telemetry message has been received at least once."""
        return all(k in self.latest for k in TELEMETRY)

    def age_ns(self, t_ns: TimeNs) -> TimeNs | None:
        """Age at ``t_ns`` of the oldest of the newest POSE/TWIST/IMU (``None`` if one never came)."""
        if not self.complete():
            return None
        return t_ns - min(self.latest[k].t_ns for k in TELEMETRY)

    @property
    def pose_t_ns(self) -> TimeNs:
        """Time of the newest POSE (the measurement time of the state)."""
        return self.latest["POSE"].t_ns

    def state(self) -> FloatArray:
        """``[x, y, θ, v_x, v_y, ω]`` from the newest POSE, TWIST and IMU yaw rate."""
        p, tw, imu = self.latest["POSE"], self.latest["TWIST"], self.latest["IMU"]
        return np.array([p["x"], p["y"], p["theta"], tw["v_x"], tw["v_y"], imu["yaw_rate"]], dtype=np.float64)
