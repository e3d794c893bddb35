"""Fixtures and helpers for the estimation tests (toy models live in toys.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from resdob.estimation import DisturbanceObserver
from tests.estimation.toys import Simulated, TanhToy, Unicycle


@pytest.fixture
def unicycle() -> Unicycle:
    return Unicycle()


@pytest.fixture
def tanh_toy() -> TanhToy:
    return TanhToy()


@dataclass
class Run:
    """Estimates the observer returned at each sample of a simulated trajectory."""

    t_ns: np.ndarray
    d_hat: np.ndarray
    bound: np.ndarray
    faults: list[str | None]


def run_observer(obs: DisturbanceObserver, sim: Simulated) -> Run:
    """Reset at the first sample, update at every later one (u held over the previous interval)."""
    obs.reset(int(sim.t_ns[0]), sim.x[0])
    d_hat, bound, faults = [obs.estimate.d_hat], [obs.estimate.bound], [obs.estimate.fault]
    for k in range(1, len(sim.t_ns)):
        est = obs.update(int(sim.t_ns[k]), sim.x[k], sim.u[k - 1])
        d_hat.append(est.d_hat)
        bound.append(est.bound)
        faults.append(est.fault)
    return Run(sim.t_ns, np.asarray(d_hat), np.asarray(bound, dtype=float), faults)


def tracking_errors(run: Run, sim: Simulated) -> tuple[np.ndarray, np.ndarray]:
    """``‖d̂_k − d(s)‖`` at every fine time ``s`` in ``[t_k, t_{k+1})`` and the bound reported at ``t_k``."""
    err = np.linalg.norm(run.d_hat[sim.fine_k] - sim.fine_d, axis=1)
    return err, run.bound[sim.fine_k]
