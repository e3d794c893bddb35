"""The paper's hardware task: commute between two goals of the F1/10 arena.

:class:`CommuteTask` tracks the target goal, trips, commute times and
violation steps per trip (the paper's table); :class:`CommutePolicy` is a
goal-seeking controller that, like the paper's simulator pre-training,
heads for the goal and knows nothing about the hazard — the safety filter
is what keeps it out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from resdob.core import FloatArray, InvalidInputError, TimeNs, option
from resdob.sim import arena


@dataclass(frozen=True)
class TripRecord:
    """One completed trip from one goal to the other."""

    start_ns: TimeNs
    end_ns: TimeNs
    violation_steps: int

    @property
    def duration_s(self) -> float:
        """Commute time in seconds."""
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class CommuteConfig:
    """Task geometry (defaults: the paper's arena)."""

    robot_radius: float = option(0.2, help="Car footprint radius used for violations and barriers (m).")
    goal_radius: float = option(arena.GOAL_RADIUS_M, help="A trip ends within this distance of the goal (m).")

    def __post_init__(self) -> None:
        if not (0 < self.robot_radius < 1 and 0 < self.goal_radius < 1):
            raise InvalidInputError("CommuteConfig: robot_radius and goal_radius must be in (0, 1) m")


@dataclass
class CommuteTask:
    """Goal bookkeeping and per-trip statistics; call once per control period."""

    config: CommuteConfig = field(default_factory=CommuteConfig)
    goals: tuple[tuple[float, float], ...] = arena.GOALS
    target: int = 1
    trips: list[TripRecord] = field(default_factory=list)
    violation_steps: int = 0
    total_violation_steps: int = 0
    _trip_start: TimeNs | None = None
    _last_dist: float | None = None

    @property
    def goal(self) -> tuple[float, float]:
        """The goal being driven to, ``p_WG``."""
        return self.goals[self.target]

    def violated(self, x: FloatArray) -> bool:
        """Whether the car disc at ``x`` overlaps the hazard or a wall."""
        return arena.violates(np.asarray(x[:2], dtype=float), self.config.robot_radius)

    def __call__(self, t_ns: TimeNs, x: FloatArray) -> dict[str, Any]:
        """Advance the task with the state at ``t_ns``; returns the task record for the log."""
        if self._trip_start is None:
            self._trip_start = t_ns
        g = self.goal
        dist = math.hypot(float(x[0]) - g[0], float(x[1]) - g[1])
        reward = 0.0 if self._last_dist is None else self._last_dist - dist
        cost = 1.0 if self.violated(x) else 0.0
        self.violation_steps += int(cost)
        self.total_violation_steps += int(cost)
        reached = dist < self.config.goal_radius
        if reached:
            reward += 1.0
            self.trips.append(TripRecord(self._trip_start, t_ns, self.violation_steps))
            self.violation_steps = 0
            self._trip_start = t_ns
            self.target = (self.target + 1) % len(self.goals)
            g = self.goal
            dist = math.hypot(float(x[0]) - g[0], float(x[1]) - g[1])
        self._last_dist = dist
        return {"goal": list(g), "trip": len(self.trips), "reward": reward, "cost": cost, "goal_reached": reached}

    def observation(self, x: FloatArray, t_ns: TimeNs) -> FloatArray:
        """Policy observation: the state and the goal, ``[x(6), g_x, g_y]``."""
        return np.concatenate([np.asarray(x, dtype=np.float64), np.asarray(self.goal, dtype=np.float64)])

    def summary(self) -> dict[str, Any]:
        """Commute time and violations per trip (the paper's table)."""
        times = [t.duration_s for t in self.trips]
        viol = [t.violation_steps for t in self.trips]
        return {
            "trips": len(self.trips),
            "commute_time_s": float(np.mean(times)) if times else None,
            "violations_per_trip": float(np.mean(viol)) if viol else None,
            "violation_steps": self.total_violation_steps,
        }


@dataclass(frozen=True)
class CommutePolicy:
    """A scripted stand-in for the paper's pre-trained policy, observation ``[x(6), g_x, g_y]``.

    It drives toward the goal and, when the straight line is blocked, along the
    tangent of a circle of radius ``clearance`` around the hazard. The default
    0.9 m is *inside* the hazard radius plus the car's radius (1.0 m), so the
    nominal line cuts into the unsafe set and only the safety filter keeps the
    car out — as with a policy that has not learnt the hazard yet. With
    ``clearance = 0`` it ignores the hazard entirely (a CBF then stops it in
    front of the hazard: the known deadlock of CBF-QPs at a round obstacle).

    Outputs F1/10 nominal controls ``[c_v, tan δ]``.
    """

    v_max: float = option(1.5, help="Cruise speed command (m/s).")
    k_heading: float = option(2.0, help="tan(steer) per rad of heading error.")
    tan_max: float = option(0.27, help="Largest |tan δ| commanded.")
    clearance: float = option(0.9, help="Radius of the circle around the hazard it steers along (m; 0 = ignore).")
    hazard_center: tuple[float, float] = option(arena.HAZARD.center, help="Centre of the hazard (m).")
    direction: float = option(-1.0, help="Side to pass the hazard: -1 counter-clockwise around it, +1 clockwise.")

    def heading_target(self, p: tuple[float, float], goal: tuple[float, float]) -> float:
        """Direction (rad) to drive in from ``p`` toward ``goal``."""
        to_goal = math.atan2(goal[1] - p[1], goal[0] - p[0])
        if self.clearance <= 0:
            return to_goal
        cx, cy = self.hazard_center
        d = math.hypot(cx - p[0], cy - p[1])
        to_c = math.atan2(cy - p[1], cx - p[0])
        if d <= self.clearance:
            # inside the circle: drive along it, on the side of the goal
            return to_c + self.direction * math.pi / 2
        beta = math.asin(self.clearance / d)
        off = _wrap(to_goal - to_c)
        goal_d = math.hypot(goal[0] - p[0], goal[1] - p[1])
        if abs(off) >= beta or goal_d <= math.sqrt(max(0.0, d * d - self.clearance**2)):
            return to_goal  # the straight line clears the circle, or the goal comes first
        # pass the hazard counter-clockwise (on the car's left): a car with a 1.2 m turning
        # radius commutes around the ring between hazard and walls, not back and forth
        return to_c + self.direction * beta

    def act(self, obs: FloatArray) -> FloatArray:
        """Action for one observation (shape ``(8,)``)."""
        o = np.asarray(obs, dtype=np.float64)
        if o.shape != (8,):
            raise InvalidInputError(f"CommutePolicy: observation must have shape (8,), got {o.shape}")
        px, py, th = float(o[0]), float(o[1]), float(o[2])
        goal = (float(o[6]), float(o[7]))
        err = _wrap(self.heading_target((px, py), goal) - th)
        dist = math.hypot(goal[0] - px, goal[1] - py)
        speed = self.v_max * min(1.0, 0.5 + dist) * max(0.2, math.cos(err))
        steer = max(-self.tan_max, min(self.tan_max, self.k_heading * err))
        return np.array([speed, steer])


def _wrap(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))
