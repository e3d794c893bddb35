"""The disturbance observer's settings, one frozen config dataclass (built into an observer by ``from_config``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from resdob.core import FloatArray, InvalidInputError, option, seconds_to_ns
from resdob.estimation.bound import channel_gains, channel_mask

__all__ = ["BackwardsPolicy", "ObserverConfig", "RepeatPolicy"]

BackwardsPolicy = Literal["reset", "raise"]
RepeatPolicy = Literal["hold", "raise"]


@dataclass(frozen=True)
class ObserverConfig:
    """Settings of :class:`DisturbanceObserver` (everything but the model and the parts)."""

    a: float = option(1.0, help="Predictor gain a (1/s) for every channel without its own gain.")
    T: float = option(0.01, help="Estimation period T (s); may be shorter than the update period.")
    channel_gains: tuple[float, ...] = option((), help="Per-channel gains a_j (1/s); empty = a everywhere.")
    exact_channels: tuple[int, ...] = option((), help="State indices that carry no disturbance (d_hat = 0 there).")
    on_backwards: BackwardsPolicy = option("reset", help="Timestamp going backwards: reset (and report) or raise.")
    on_repeat: RepeatPolicy = option("hold", help="Repeated timestamp: hold the estimate (sample dropped) or raise.")
    max_gap_s: float = option(1.0, help="A gap between updates longer than this (s) resets the observer.")

    def __post_init__(self) -> None:
        for name in ("a", "T", "max_gap_s"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value > 0)
            ):
                raise InvalidInputError(f"ObserverConfig: {name} must be a finite number > 0, got {value!r}")
        if seconds_to_ns(self.T) < 1:
            raise InvalidInputError(f"ObserverConfig: T={self.T} s is below 1 ns")
        if any(not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0) for v in self.channel_gains):
            raise InvalidInputError(f"ObserverConfig: channel_gains must be finite and > 0, got {self.channel_gains}")
        if any(isinstance(i, bool) or not isinstance(i, int) or i < 0 for i in self.exact_channels):
            raise InvalidInputError(
                f"ObserverConfig: exact_channels must be state indices ≥ 0, got {self.exact_channels}"
            )
        if self.on_backwards not in ("reset", "raise"):
            raise InvalidInputError(
                f"ObserverConfig: on_backwards must be 'reset' or 'raise', got {self.on_backwards!r}"
            )
        if self.on_repeat not in ("hold", "raise"):
            raise InvalidInputError(f"ObserverConfig: on_repeat must be 'hold' or 'raise', got {self.on_repeat!r}")

    def gains_for(self, n: int) -> FloatArray:
        """The per-channel gains for an ``n``-state model."""
        return channel_gains(self.channel_gains if self.channel_gains else self.a, n, owner="ObserverConfig")

    def mask_for(self, n: int) -> np.ndarray:
        """The channel mask (True = estimated) for an ``n``-state model."""
        if any(i >= n for i in self.exact_channels):
            raise InvalidInputError(f"ObserverConfig: exact_channels {self.exact_channels} out of range for n={n}")
        mask = np.ones(n, dtype=bool)
        mask[list(self.exact_channels)] = False
        return channel_mask(mask, n, owner="ObserverConfig")
