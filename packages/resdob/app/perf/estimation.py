"""Perf suite ``estimation``: one disturbance-observer update, single robot and a batch of 4096.

Each figure is reported twice: with the Point robot's nominal model (what a run
pays, model evaluation included) and with a constant stand-in model whose
``f``/``g`` cost ~0.1 µs, which isolates the observer's own work (the target).
The target row is also timed in process CPU time, which a loaded machine
barely moves, and the batch once more with a few faulting environments (the
per-environment fault path).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from resdob.app.perf import Measurement, time_per_call
from resdob.core import ControlBounds
from resdob.dynamics import PointNominal
from resdob.estimation import DisturbanceAssumptions, DisturbanceObserver

DESCRIPTION = "Disturbance observer: one update (single robot, batch of 4096), with and without model cost."

SUITE = "estimation"
PERIOD_NS = 10_000_000
TARGET_SINGLE_US = 5.0


class _ConstantModel:
    """A 6-state, 2-input model with precomputed ``f``/``g``: measures the observer alone."""

    name = "Constant"
    state_names = ("x", "y", "theta", "v_x", "v_y", "omega")
    control_names = ("u0", "u1")
    state_dim = 6
    control_dim = 2
    angle_indices = (2,)
    control_bounds = ControlBounds((-1.0, -1.0), (1.0, 1.0))

    def __init__(self) -> None:
        self._f1, self._g1 = np.full(6, 0.1), np.full((6, 2), 0.2)
        self._fb: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _batch(self, N: int) -> tuple[np.ndarray, np.ndarray]:
        if N not in self._fb:
            self._fb[N] = (np.full((N, 6), 0.1), np.full((N, 6, 2), 0.2))
        return self._fb[N]

    def f(self, x: np.ndarray) -> np.ndarray:
        return self._f1 if x.ndim == 1 else self._batch(x.shape[0])[0]

    def g(self, x: np.ndarray) -> np.ndarray:
        return self._g1 if x.ndim == 1 else self._batch(x.shape[0])[1]

    def jac_f(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((*x.shape, 6))

    def jac_g(self, x: np.ndarray) -> np.ndarray:
        return np.zeros((*x.shape, 2, 6))


def _update_fn(model: object, N: int | None, T_ns: int = PERIOD_NS, faulty: int = 0) -> Callable[[], object]:
    """One update per call; ``faulty`` environments of a batch get a NaN in every other state."""
    A = DisturbanceAssumptions(l_t=8.0, b_d=2.0)
    obs = DisturbanceObserver(model, a=1.0, T=T_ns * 1e-9, assumptions=A)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    shape = (6,) if N is None else (N, 6)
    states = [rng.normal(scale=0.5, size=shape) for _ in range(8)]
    if faulty:
        for k in range(1, len(states), 2):
            states[k][:faulty, 0] = np.nan
    u = rng.uniform(-1.0, 1.0, size=(2,) if N is None else (N, 2))
    obs.reset(0, states[0])
    times = itertools.count(PERIOD_NS, PERIOD_NS)
    xs = itertools.cycle(states)
    update = obs.update

    def step() -> object:
        return update(next(times), next(xs), u)

    return step


def run(quick: bool) -> list[Measurement]:
    """One update at T = update period = 10 ms (the baseline's setting: a dead-beat instant per update)."""
    repeats = 5 if quick else 15
    min_time = 0.01 if quick else 0.05
    out = []
    const = _ConstantModel()
    point = PointNominal()
    out.append(
        time_per_call(
            _update_fn(const, None),
            suite=SUITE,
            name="DOB update, single, observer only (constant model)",
            repeats=repeats,
            min_time_s=min_time,
            target=TARGET_SINGLE_US,
            note="n=6, m=2, T = period = 10 ms, bound on; model f/g ≈ 0.1 µs",
        )
    )
    out.append(
        time_per_call(
            _update_fn(const, None),
            suite=SUITE,
            name="DOB update, single, observer only (constant model), CPU time",
            repeats=repeats,
            min_time_s=min_time,
            clock="cpu",
            note="the row above in process CPU time (robust to other load on the machine)",
        )
    )
    out.append(
        time_per_call(
            _update_fn(const, None, T_ns=3_000_000),
            suite=SUITE,
            name="DOB update, single, observer only, T = 3 ms < period (sub-stepped)",
            repeats=repeats,
            min_time_s=min_time,
            note="3 estimation instants inside each 10 ms interval, one off the update grid",
        )
    )
    out.append(
        time_per_call(
            _update_fn(point, None),
            suite=SUITE,
            name="DOB update, single, PointNominal",
            repeats=repeats,
            min_time_s=min_time,
            note="includes PointNominal f(x) and g(x) (see the next line)",
        )
    )
    x = np.zeros(6)
    out.append(
        time_per_call(
            lambda: (point.f(x), point.g(x)),
            suite=SUITE,
            name="PointNominal f(x) + g(x), single (for reference)",
            repeats=repeats,
            min_time_s=min_time,
        )
    )
    for model, label in ((const, "observer only (constant model)"), (point, "PointNominal")):
        out.append(
            time_per_call(
                _update_fn(model, 4096),
                suite=SUITE,
                name=f"DOB update, batch 4096, {label}",
                repeats=repeats,
                min_time_s=min_time,
                note="one call for all 4096 environments",
            )
        )
    out.append(
        time_per_call(
            _update_fn(const, 4096, faulty=40),
            suite=SUITE,
            name="DOB update, batch 4096, observer only, 40 envs faulting every other update",
            repeats=repeats,
            min_time_s=min_time,
            note="per-environment reset and report (faulted mask); the 4056 others untouched",
        )
    )
    return out
