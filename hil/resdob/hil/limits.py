"""One range check for the HIL configs' numbers: finite and inside its bounds, or a one-line error.

Every number that reaches a harness, emulator or fault config (from the CLI, a log's
stored config or a test) goes through :func:`check_range` in that config's
``__post_init__``, so ``inf``, ``nan`` and absurd magnitudes are refused in one place.
"""

from __future__ import annotations

import math

from resdob.core import InvalidInputError


def check_range(owner: str, name: str, value: float, lo: float, hi: float, unit: str = "") -> None:
    """Raise unless ``lo ≤ value ≤ hi`` and ``value`` is finite.

    Raises:
        InvalidInputError: ``"<owner>: <name> must be in [lo, hi]<unit>, got <value>"``.
    """
    try:
        ok = math.isfinite(value) and lo <= value <= hi
    except TypeError:
        ok = False
    if not ok:
        raise InvalidInputError(f"{owner}: {name} must be in [{lo:g}, {hi:g}]{unit}, got {value!r}")
