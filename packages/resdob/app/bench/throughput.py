"""Measuring per-step throughput at a scale's settings, for the grid's time estimate.

For every (robot, task, method) of the scale one short cell is trained — the
real :class:`~resdob.app.training.Trainer` at the scale's settings, a few
policy updates long — and the arena commute runs for a short stretch; the
estimate then schedules every cell of the grid on ``workers``.

The measurement runs on as many processes at once as the grid will, because
that is the speed a cell gets: on a small machine two training processes share
the memory bandwidth and the caches, and a measurement taken alone overstates
what each of them does when the grid runs. It also times a cell's start-up
(imports, building the envs and the networks), which a short cell pays in full.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from resdob.app.bench.grid import Cell, Scale, Throughput
from resdob.core import InvalidInputError


def measurement_cells(scale: Scale, *, updates: int = 2) -> list[Cell]:
    """One short cell per (robot, task, method) of ``scale``: ``updates`` policy updates at its settings."""
    if updates < 1:
        raise InvalidInputError("measurement_cells: updates must be ≥ 1")
    return [
        Cell(
            kind="sim",
            robot=robot,
            task=task,
            method=m,
            seed=0,
            steps=scale.num_envs * scale.epoch_steps * updates,
            num_envs=scale.num_envs,
            epoch_steps=scale.epoch_steps,
            episode_length=scale.episode_length,
        )
        for robot, task in scale.tasks
        for m in scale.methods
    ]


def measure_cell(cell: Cell) -> dict[str, Any]:
    """Train ``cell`` in this process; its start-up time and steps/s over its updates (rollouts + PPO)."""
    from resdob.app.bench.cells import train_config
    from resdob.app.training import Trainer

    t0 = time.perf_counter()
    trainer = Trainer(train_config(cell))
    setup_s = time.perf_counter() - t0
    try:
        epochs = -(-cell.steps // (cell.num_envs * cell.epoch_steps))
        walls = [trainer.run_epoch().wall_s for _ in range(epochs)]
    finally:
        trainer.close()
    return {
        "key": f"{cell.robot}/{cell.task}/{cell.method}",
        "steps_per_s": cell.work_steps / sum(walls),
        "setup_s": setup_s,
    }


def measure(
    scale: Scale, *, workers: int = 1, updates: int = 2, arena_s: float = 10.0, arena_default: float = 220.0
) -> tuple[Throughput, dict[str, Any]]:
    """Steps/s per (robot, task, method) measured ``workers`` at a time, and the arena's control steps/s.

    Returns the :class:`Throughput` (per-method medians for cells not measured; ``arena_default``
    control steps/s where the scale has no arena cells to measure) and the raw figures.
    """
    if workers < 1:
        raise InvalidInputError("measure: workers must be ≥ 1")
    cells = measurement_cells(scale, updates=updates)
    t0 = time.perf_counter()
    if workers == 1:
        results = [measure_cell(c) for c in cells]
    else:
        from resdob.app.bench.runner import spawn_pool

        with spawn_pool(workers) as pool:
            results = list(pool.map(measure_cell, cells))
    detail: dict[str, Any] = {
        "sim": {r["key"]: r["steps_per_s"] for r in results},
        "setup_s": [r["setup_s"] for r in results],
        "workers": workers,
        "measure_wall_s": time.perf_counter() - t0,
    }
    per_method: dict[str, list[float]] = {}
    for c, r in zip(cells, results, strict=True):
        per_method.setdefault(c.method, []).append(r["steps_per_s"])
    arena_rate = None
    if scale.arena:
        from resdob.hil.methods import MethodConfig
        from resdob.hil.session import SessionSpec, run_session

        arena_rates = []
        for m in scale.methods:
            ta = time.perf_counter()
            s = run_session(SessionSpec(method=MethodConfig(method=m), duration_s=arena_s))
            arena_rates.append(s["steps"] / (time.perf_counter() - ta))
        arena_rate = statistics.median(arena_rates)
        detail["arena"] = dict(zip(scale.methods, arena_rates, strict=True))
    thr = Throughput(
        sim_steps_per_s={m: statistics.median(v) for m, v in per_method.items()},
        arena_steps_per_s=arena_rate if arena_rate is not None else arena_default,
        overhead_s=statistics.median(detail["setup_s"]) + 1.0,  # + writing checkpoints and the curve
        task_steps_per_s=dict(detail["sim"]),
    )
    return thr, detail


__all__ = ["measure", "measure_cell", "measurement_cells"]
