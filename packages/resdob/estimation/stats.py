"""What the disturbance observer saw: counters for logs and diagnostics."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ObserverStats"]


@dataclass(frozen=True)
class ObserverStats:
    """Counters of what the observer saw, for logs and diagnostics.

    Attributes:
        updates: Accepted updates (time moved forward).
        instants: Estimation instants ``iT`` processed.
        repeated: Updates with the same timestamp as the previous one (dropped).
        backwards: Updates whose timestamp went backwards.
        gaps: Updates after a gap longer than ``max_gap_s`` (observer restarted).
        faults: Updates that reported a fault (any environment).
        resets: Calls to :meth:`DisturbanceObserver.reset` plus internal restarts.
    """

    updates: int = 0
    instants: int = 0
    repeated: int = 0
    backwards: int = 0
    gaps: int = 0
    faults: int = 0
    resets: int = 0
