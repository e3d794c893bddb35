"""How far a plant departs from its nominal model: the skid figures docs/DYNAMICS.md reports."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.core import InvalidInputError
from resdob.dynamics.disturbances import Wind
from resdob.dynamics.plants import PLANTS, ROBOTS
from resdob.dynamics.sysid import nominal_rollout, physical_nominal, rollout


@dataclass(frozen=True)
class Departure:
    """Plant vs nominal model under one constant command from rest.

    Attributes:
        robot: Robot name.
        command: The command held.
        duration_s: How long it was held.
        position_error_m: ‖p_plant − p_nominal‖ at the end.
        heading_error_rad: |θ_plant − θ_nominal| at the end (wrapped).
        max_abs_v_y: Largest plant side-slip velocity (m/s); the nominal has none.
        sideslip_rad: Largest ``atan(|v_y|/|v_x|)`` once ``|v_x| > 0.05`` m/s.
        yaw_rate_ratio: Plant yaw rate ω over the nominal's θ̇ at the end.
        speed_ratio: Plant v_x over the nominal's at the end.
        lateral_accel: ``|v_x·ω|`` of the plant at the end (m/s²): what the turn asks of the ground.
    """

    robot: str
    command: tuple[float, float]
    duration_s: float
    position_error_m: float
    heading_error_rad: float
    max_abs_v_y: float
    sideslip_rad: float
    yaw_rate_ratio: float
    speed_ratio: float
    lateral_accel: float

    def format(self) -> str:
        """One line for docs and the CLI."""
        return (
            f"{self.robot:5s} u=({self.command[0]:+.3g}, {self.command[1]:+.3g}) {self.duration_s:.1f}s: "
            f"pos err {self.position_error_m:.3f} m, heading err {self.heading_error_rad:.3f} rad, "
            f"max|v_y| {self.max_abs_v_y:.3f} m/s, sideslip {self.sideslip_rad:.3f} rad, "
            f"ω/θ̇_nom {self.yaw_rate_ratio:.3f}, v_x ratio {self.speed_ratio:.3f}, "
            f"|v_x·ω| {self.lateral_accel:.2f} m/s²"
        )


def departure(
    robot: str,
    command: tuple[float, float],
    *,
    duration_s: float = 2.0,
    dt_s: float = 0.01,
    nominal: Any | None = None,
    wind: Wind | None = None,
) -> Departure:
    """Hold ``command`` from rest on the plant and on ``nominal`` (default: the
    exact-parameter :func:`~resdob.dynamics.sysid.physical_nominal`) and compare."""
    if robot not in ROBOTS:
        raise InvalidInputError(f"departure: unknown robot {robot!r}")
    nominal = nominal if nominal is not None else physical_nominal(robot)
    steps = max(1, round(duration_s / dt_s))
    cmds = np.tile(np.asarray(command, dtype=np.float64), (steps, 1))
    truth = rollout(PLANTS[robot](wind=wind), cmds, dt_s).x_next
    model = nominal_rollout(nominal, cmds, dt_s, substeps=4).x_next
    end_t, end_m = truth[-1], model[-1]
    moving = np.abs(truth[:, 3]) > 0.05
    slip = np.arctan2(np.abs(truth[moving, 4]), np.abs(truth[moving, 3]))
    theta_dot_nom = float((nominal.f(end_m) + nominal.g(end_m) @ cmds[-1])[2])
    return Departure(
        robot=robot,
        command=(float(command[0]), float(command[1])),
        duration_s=steps * dt_s,
        position_error_m=float(np.linalg.norm(end_t[:2] - end_m[:2])),
        heading_error_rad=float(abs((end_t[2] - end_m[2] + np.pi) % (2 * np.pi) - np.pi)),
        max_abs_v_y=float(np.max(np.abs(truth[:, 4]))),
        sideslip_rad=float(np.max(slip)) if slip.size else 0.0,
        yaw_rate_ratio=float(end_t[5] / theta_dot_nom) if abs(theta_dot_nom) > 1e-9 else float("nan"),
        speed_ratio=float(end_t[3] / end_m[3]) if abs(end_m[3]) > 1e-9 else float("nan"),
        lateral_accel=float(abs(end_t[3] * end_t[5])),
    )


SCENARIOS: dict[str, dict[str, tuple[float, float]]] = {
    "point": {"slow turn": (0.2, 0.2), "fast straight": (1.0, 0.0), "fast turn": (1.0, 1.0)},
    "car": {"slow turn": (0.2, 0.25), "fast straight": (1.0, 1.0), "fast turn": (1.0, 0.5)},
    "f110": {"slow turn": (0.5, 0.1), "fast straight": (3.0, 0.0), "fast turn": (3.0, 0.2696)},
}
"""The manoeuvres reported in docs/DYNAMICS.md, per robot (the F1/10's fast turn at its servo lock, tan 0.263)."""


def departure_table(duration_s: float = 2.0) -> list[tuple[str, Departure]]:
    """Every scenario of :data:`SCENARIOS`, as ``(name, Departure)``."""
    return [
        (name, departure(robot, cmd, duration_s=duration_s))
        for robot, scenarios in SCENARIOS.items()
        for name, cmd in scenarios.items()
    ]
