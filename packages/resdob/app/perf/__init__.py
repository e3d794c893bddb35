"""``resdob perf``: micro/macro benchmarks, one suite per module in this package.

A suite is a module here (its module name is the suite name) that defines
``DESCRIPTION`` and ``run(quick: bool) -> list[Measurement]``. Suites are
discovered by name and imported only when run, so adding a benchmark never
means editing a shared list and listing them imports nothing heavy. Performance targets live here, as
``Measurement.target`` — never in unit tests.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from types import ModuleType
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class Measurement:
    """One benchmark figure with its noise.

    Attributes:
        suite: Suite name.
        name: What was measured, e.g. "PointNominal f+g, batch 4096".
        unit: Unit of ``median``/``p10``/``p90`` (e.g. "us", "steps/s").
        median: Median over repeats.
        p10: 10th percentile over repeats.
        p90: 90th percentile over repeats.
        repeats: Number of repeats the percentiles are over.
        target: Target value in ``unit`` (None when there is none).
        higher_is_better: Direction of ``target``.
        note: Free text (problem size, solver settings).
    """

    suite: str
    name: str
    unit: str
    median: float
    p10: float
    p90: float
    repeats: int
    target: float | None = None
    higher_is_better: bool = False
    note: str = ""

    @property
    def meets_target(self) -> bool | None:
        """Whether the median meets the target; None when there is no target."""
        if self.target is None:
            return None
        return self.median >= self.target if self.higher_is_better else self.median <= self.target

    @classmethod
    def from_samples(
        cls,
        samples: Sequence[float] | np.ndarray,
        *,
        suite: str,
        name: str,
        unit: str,
        target: float | None = None,
        higher_is_better: bool = False,
        note: str = "",
    ) -> Measurement:
        """Median and p10/p90 of ``samples`` (one value per repeat)."""
        arr = np.asarray(samples, dtype=float)
        return cls(
            suite=suite,
            name=name,
            unit=unit,
            median=float(np.median(arr)),
            p10=float(np.percentile(arr, 10)),
            p90=float(np.percentile(arr, 90)),
            repeats=len(arr),
            target=target,
            higher_is_better=higher_is_better,
            note=note,
        )

    def to_dict(self) -> dict[str, object]:
        """JSON-ready dict, with ``meets_target``."""
        return {**asdict(self), "meets_target": self.meets_target}


Clock = Literal["wall", "cpu"]
"""``"wall"``: ``perf_counter``. ``"cpu"``: this process's CPU time, which other
jobs on a shared machine barely move (units get a `` CPU`` / ``CPU-s`` suffix)."""

_CLOCKS: dict[str, Callable[[], float]] = {"wall": time.perf_counter, "cpu": time.process_time}


def time_per_call(
    fn: Callable[[], object],
    *,
    suite: str,
    name: str,
    repeats: int = 15,
    min_time_s: float = 0.02,
    unit: str = "us",
    target: float | None = None,
    note: str = "",
    clock: Clock = "wall",
    number: int | None = None,
) -> Measurement:
    """Time ``fn`` per call: each repeat runs it ``number`` times (by default, enough
    times to last ``min_time_s``).

    Reports microseconds per call (``unit="us"``) or calls per second
    (``unit="calls/s"``), on the wall clock or in process CPU time.
    """
    now = _CLOCKS[clock]
    fn()  # warm-up (caches, lazy imports, solver setup)
    if number is None:
        number = 1
        while True:
            t0 = now()
            for _ in range(number):
                fn()
            if now() - t0 >= min_time_s or number >= 1 << 20:
                break
            number *= 2
    samples = []
    for _ in range(repeats):
        t0 = now()
        for _ in range(number):
            fn()
        samples.append(max(now() - t0, 1e-12) / number)
    arr = np.asarray(samples)
    if unit == "us":
        arr = arr * 1e6
        higher = False
    elif unit.endswith("/s"):
        arr = 1.0 / arr
        higher = True
    else:
        raise ValueError(f"unsupported unit {unit!r}")
    suffix = "" if clock == "wall" else (" CPU" if unit == "us" else "")
    unit = unit if clock == "wall" or unit == "us" else unit.replace("/s", "/CPU-s")
    return Measurement.from_samples(
        arr, suite=suite, name=name, unit=unit + suffix, target=target, higher_is_better=higher, note=note
    )


def rate(
    fn: Callable[[], int],
    *,
    suite: str,
    name: str,
    repeats: int = 5,
    unit: str = "steps/s",
    target: float | None = None,
    note: str = "",
    clock: Clock = "wall",
) -> Measurement:
    """Throughput of ``fn``, which does some work and returns how many items it did."""
    now = _CLOCKS[clock]
    fn()
    samples = []
    for _ in range(repeats):
        t0 = now()
        count = fn()
        samples.append(count / max(now() - t0, 1e-9))
    if clock == "cpu":
        unit = unit.replace("/s", "/CPU-s")
    return Measurement.from_samples(
        samples, suite=suite, name=name, unit=unit, target=target, higher_is_better=True, note=note
    )


def suite_names() -> list[str]:
    """Names of all suites in this package, without importing them."""
    return sorted(info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_"))


def load(name: str) -> ModuleType:
    """Import suite ``name``."""
    if name not in suite_names():
        raise KeyError(f"unknown perf suite {name!r}; known: {', '.join(suite_names())}")
    return importlib.import_module(f"{__name__}.{name}")
