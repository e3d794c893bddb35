"""Measuring per-step throughput at a scale's settings, for the grid's time estimate.

One epoch of each method is trained (the real :class:`~resdob.app.training.Trainer`,
one process) on each robot of the scale, and the arena commute runs for a short
stretch; the estimate then schedules every cell of the grid on ``workers``.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from resdob.app.bench.grid import Cell, Scale, Throughput


def measure(scale: Scale, *, arena_s: float = 10.0, epochs: int = 1) -> tuple[Throughput, dict[str, Any]]:
    """Steps/s per method (median over the scale's robots) and the arena's control steps/s."""
    from resdob.app.bench.cells import train_config
    from resdob.app.training import Trainer

    detail: dict[str, Any] = {"sim": {}, "setup_s": []}
    rates: dict[str, list[float]] = {}
    robots = sorted({r for r, _ in scale.tasks})
    for robot in robots:
        task = next(t for r, t in scale.tasks if r == robot)
        for m in scale.methods:
            cell = Cell(
                kind="sim",
                robot=robot,
                task=task,
                method=m,
                seed=0,
                steps=scale.num_envs * scale.epoch_steps * epochs,
                num_envs=scale.num_envs,
                epoch_steps=scale.epoch_steps,
                episode_length=scale.episode_length,
            )
            t0 = time.perf_counter()
            trainer = Trainer(train_config(cell))
            detail["setup_s"].append(time.perf_counter() - t0)
            try:
                walls = [trainer.run_epoch().wall_s for _ in range(epochs)]
            finally:
                trainer.close()
            rate = scale.num_envs * scale.epoch_steps * epochs / sum(walls)
            rates.setdefault(m, []).append(rate)
            detail["sim"][f"{robot}/{task}/{m}"] = rate
    arena_rate = None
    if scale.arena:
        from resdob.hil.methods import MethodConfig
        from resdob.hil.session import SessionSpec, run_session

        arena_rates = []
        for m in scale.methods:
            t0 = time.perf_counter()
            s = run_session(SessionSpec(method=MethodConfig(method=m), duration_s=arena_s))
            arena_rates.append(s["steps"] / (time.perf_counter() - t0))
        arena_rate = statistics.median(arena_rates)
        detail["arena"] = dict(zip(scale.methods, arena_rates, strict=True))
    thr = Throughput(
        sim_steps_per_s={m: statistics.median(v) for m, v in rates.items()},
        arena_steps_per_s=arena_rate if arena_rate is not None else 1.0,
        overhead_s=statistics.median(detail["setup_s"]) + 1.0,  # + writing checkpoints and the curve
    )
    return thr, detail


__all__ = ["measure"]
