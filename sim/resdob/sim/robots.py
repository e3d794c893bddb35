"""The three robots as the sim drives them: body, force law, actuator state, nominal model.

Everything physical comes from :mod:`resdob.dynamics`: the model file (mass and
inertia), the pure force law ``law(params, v_x, v_y, ω, act, u) -> Wrench`` and
the identified nominal model. The sim adds only what a world needs: the
collision disc radius and the integration of the actuator state, which is
advanced with explicit Euler at every physics step alongside Drake's step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from resdob.core import InvalidInputError
from resdob.sim.world import RobotBodySpec

if TYPE_CHECKING:
    from resdob.dynamics import NominalModel

ROBOTS = ("point", "car", "f110")

ROBOT_RADIUS_M = {"point": 0.1, "car": 0.16, "f110": 0.29}
"""Collision (and filter) disc radius per robot, m: the Point's puck, and the discs that
circumscribe the Car's (0.25 × 0.2 m) and the F1/10's (0.5 × 0.26 m) chassis boxes."""


@dataclass(frozen=True)
class RobotModel:
    """One robot, ready to be put in a world.

    Attributes:
        kind: "point", "car" or "f110".
        body: Rigid body for the Drake world.
        nominal: The identified nominal model (no model error applied).
        law: ``law(params, v_x, v_y, ω, act, u) -> (F_x, F_y, τ_z, act_dot)`` in the body frame.
        params: The law's parameters.
        act_dim: Actuator state size.
    """

    kind: str
    body: RobotBodySpec
    nominal: NominalModel
    law: Callable[..., Any]
    params: Any
    act_dim: int

    @property
    def radius(self) -> float:
        """Collision disc radius, m."""
        return self.body.radius

    @property
    def mass(self) -> float:
        """kg."""
        return self.body.mass


def make_robot(kind: str, *, use_model_file: bool = True) -> RobotModel:
    """Build robot ``kind`` from the dynamics package (its model file, force law and nominal model).

    Args:
        kind: "point", "car" or "f110".
        use_model_file: Load the URDF (mass, inertia, base joints) from
            :func:`resdob.dynamics.model_path`; ``False`` builds a single rigid
            body from the force law's mass and inertia instead.

    Raises:
        InvalidInputError: Unknown robot.
    """
    from resdob.dynamics import (
        FORCE_LAWS,
        CarNominal,
        CarParams,
        F110Nominal,
        F110Params,
        PointNominal,
        PointParams,
        model_path,
    )

    if kind not in ROBOTS:
        raise InvalidInputError(f"make_robot: unknown robot {kind!r} (known: {', '.join(ROBOTS)})")
    urdf = str(model_path(kind)) if use_model_file else None
    radius = ROBOT_RADIUS_M[kind]
    params: Any
    nominal: NominalModel
    if kind == "point":
        params, nominal = PointParams(), PointNominal()
        izz = params.yaw_inertia
    elif kind == "car":
        params, nominal = CarParams(), CarNominal()
        izz = 0.5 * params.mass * radius**2  # used only without the model file
    else:
        params, nominal = F110Params(), F110Nominal()
        izz = params.inertia_z
    body = RobotBodySpec(kind, radius, params.mass, izz, urdf)
    return RobotModel(kind, body, nominal, FORCE_LAWS[kind], params, 2)


def initial_actuator(robot: RobotModel, v_x: float = 0.0, omega: float = 0.0) -> list[float]:
    """Steady actuator state of ``robot`` moving at ``v_x``, ``omega`` (from the dynamics package)."""
    from resdob.dynamics import INITIAL_ACTUATOR

    return [float(a) for a in INITIAL_ACTUATOR[robot.kind](robot.params, v_x, omega)]
