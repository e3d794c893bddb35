"""Dynamics benchmarks: nominal f+g (one state, batch of 4096) and plant steps per robot."""

from __future__ import annotations

import functools

import numpy as np

from resdob.app.perf import Measurement, rate, time_per_call
from resdob.core import ControlAffineModel, FloatArray

DESCRIPTION = (
    "nominal f+g (single, batch 4096); Pinocchio plant steps (one sub-step, 20 ms env step) "
    "and batched sub-steps, per robot"
)
SUITE = "dynamics"


def _f_and_g(model: ControlAffineModel, x: FloatArray) -> object:
    return model.f(x), model.g(x)


def run(quick: bool) -> list[Measurement]:
    """Time the nominal models and plants of all three robots."""
    from resdob.dynamics import PLANTS, ROBOTS, BatchPlant, CarNominal, F110Nominal, PointNominal, Wind

    repeats = 5 if quick else 15
    min_time = 0.01 if quick else 0.05
    out: list[Measurement] = []
    rng = np.random.default_rng(0)
    nominals: dict[str, ControlAffineModel] = {"point": PointNominal(), "car": CarNominal(), "f110": F110Nominal()}
    batch = 512 if quick else 4096
    for robot in ROBOTS:
        model = nominals[robot]
        x = rng.normal(size=6)
        xb = rng.normal(size=(batch, 6))
        out.append(
            time_per_call(
                functools.partial(_f_and_g, model, x),
                suite=SUITE,
                name=f"{model.name} f+g, one state",
                repeats=repeats,
                min_time_s=min_time,
            )
        )
        out.append(
            time_per_call(
                functools.partial(_f_and_g, model, xb),
                suite=SUITE,
                name=f"{model.name} f+g, batch {batch}",
                repeats=repeats,
                min_time_s=min_time,
                note=f"whole batch of {batch} states",
            )
        )
    u = {"point": np.array([0.8, 0.5]), "car": np.array([0.9, 0.4]), "f110": np.array([2.0, 0.2])}
    for robot in ROBOTS:
        plant = PLANTS[robot](wind=Wind(1.0, 31.4))
        substep_ns = plant.max_substep_ns
        cmd = u[robot]

        def one_substep(p=plant, c=cmd, dt=substep_ns) -> None:
            p.step(c, dt)

        out.append(
            time_per_call(
                one_substep,
                suite=SUITE,
                name=f"{plant.name} step, one sub-step ({substep_ns / 1e6:g} ms)",
                repeats=repeats,
                min_time_s=min_time,
                target=20.0 if robot == "point" else None,
                note="Pinocchio aba + force law + wind, semi-implicit Euler",
            )
        )

        def env_step(p=plant, c=cmd) -> None:
            p.step(c, 20_000_000)

        out.append(
            time_per_call(
                env_step,
                suite=SUITE,
                name=f"{plant.name} step, 20 ms env step",
                repeats=repeats,
                min_time_s=min_time,
                note=f"{-(-20_000_000 // substep_ns)} sub-steps",
            )
        )
        n_batch = 256 if quick else 4096
        batch_plant = BatchPlant(robot, n_batch, wind=Wind(1.0, 31.4))
        cmd_b = np.tile(cmd, (n_batch, 1))

        def batch_substep(b: BatchPlant = batch_plant, c: FloatArray = cmd_b, dt=substep_ns) -> int:
            b.step(c, dt)
            return b.n

        out.append(
            rate(
                batch_substep,
                suite=SUITE,
                name=f"BatchPlant[{robot}] sub-step, {n_batch} robots",
                repeats=repeats,
                unit="robot-steps/s",
                note="vectorised force law + Pinocchio's constant mass matrix; per-robot rate",
            )
        )
    return out
