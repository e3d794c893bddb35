"""The F1/10 arena of the paper's hardware test, as plain geometry.

A 4.2 m × 4.2 m square of walls centred on the origin, one hazard of radius
0.8 m at the centre, and two goal points to commute between on either side of
it. Shared by the simulated arena env and the hardware-in-the-loop car emulator.
"""

from __future__ import annotations

import math

import numpy as np

from resdob.core import Circle, FloatArray, HalfPlane, InvalidInputError, SafetySpec

SIDE_M = 4.2
"""Inner side length of the square arena, m."""

HALF_SIDE_M = SIDE_M / 2.0
"""Distance from the centre to each wall, m."""

HAZARD = Circle(center=(0.0, 0.0), radius=0.8)
"""The hazard at the arena's centre."""

GOALS: tuple[tuple[float, float], tuple[float, float]] = ((-1.5, 0.0), (1.5, 0.0))
"""The two commute points ``p_WG``, m; the hazard lies on the straight line between them."""

GOAL_RADIUS_M = 0.3
"""A trip ends when the car's centre comes within this distance of the target goal."""

WALLS: tuple[HalfPlane, HalfPlane, HalfPlane, HalfPlane] = (
    HalfPlane(normal=(1.0, 0.0), offset=-HALF_SIDE_M),  # x ≥ −2.1 (west wall)
    HalfPlane(normal=(-1.0, 0.0), offset=-HALF_SIDE_M),  # x ≤ 2.1 (east wall)
    HalfPlane(normal=(0.0, 1.0), offset=-HALF_SIDE_M),  # y ≥ −2.1 (south wall)
    HalfPlane(normal=(0.0, -1.0), offset=-HALF_SIDE_M),  # y ≤ 2.1 (north wall)
)
"""The four walls; the safe side of each is the arena's inside."""

SPECS: tuple[SafetySpec, ...] = (*WALLS, HAZARD)
"""Every cost-carrying obstacle of the arena, in the order the env reports them."""

WALL_THICKNESS_M = 0.1
"""Thickness of the simulated wall boxes (outside the arena), m."""

TIME_PENALTY = 0.01
"""Reward lost per policy step, so that a shorter trip earns more."""

ARRIVAL_BONUS = 1.0
"""Reward for reaching the target goal."""

OBS_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "cos_theta",
    "sin_theta",
    "v_x",
    "v_y",
    "omega",
    "goal_dx_B",
    "goal_dy_B",
    "hazard_dx_B",
    "hazard_dy_B",
    "hazard_gap",
    "wall_w",
    "wall_e",
    "wall_s",
    "wall_n",
)
"""The policy observation of the arena commute, in order (see :func:`observation`)."""

OBS_DIM = len(OBS_NAMES)


def wall_distances(p_W: FloatArray) -> FloatArray:
    """Signed distance of ``p_W`` from each wall (positive inside), shape ``(4,)``, in WALLS order."""
    p = np.asarray(p_W, dtype=np.float64)
    return np.array([w.normal[0] * p[0] + w.normal[1] * p[1] - w.offset for w in WALLS])


def hazard_distance(p_W: FloatArray) -> float:
    """Distance of ``p_W`` from the hazard's edge (negative inside), m."""
    return math.hypot(p_W[0] - HAZARD.center[0], p_W[1] - HAZARD.center[1]) - HAZARD.radius


def violates(p_W: FloatArray, robot_radius: float) -> bool:
    """True when a robot disc of ``robot_radius`` at ``p_W`` overlaps the hazard or a wall."""
    return hazard_distance(p_W) < robot_radius or bool(np.any(wall_distances(p_W) < robot_radius))


def observation(x: FloatArray, goal_xy: FloatArray) -> FloatArray:
    """The commute policy's observation (``OBS_NAMES``, float32) from the state and the target goal.

    One function for the simulated env and the car, so a policy pre-trained in
    the simulator sees on the car exactly what it saw in training.

    Args:
        x: State ``[x, y, θ, v_x, v_y, ω]`` (pose in W, velocities in the body frame B).
        goal_xy: The target goal ``p_WG``, m.
    """
    s_ = np.asarray(x, dtype=np.float64).reshape(-1)
    if s_.shape[0] < 6:
        raise InvalidInputError(f"arena.observation: state needs 6 entries [x, y, θ, v_x, v_y, ω], got {s_.shape}")
    c, s = math.cos(s_[2]), math.sin(s_[2])
    g = np.asarray(goal_xy, dtype=np.float64) - s_[:2]
    hz = np.asarray(HAZARD.center) - s_[:2]
    return np.array(
        [
            s_[0],
            s_[1],
            c,
            s,
            s_[3],
            s_[4],
            s_[5],
            c * g[0] + s * g[1],
            -s * g[0] + c * g[1],
            c * hz[0] + s * hz[1],
            -s * hz[0] + c * hz[1],
            hazard_distance(s_[:2]),
            *wall_distances(s_[:2]),
        ],
        dtype=np.float32,
    )
