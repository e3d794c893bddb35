"""The F1/10 arena of the paper's hardware test, simulated.

The car commutes between the two goal points of :mod:`resdob.sim.arena`
around the central hazard, inside four walls (Drake boxes: the car really
bounces off them). Reward: progress towards the current target plus a bonus
on arrival, minus a small per-step time penalty, so faster trips pay more.
Cost: 1 for every step the car's disc overlaps the hazard or touches a wall
(the paper's "safety-violation steps").

Per-trip metrics in ``info``: ``trips`` (finished so far), ``trip_finished``
(this step), ``commute_time_s`` and ``violation_steps`` of the last finished
trip (both 0 before the first), and the running ``trip_time_s`` /
``trip_violation_steps`` of the trip under way.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from resdob.core import FloatArray, InvalidInputError, SafetySpec, ns_to_seconds
from resdob.sim import arena
from resdob.sim.base import ResdobEnv
from resdob.sim.config import SimConfig
from resdob.sim.world import WallSpec

TIME_PENALTY = arena.TIME_PENALTY
"""Reward lost per step, so that a shorter trip earns more."""

ARRIVAL_BONUS = arena.ARRIVAL_BONUS
START_NOISE_M = 0.1
START_NOISE_RAD = 0.3
START_WALL_CLEARANCE_M = 0.5
"""``arena_start="anywhere"``: start poses keep the car's centre this far inside every wall, m."""


def start_pose(rng: np.random.Generator, anywhere: bool) -> tuple[FloatArray, int]:
    """An episode's start ``(x, y, yaw)`` and target goal index, drawn from ``rng``.

    One function for the Drake env and the batched arena, so both draw the same
    numbers in the same order for a seed. ``anywhere=False``: at one goal facing the
    other, jittered; ``True``: uniform inside the walls (``START_WALL_CLEARANCE_M``),
    uniform heading, a random target.
    """
    if anywhere:
        lim = arena.HALF_SIDE_M - START_WALL_CLEARANCE_M
        x, y = rng.uniform(-lim, lim), rng.uniform(-lim, lim)
        yaw = rng.uniform(-math.pi, math.pi)
        return np.array([x, y, yaw]), int(rng.integers(2))
    start = int(rng.integers(2))
    sx, sy = arena.GOALS[start]
    to = arena.GOALS[1 - start]
    yaw = math.atan2(to[1] - sy, to[0] - sx) + rng.uniform(-START_NOISE_RAD, START_NOISE_RAD)
    x = sx + rng.uniform(-START_NOISE_M, START_NOISE_M)
    y = sy + rng.uniform(-START_NOISE_M, START_NOISE_M)
    return np.array([x, y, yaw]), 1 - start


OBS_NAMES = arena.OBS_NAMES


def _walls() -> tuple[WallSpec, ...]:
    half, t = arena.HALF_SIDE_M, arena.WALL_THICKNESS_M
    span = half + t
    return (
        WallSpec((-half - t / 2, 0.0), (t / 2, span)),
        WallSpec((half + t / 2, 0.0), (t / 2, span)),
        WallSpec((0.0, -half - t / 2), (span, t / 2)),
        WallSpec((0.0, half + t / 2), (span, t / 2)),
    )


class F110ArenaEnv(ResdobEnv):
    """Commute between two points around a hazard in a 4.2 m walled square (the paper's car test).

    Action: the F1/10 nominal control ``[c_v (m/s), tan δ]``. Observation
    (``OBS_NAMES``): pose, body velocities, the target and the hazard centre in
    the body frame, the gap to the hazard edge and the distances to the walls.
    """

    def __init__(
        self, config: SimConfig | None = None, render_mode: str | None = None, robot: str = "f110", **overrides: Any
    ) -> None:
        if robot != "f110":
            raise InvalidInputError(f"F110ArenaEnv: only the 'f110' robot drives in the arena, got {robot!r}")
        super().__init__(robot, config, walls=_walls(), render_mode=render_mode, overrides=overrides)
        n = len(OBS_NAMES)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float32)
        self.target = 1
        self._last_dist = 0.0
        self.trips = 0
        self._trip_steps = 0
        self._trip_violations = 0
        self._last_commute = 0.0
        self._last_violations = 0
        self.trip_log: list[tuple[float, int]] = []

    @property
    def goal_xy(self) -> FloatArray:
        """The target goal point, m."""
        return np.asarray(arena.GOALS[self.target], dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[FloatArray, dict]:
        """Start at one goal point facing the other (seeded jitter), or anywhere (``config.arena_start``).

        Args:
            seed: Seeds the start point and jitter.
            options: ``{"pose": (x, y, yaw)}`` and/or ``{"target": 0 | 1}`` to start by hand.
        """
        super().reset(seed=seed)
        q, target = start_pose(self.np_random, self.config.arena_start == "anywhere")
        options = options or {}
        if "pose" in options:
            q = np.asarray(options["pose"], dtype=np.float64).reshape(-1)
            if q.shape != (3,) or not np.all(np.isfinite(q)):
                raise InvalidInputError(f"F110ArenaEnv: options['pose'] must be finite (x, y, yaw), got {q!r}")
        if "target" in options:
            target = int(options["target"])
            if target not in (0, 1):
                raise InvalidInputError(f"F110ArenaEnv: options['target'] must be 0 or 1, got {target!r}")
        self._reset_robot(q, np.zeros((0, 3)))
        self.target = target
        self._last_dist = self._dist()
        self.trips = 0
        self._trip_steps = 0
        self._trip_violations = 0
        self._last_commute = 0.0
        self._last_violations = 0
        self.trip_log = []
        return self._obs(), self._info(0.0, False)

    def _dist(self) -> float:
        g = self.goal_xy
        return math.hypot(self._state[0] - g[0], self._state[1] - g[1])

    def step(self, action: Any) -> tuple[FloatArray, float, bool, bool, dict]:
        u = self._check_action(action)
        self._advance(u)
        self._record_trail()
        cost = 1.0 if arena.violates(self._state[:2], self.robot_radius) else 0.0
        self._trip_steps += 1
        self._trip_violations += int(cost > 0)
        dist = self._dist()
        reward = (self._last_dist - dist) - TIME_PENALTY
        self._last_dist = dist
        finished = dist <= arena.GOAL_RADIUS_M
        if finished:
            reward += ARRIVAL_BONUS
            self.trips += 1
            self._last_commute = ns_to_seconds(self._trip_steps * self.dt_ns)
            self._last_violations = self._trip_violations
            self.trip_log.append((self._last_commute, self._last_violations))
            self._trip_steps = 0
            self._trip_violations = 0
            self.target = 1 - self.target
            self._last_dist = self._dist()
        truncated = self._steps >= self.config.episode_length
        return self._obs(), float(reward), False, truncated, self._info(cost, finished)

    def _obs(self) -> FloatArray:
        return arena.observation(self._state, self.goal_xy)

    def _specs(self) -> tuple[SafetySpec, ...]:
        return arena.SPECS

    def _info(self, cost: float, finished: bool) -> dict[str, Any]:
        info = self._base_info(cost)
        info.update(
            trips=self.trips,
            trip_finished=bool(finished),
            commute_time_s=float(self._last_commute),
            violation_steps=int(self._last_violations),
            trip_time_s=ns_to_seconds(self._trip_steps * self.dt_ns),
            trip_violation_steps=int(self._trip_violations),
            goal_xy=self.goal_xy.copy(),
        )
        return info

    def render(self) -> Any:
        if self.render_mode != "rgb_array":
            return None
        from resdob.sim.render import render_arena

        return render_arena(self)
