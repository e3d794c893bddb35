"""The F1/10 arena (:class:`resdob.sim.F110ArenaEnv`) as ``N`` rows of one MuJoCo model.

The same start draws per seed, reward (progress − time penalty + arrival
bonus, then the target swaps), cost (the car's disc overlapping the hazard or
touching a wall), observation (:func:`resdob.sim.arena.observation`, computed
for all rows at once) and safety sets as the Drake env; the walls are MuJoCo
boxes, so the car really stops against them.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from gymnasium.utils import seeding

from resdob.core import FloatArray, InvalidInputError, SpecArrays, VecReset, VecStepResult
from resdob.sim import arena
from resdob.sim.batched.env import BatchedRobotEnv, check_seeds
from resdob.sim.config import SimConfig
from resdob.sim.f110_arena import _walls, start_pose

_GOALS = np.asarray(arena.GOALS, dtype=np.float64)
_WALL_N = np.asarray([w.normal for w in arena.WALLS], dtype=np.float64)
_WALL_B = np.asarray([w.offset for w in arena.WALLS], dtype=np.float64)
_HAZARD_C = np.asarray(arena.HAZARD.center, dtype=np.float64)


def observations(x: FloatArray, goal_xy: FloatArray) -> FloatArray:
    """:func:`resdob.sim.arena.observation` for every row: ``x (N, 6)``, ``goal_xy (N, 2)`` → ``(N, 16)``."""
    c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
    g = goal_xy - x[:, :2]
    hz = _HAZARD_C - x[:, :2]
    gap = np.hypot(hz[:, 0], hz[:, 1]) - arena.HAZARD.radius
    walls = x[:, :2] @ _WALL_N.T - _WALL_B
    cols = [x[:, 0], x[:, 1], c, s, x[:, 3], x[:, 4], x[:, 5]]
    cols += [
        c * g[:, 0] + s * g[:, 1],
        -s * g[:, 0] + c * g[:, 1],
        c * hz[:, 0] + s * hz[:, 1],
        -s * hz[:, 0] + c * hz[:, 1],
    ]
    return np.column_stack([*cols, gap, walls]).astype(np.float32).astype(np.float64)


class BatchedF110Arena(BatchedRobotEnv):
    """``num_envs`` rows of the F1/10 commute arena on MuJoCo.

    Attributes:
        trips: Finished trips per row in the current episode.
        trip_finished: Rows that finished a trip in the last step.
    """

    def __init__(self, num_envs: int, config: SimConfig | None = None) -> None:
        cfg = SimConfig() if config is None else config
        if not isinstance(cfg, SimConfig):
            raise InvalidInputError(f"batched arena: config must be a SimConfig, got {type(cfg).__name__}")
        super().__init__("f110", num_envs, cfg, (), _walls(), obs_dim=arena.OBS_DIM)
        n = num_envs
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._target = np.ones(n, dtype=np.int64)
        self._last_dist = np.zeros(n)
        self.trips = np.zeros(n, dtype=np.int64)
        self.trip_finished = np.zeros(n, dtype=bool)
        self._spec_arrays = SpecArrays(
            circle_center=np.tile(_HAZARD_C, (n, 1, 1)),
            circle_velocity=np.zeros((n, 1, 2)),
            circle_radius=np.full((n, 1), arena.HAZARD.radius),
            plane_normal=np.tile(_WALL_N, (n, 1, 1)),
            plane_offset=np.tile(_WALL_B, (n, 1)),
        )

    def reset(self, seeds: Sequence[int | None]) -> VecReset:
        """Reset every row with its seed (``None``: continue that row's generator)."""
        seeds = check_seeds(seeds, self._n_envs)
        self._reset_rows(np.arange(self._n_envs), seeds)
        self._ready = True
        return VecReset(obs=self._obs(), state=self._state.copy(), specs=self._specs())

    def step(self, u: FloatArray) -> VecStepResult:
        """Step every row; rows at the time limit are reset in the same call."""
        if not self._ready:
            raise InvalidInputError("batched arena: call reset() before step()")
        u = self._check_action(u)
        _, failed, disturbance = self._advance(u)
        p = self._state[:, :2]
        walls = p @ _WALL_N.T - _WALL_B
        hazard = np.hypot(p[:, 0] - _HAZARD_C[0], p[:, 1] - _HAZARD_C[1]) - arena.HAZARD.radius
        r = self.robot_radius
        cost = ((hazard < r) | (walls < r).any(axis=1)).astype(np.float64)
        dist = self._dist()
        reward = self._last_dist - dist - arena.TIME_PENALTY
        finished = (dist <= arena.GOAL_RADIUS_M) & ~failed
        reward = reward + arena.ARRIVAL_BONUS * finished
        self.trips += finished
        self._target = np.where(finished, 1 - self._target, self._target)
        self._last_dist = np.where(finished, self._dist(), dist)
        self.trip_finished = finished
        return self._finish(np.asarray(reward, dtype=np.float64), cost, failed, disturbance)

    def goal_xy(self) -> FloatArray:
        """Every row's target goal point, ``(N, 2)``, m."""
        return _GOALS[self._target]

    def _dist(self) -> FloatArray:
        g = self.goal_xy()
        return np.asarray(np.hypot(self._state[:, 0] - g[:, 0], self._state[:, 1] - g[:, 1]))

    def _reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        """As ``F110ArenaEnv.reset``: start at one goal point facing the other, seeded jitter."""
        for i, seed in zip(rows.tolist(), seeds):
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(None if seed is None else int(seed))
            rng = self._rngs[i]
            assert rng is not None
            q, target = start_pose(rng, self.config.arena_start == "anywhere")
            self._qpos[i, 0] = q
            self._target[i] = target
        self._reset_physics(rows)
        self.trips[rows] = 0
        self._last_dist[rows] = self._dist()[rows]

    def _obs(self) -> FloatArray:
        return observations(self._state, self.goal_xy())

    def _specs(self) -> SpecArrays:
        return self._spec_arrays
