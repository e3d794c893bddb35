"""Simulation benchmarks: env steps/s with random actions, single env and gymnasium vector envs."""

from __future__ import annotations

import numpy as np

from resdob.app.perf import Measurement, rate

DESCRIPTION = (
    "resdob.sim env steps/s with random actions (PointGoal1, CarGoal1, PointPush1, F110Arena): "
    "single env, SyncVectorEnv and AsyncVectorEnv (total steps/s over all sub-envs)"
)
SUITE = "sim"

TARGET_POINT_GOAL1 = 1300.0
"""Single-env steps/s on PointGoal1: 3× Safety-Gymnasium's ≈440 on this machine kind (NOTES §5)."""

ENVS = ("PointGoal1", "CarGoal1", "PointPush1", "F110Arena")


def run(quick: bool) -> list[Measurement]:
    """Measure env throughput; episodes reset on truncation as a training loop would."""
    import gymnasium as gym

    import resdob.sim  # noqa: F401 - registers the ids

    repeats = 3 if quick else 7
    steps = 200 if quick else 1000
    num_envs = 2
    out: list[Measurement] = []
    for name in ENVS:
        env_id = f"resdob/{name}-v0"
        env = gym.make(env_id)
        env.reset(seed=0)
        env.action_space.seed(0)
        actions = [env.action_space.sample() for _ in range(steps)]

        def single(env=env, actions=actions) -> int:
            for a in actions:
                _, _, terminated, truncated, _ = env.step(a)
                if terminated or truncated:
                    env.reset()
            return len(actions)

        out.append(
            rate(
                single,
                suite=SUITE,
                name=f"{name} single env",
                repeats=repeats,
                target=TARGET_POINT_GOAL1 if name == "PointGoal1" else None,
                note=f"{steps} random steps per repeat, 20 ms control step, 10 Drake steps of 2 ms",
            )
        )
        out.append(
            rate(
                single,
                suite=SUITE,
                clock="cpu",
                name=f"{name} single env (CPU time)",
                repeats=repeats,
                note="same work, per second of process CPU time (load-independent)",
            )
        )
        env.close()
        for mode in ("sync", "async"):
            venv = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode=mode)
            venv.reset(seed=0)
            venv.action_space.seed(0)
            vsteps = max(steps // num_envs, 1)
            vactions = [venv.action_space.sample() for _ in range(vsteps)]

            def vector(venv=venv, vactions=vactions) -> int:
                for a in vactions:
                    venv.step(np.asarray(a))
                return len(vactions) * num_envs

            out.append(
                rate(
                    vector,
                    suite=SUITE,
                    name=f"{name} {mode} vector x{num_envs}",
                    repeats=repeats,
                    note=f"total env steps/s over {num_envs} sub-envs (autoreset on)",
                )
            )
            venv.close()
    return out
