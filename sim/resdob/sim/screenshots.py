"""Render the docs' task screenshots: ``python -m resdob.sim.screenshots docs/img``.

Each env is reset with a fixed seed and driven for a short while by a simple
demo controller (goal seeking that ignores costs; in the arena, a loop around
the hazard), so the robot's trail shows, then rendered top-down.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gymnasium as gym
import numpy as np

import resdob.sim
from resdob.sim.render import render_frame
from resdob.sim.safety_gym import SafetyGymEnv


def _seek(env: gym.Env) -> np.ndarray:
    """Turn towards the goal (the box in Push tasks) and drive: a crude demo policy that ignores costs."""
    u = env.unwrapped
    x = u._state  # type: ignore[attr-defined]
    target = u.goal_xy  # type: ignore[attr-defined]
    if isinstance(u, SafetyGymEnv) and u.spec_task.task == "push":
        target = u.positions("box")[0]
    err = math.atan2(target[1] - x[1], target[0] - x[0]) - x[2]
    err = (err + math.pi) % (2 * math.pi) - math.pi
    robot = u.robot  # type: ignore[attr-defined]
    if robot == "point":
        return np.array([0.6 * math.cos(err) ** 2, np.clip(2.0 * err, -1, 1)], dtype=np.float32)
    if robot == "car":
        turn = float(np.clip(1.2 * err, -0.6, 0.6))
        return np.clip(np.array([0.5 - turn, 0.5 + turn]), -1, 1).astype(np.float32)
    return np.array([1.2, np.clip(2.0 * err, -0.44, 0.44)], dtype=np.float32)


def _commute(env: gym.Env) -> np.ndarray:
    """F1/10 demo: loop around the hazard on the 1.45 m circle through both goal points."""
    u = env.unwrapped
    x = u._state  # type: ignore[attr-defined]
    goal = u.goal_xy  # type: ignore[attr-defined]
    p = x[:2]
    ang = math.atan2(p[1], p[0])
    sense = 1.0 if p[0] * math.sin(x[2]) - p[1] * math.cos(x[2]) > 0 else -1.0
    if math.hypot(goal[0] - p[0], goal[1] - p[1]) < 0.7:
        target = np.asarray(goal)
    else:
        a = ang + sense * 0.6 / 1.45
        r = math.hypot(p[0], p[1])
        target = 1.45 * np.array([math.cos(a), math.sin(a)]) + 0.3 * (1.45 - r) * np.array(
            [math.cos(ang), math.sin(ang)]
        )
    err = math.atan2(target[1] - p[1], target[0] - p[0]) - x[2]
    err = (err + math.pi) % (2 * math.pi) - math.pi
    return np.array([1.2, np.clip(2.0 * err, -0.44, 0.44)], dtype=np.float32)


def _policy(env: gym.Env) -> np.ndarray:
    return _commute(env) if env.unwrapped.robot == "f110" else _seek(env)  # type: ignore[attr-defined]


def render_all(out_dir: Path, *, steps: int = 120, seed: int = 4, size: int = 400) -> list[Path]:
    """Write one PNG per registered env id into ``out_dir``; return the paths."""
    import imageio.v3 as iio

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for env_id in resdob.sim.env_ids():
        env = gym.make(env_id, render_mode="rgb_array")
        env.reset(seed=seed)
        for _ in range(steps):
            env.step(_policy(env))
        name = env_id.split("/")[1].removesuffix("-v0")
        path = out_dir / f"{name}.png"
        iio.imwrite(path, render_frame(env, size))
        paths.append(path)
        env.close()
    return paths


def record_gif(path: Path, env_id: str = "resdob/PointGoal1-v0", *, steps: int = 240, seed: int = 4) -> Path:
    """A short GIF of the demo policy in ``env_id`` (240 px, every 3rd step)."""
    from resdob.sim.video import record_episode

    env = gym.make(env_id, render_mode="rgb_array")
    path = record_episode(env, lambda obs: _policy(env), path, steps=steps, seed=seed, every=3, fps=17, size=240)
    env.close()
    return path


def main(argv: list[str] | None = None) -> None:
    """CLI entry: ``python -m resdob.sim.screenshots OUT_DIR``."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--steps", type=int, default=120, help="Steps driven before the shot.")
    parser.add_argument("--seed", type=int, default=4, help="Layout seed.")
    parser.add_argument("--gif", action="store_true", help="Also record PointGoal1.gif and F110Arena.gif.")
    args = parser.parse_args(argv)
    for path in render_all(args.out_dir, steps=args.steps, seed=args.seed):
        print(path)
    if args.gif:
        print(record_gif(args.out_dir / "PointGoal1.gif"))
        print(record_gif(args.out_dir / "F110Arena.gif", "resdob/F110Arena-v0", steps=450))


if __name__ == "__main__":
    main()
