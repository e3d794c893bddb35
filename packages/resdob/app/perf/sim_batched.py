"""The batched MuJoCo backend against the Drake envs: env steps/s side by side, and their ratio.

Same task, random actions, ``N`` rows: ``resdob.sim.batched`` steps all rows
in one call; the Drake reference steps ``N`` ``SafetyGymEnv``s (or
``F110ArenaEnv``s) one after the other (what an in-process pool does). Repeats alternate between the two, so a
change in the host's load moves both, and the ratio is taken per repeat pair.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from resdob.app.perf import Measurement

DESCRIPTION = (
    "resdob.sim.batched (MuJoCo, N rows per call) vs N Drake envs: env steps/s with random actions and the "
    "batched/Drake ratio, N = 1, 8, 32 (PointGoal1; full run adds CarGoal1, PointPush2, PointButton1, F110Arena)"
)
SUITE = "sim_batched"

TARGET_RATIO_N32 = 8.0
"""Batched over Drake env steps/s on PointGoal1 at N = 32: issue 15 asks ≥ 8× of the whole training
loop, so the env part must reach at least that."""

SIZES = (1, 8, 32)


def _timed(fn: Callable[[], int]) -> float:
    t0 = time.perf_counter()
    count = fn()
    return count / max(time.perf_counter() - t0, 1e-9)


def run(quick: bool) -> list[Measurement]:
    """Alternate batched and Drake repeats per task and ``N``; report both rates and the ratio."""
    from resdob.sim.batched import make_vec_env
    from resdob.sim.f110_arena import F110ArenaEnv
    from resdob.sim.safety_gym import SafetyGymEnv

    tasks = (
        [("point", "Goal1")]
        if quick
        else [("point", "Goal1"), ("car", "Goal1"), ("point", "Push2"), ("point", "Button1")]
    )
    repeats = 3 if quick else 7
    out: list[Measurement] = []
    for robot, task in tasks:
        name = f"{robot.capitalize()}{task}"
        for n in SIZES:
            batched = make_vec_env(robot, task, n)
            batched.reset(list(range(n)))
            drake = [F110ArenaEnv() if robot == "f110" else SafetyGymEnv(robot, task) for _ in range(n)]
            for i, env in enumerate(drake):
                env.reset(seed=i)
            bounds = batched.meta.nominal_model.control_bounds
            rng = np.random.default_rng(0)
            # Enough steps per repeat for a stable rate on each side (the Drake side is the slow one).
            steps_b = max(50 if quick else 300, (500 if quick else 3000) // n)
            steps_d = max(1, (200 if quick else 1500) // n)
            actions = rng.uniform(bounds.lower_array, bounds.upper_array, size=(max(steps_b, steps_d), n, 2))

            def step_batched(batched=batched, actions=actions, steps=steps_b, n=n) -> int:
                for u in actions[:steps]:
                    batched.step(u)
                return steps * n

            def step_drake(drake=drake, actions=actions, steps=steps_d, n=n) -> int:
                for u in actions[:steps]:
                    for i, env in enumerate(drake):
                        _, _, terminated, truncated, _ = env.step(u[i])
                        if terminated or truncated:
                            env.reset()
                return steps * n

            step_batched()
            step_drake()  # warm-up
            rb, rd = [], []
            for _ in range(repeats):
                rb.append(_timed(step_batched))
                rd.append(_timed(step_drake))
            ratio = np.asarray(rb) / np.asarray(rd)
            note = f"random actions, {steps_b} (batched) / {steps_d} (Drake) control steps of {n} rows per repeat"
            out.append(
                Measurement.from_samples(
                    rb, suite=SUITE, name=f"{name} batched N={n}", unit="steps/s", higher_is_better=True, note=note
                )
            )
            out.append(
                Measurement.from_samples(
                    rd, suite=SUITE, name=f"{name} Drake x{n}", unit="steps/s", higher_is_better=True, note=note
                )
            )
            out.append(
                Measurement.from_samples(
                    ratio,
                    suite=SUITE,
                    name=f"{name} batched/Drake N={n}",
                    unit="x",
                    higher_is_better=True,
                    target=TARGET_RATIO_N32 if (name == "PointGoal1" and n == 32) else None,
                    note="ratio of the two rates, per alternating repeat pair",
                )
            )
            batched.close()
            for env in drake:
                env.close()
    return out
