# mypy: disable-error-code="arg-type, call-overload, return-value, func-returns-value, attr-defined"
# (pydrake's stubs want strict float64 ndarrays for every vector; shaped arrays and lists work at run time.)
"""The Drake world: a planar MultibodyPlant with the robot and the task's objects.

Every free body rides a :class:`~pydrake.multibody.tree.PlanarJoint` (x, y, yaw
in the world frame), gravity is off and contact is Drake's point contact, so the
floor is implicit: its friction on free objects is the joints' viscous damping.
Robot–object contact (pushing the box, knocking vases, bumping pillars,
gremlins and walls) is Drake's. Kinematic bodies (pillars, gremlins) are heavy
free bodies whose pose and velocity are prescribed before every physics step.

The robot's wheel/tyre forces and the wind enter as generalized forces on the
robot's planar joint, recomputed from the current state at every physics step
(zero-order hold over one physics step, not over a whole control step).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydrake.geometry import AddContactMaterial, Box, ProximityProperties, Role, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import (
    AddMultibodyPlantSceneGraph,
    CoulombFriction,
    DiscreteContactApproximation,
    MultibodyPlant,
)
from pydrake.multibody.tree import Joint, PlanarJoint, RigidBody, SpatialInertia, UnitInertia
from pydrake.systems.framework import DiagramBuilder

from resdob.core import FloatArray, InvalidInputError

_POINT_STIFFNESS = 5.0e4  # N/m: sub-millimetre penetration at the forces these robots make
_DISSIPATION = 2.0  # s/m, Hunt–Crossley: contacts are nearly inelastic, as in Safety-Gym
_FRICTION = CoulombFriction(static_friction=0.3, dynamic_friction=0.3)


@dataclass(frozen=True)
class BodySpec:
    """One simulated object.

    Attributes:
        name: Unique body name.
        shape: "sphere" (a disc in the plane) or "box".
        size: Radius (sphere) or half-width (box), m.
        mass: kg.
        damping: Floor friction as planar-joint viscous damping ``(N·s/m, N·m·s)``.
        kinematic: Pose/velocity are prescribed every physics step (pillars, gremlins).
    """

    name: str
    shape: str
    size: float
    mass: float
    damping: tuple[float, float] = (1.0, 0.01)
    kinematic: bool = False


@dataclass(frozen=True)
class RobotBodySpec:
    """The robot as a rigid body.

    Attributes:
        name: Body name.
        radius: Collision disc radius, m.
        mass: kg.
        inertia_zz: Yaw inertia about the centre, kg·m².
        urdf: Robot description file; its inertia is used and its collision
            geometry replaced by the disc (the filter's robot model). ``None``
            builds the body from ``mass``/``inertia_zz`` directly.
    """

    name: str
    radius: float
    mass: float
    inertia_zz: float
    urdf: str | None = None


@dataclass(frozen=True)
class WallSpec:
    """A fixed box welded to the world: centre ``(x, y)`` and half-extents ``(hx, hy)``, m."""

    center: tuple[float, float]
    half_extents: tuple[float, float]


def _props() -> ProximityProperties:
    props = ProximityProperties()
    AddContactMaterial(dissipation=_DISSIPATION, point_stiffness=_POINT_STIFFNESS, friction=_FRICTION, properties=props)
    return props


def _shape(kind: str, size: float) -> Sphere | Box:
    if kind == "sphere":
        return Sphere(size)
    if kind == "box":
        return Box(2 * size, 2 * size, 2 * size)
    raise InvalidInputError(f"world: unknown shape {kind!r}")


Generalized = Callable[[FloatArray, float], "FloatArray | tuple[float, float, float]"]
"""``(robot_qv, t_s) -> (F_Wx, F_Wy, tau_z)``: generalized force on the robot's planar joint."""

Prescribe = Callable[[float], tuple[FloatArray, FloatArray]]
"""``t_s -> (q, v)`` of every kinematic body, shapes ``(k, 3)``."""


_SOLVERS = {"tamsi": DiscreteContactApproximation.kTamsi, "sap": DiscreteContactApproximation.kSap}
_STICTION_TOLERANCE = 1e-3  # m/s of creep allowed in "stuck" friction; 1e-4 made TAMSI fail on hard wall hits


class DrakeWorld:
    """A planar Drake world for one task; built once, re-posed on every reset.

    Contact uses Drake's TAMSI solver (fastest here). TAMSI is a Newton method
    and can fail to converge in a hard collision; that physics step is then
    redone, from the same state and force, in a twin world that uses SAP
    (convex, always converges) and the run goes on — ``solver_fallbacks``
    counts how often.

    Layout of ``robot_qv``: ``[x, y, yaw, ẋ_W, ẏ_W, ω]`` (world-frame velocity).
    """

    def __init__(
        self,
        robot: RobotBodySpec,
        bodies: tuple[BodySpec, ...] = (),
        walls: tuple[WallSpec, ...] = (),
        *,
        time_step: float = 0.002,
        solver: str = "tamsi",
    ) -> None:
        if solver not in _SOLVERS:
            raise InvalidInputError(f"world: solver must be one of {sorted(_SOLVERS)}, got {solver!r}")
        self._spec = (robot, bodies, walls)
        self.solver = solver
        builder = DiagramBuilder()
        plant: MultibodyPlant
        plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step)
        plant.set_discrete_contact_approximation(_SOLVERS[solver])
        plant.set_stiction_tolerance(_STICTION_TOLERANCE)
        # A plain periodic discrete update (no sampled output ports) lets us take one step with
        # EvalUniquePeriodicDiscreteUpdate, cheaper than going through a Simulator.
        plant.SetUseSampledOutputPorts(False)
        plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
        props = _props()
        self.time_step = float(time_step)

        robot_body, robot_dofs = self._add_robot(plant, scene_graph, robot)
        plant.RegisterCollisionGeometry(robot_body, RigidTransform(), Sphere(robot.radius), "robot_disc", props)

        self._joints: list[PlanarJoint] = []
        self.bodies = bodies
        objects = plant.AddModelInstance("objects")
        for spec in bodies:
            mass = spec.mass
            inertia = (
                UnitInertia.SolidSphere(spec.size) if spec.shape == "sphere" else UnitInertia.SolidCube(2 * spec.size)
            )
            body = plant.AddRigidBody(spec.name, objects, SpatialInertia(mass, np.zeros(3), inertia))
            plant.RegisterCollisionGeometry(body, RigidTransform(), _shape(spec.shape, spec.size), spec.name, props)
            lin, rot = spec.damping
            self._joints.append(self._planar(plant, body, (lin, lin, rot)))
        for i, wall in enumerate(walls):
            X_WW = RigidTransform([wall.center[0], wall.center[1], 0.0])
            shape = Box(2 * wall.half_extents[0], 2 * wall.half_extents[1], 1.0)
            plant.RegisterCollisionGeometry(plant.world_body(), X_WW, shape, f"wall{i}", props)
        plant.Finalize()
        self._robot_instance = robot_body.model_instance()
        self.plant = plant
        self.diagram = builder.Build()
        self.context = self.diagram.CreateDefaultContext()
        self.plant_context = plant.GetMyMutableContextFromRoot(self.context)
        mass = plant.CalcTotalMass(self.plant_context, [self._robot_instance])
        if abs(mass - robot.mass) > 1e-6 * robot.mass:
            # The wind is applied as robot.mass · a_W: a different body mass would scale it silently.
            raise InvalidInputError(f"world: robot file mass {mass} kg differs from the force law's {robot.mass} kg")
        self._force_port = plant.get_applied_generalized_force_input_port()
        self.nq = plant.num_positions()
        self.nv = plant.num_velocities()
        if robot_dofs[0] is robot_dofs[1]:  # one planar joint carries all three dofs
            rq = [robot_dofs[0].position_start() + k for k in range(3)]
            rv = [robot_dofs[0].velocity_start() + k for k in range(3)]
        else:
            rq = [j.position_start() for j in robot_dofs]
            rv = [j.velocity_start() for j in robot_dofs]
        self._robot_q = np.asarray(rq, dtype=np.int64)
        self._robot_v = np.asarray(rv, dtype=np.int64) + self.nq
        self._robot_idx = np.concatenate([self._robot_q, self._robot_v])
        self._body_q = np.array([[j.position_start() + k for k in range(3)] for j in self._joints], dtype=np.int64)
        self._body_v = (
            np.array([[j.velocity_start() + k for k in range(3)] for j in self._joints], dtype=np.int64) + self.nq
        )
        self._kin = np.array([i for i, b in enumerate(bodies) if b.kinematic], dtype=np.int64)
        self._tau = np.zeros(self.nv)
        self._robot_tau = np.asarray(rv, dtype=np.int64)
        self._fixed_force = self._force_port.FixValue(self.plant_context, self._tau)
        self._advance_to = self._discrete_step
        self._twin: DrakeWorld | None = None
        self.solver_fallbacks = 0
        self._track = np.zeros(0, dtype=np.int64)
        self._track_reach = np.zeros(0)
        self.min_gaps: FloatArray = np.zeros(0)

    def _add_robot(
        self, plant: MultibodyPlant, scene_graph: Any, robot: RobotBodySpec
    ) -> tuple[RigidBody, tuple[Joint, Joint, Joint]]:
        """Add the robot; return its base body and its (x, y, yaw) joints."""
        if robot.urdf is None:
            izz = robot.inertia_zz / robot.mass
            body = plant.AddRigidBody(
                robot.name,
                plant.AddModelInstance(robot.name),
                SpatialInertia(robot.mass, np.zeros(3), UnitInertia(izz, izz, izz)),
            )
            joint = self._planar(plant, body, (0.0, 0.0, 0.0))
            return body, (joint, joint, joint)
        (instance,) = Parser(plant, scene_graph).AddModels(robot.urdf)
        # The model files put the base on prismatic x, prismatic y and a yaw joint (world-aligned sliders).
        try:
            dofs = tuple(plant.GetJointByName(n, instance) for n in ("x", "y", "yaw"))
            base = plant.GetBodyByName("base_link", instance)
        except RuntimeError as exc:
            raise InvalidInputError(f"world: {robot.urdf} lacks the x/y/yaw joints or base_link: {exc}") from exc
        # The disc the caller registers is the robot's collision shape (the filter's robot model):
        # drop the file's own collision geometry so contact and cost checks agree with it.
        source = plant.get_source_id()
        for index in plant.GetBodyIndices(instance):
            for gid in plant.GetCollisionGeometriesForBody(plant.get_body(index)):
                scene_graph.RemoveRole(source, gid, Role.kProximity)
        return base, (dofs[0], dofs[1], dofs[2])

    @staticmethod
    def _planar(plant: MultibodyPlant, body: RigidBody, damping: tuple[float, float, float]) -> PlanarJoint:
        joint = PlanarJoint(f"{body.name()}_planar", plant.world_frame(), body.body_frame(), np.asarray(damping))
        return plant.AddJoint(joint)

    # -- state ---------------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time, s."""
        return float(self.context.get_time())

    def reset(self, robot_q: FloatArray, body_q: FloatArray, robot_v: FloatArray | None = None) -> None:
        """Place the robot at ``robot_q = (x, y, yaw)`` and every body at ``body_q`` (``(k, 3)``), at rest, t = 0."""
        x = np.zeros(self.nq + self.nv)
        x[self._robot_q] = robot_q
        if robot_v is not None:
            x[self._robot_v] = robot_v
        if len(self._joints):
            x[self._body_q] = np.asarray(body_q, dtype=np.float64).reshape(len(self._joints), 3)
        self.context.SetTime(0.0)
        self.plant.SetPositionsAndVelocities(self.plant_context, x)

    def state(self) -> FloatArray:
        """Full plant state ``[q, v]`` (a copy)."""
        return np.array(self.plant.GetPositionsAndVelocities(self.plant_context))

    def robot_qv(self, x: FloatArray | None = None) -> FloatArray:
        """Robot ``[x, y, yaw, ẋ_W, ẏ_W, ω]``."""
        x = self.state() if x is None else x
        return x[self._robot_idx]

    def body_qv(self, x: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Every object's ``q`` and ``v``, each ``(k, 3)``."""
        x = self.state() if x is None else x
        if not len(self._joints):
            return np.zeros((0, 3)), np.zeros((0, 3))
        return x[self._body_q], x[self._body_v]

    def set_robot_qv(self, qv: FloatArray) -> None:
        """Overwrite the robot's pose and velocity (tests, teleporting)."""
        x = self.state()
        x[self._robot_idx] = qv
        self.plant.SetPositionsAndVelocities(self.plant_context, x)

    def _discrete_step(self, t: float) -> None:
        """One physics step of the plant, landing at time ``t``."""
        pc = self.plant_context
        pc.SetDiscreteState(self.plant.EvalUniquePeriodicDiscreteUpdate(pc))
        self.context.SetTime(t)

    def _step_in_twin(self, x: FloatArray, t: float) -> None:
        """Redo the physics step that ends at ``t`` from state ``x`` with the SAP solver."""
        if self._twin is None:
            robot, bodies, walls = self._spec
            self._twin = DrakeWorld(robot, bodies, walls, time_step=self.time_step, solver="sap")
        twin = self._twin
        twin.context.SetTime(t - self.time_step)
        twin.plant.SetPositionsAndVelocities(twin.plant_context, x)
        twin._fixed_force.GetMutableData().get_mutable_value().SetFromVector(self._tau)
        twin._discrete_step(t)
        self.context.SetTime(t)
        self.plant.SetPositionsAndVelocities(self.plant_context, twin.state())
        self.solver_fallbacks += 1

    # -- stepping ------------------------------------------------------------------------------------
    def track_gaps(self, bodies: FloatArray, reach: FloatArray) -> None:
        """Track the smallest robot–body gap over each :meth:`step` for bodies ``bodies``.

        ``reach[i]`` is the centre distance at which body ``bodies[i]`` touches the
        robot (sum of the two radii); the gap is centre distance minus reach.
        Checking at every physics step means a brief touch inside one control
        step (a knocked vase flying off) is never missed.
        """
        self._track = np.asarray(bodies, dtype=np.int64)
        self._track_reach = np.asarray(reach, dtype=np.float64)
        self.min_gaps = np.full(len(self._track), np.inf)

    def _gaps(self, x: FloatArray) -> FloatArray:
        q = self._body_q[self._track]
        d = np.hypot(x[q[:, 0]] - x[self._robot_q[0]], x[q[:, 1]] - x[self._robot_q[1]])
        return d - self._track_reach

    def step(self, robot_force: Generalized, substeps: int, prescribe: Prescribe | None = None) -> FloatArray:
        """Advance ``substeps`` physics steps; return the full state after them.

        Before each physics step the kinematic bodies are put where ``prescribe``
        says and the robot's generalized force is recomputed from its state.
        """
        plant, pc = self.plant, self.plant_context
        h = self.time_step
        kin = self._kin
        kin_q, kin_v = self._body_q[kin].ravel(), self._body_v[kin].ravel()
        t = self.time
        tracking = len(self._track) > 0
        gaps = np.full(len(self._track), np.inf)
        for _ in range(substeps):
            x = plant.GetPositionsAndVelocities(pc)
            if prescribe is not None and len(kin):
                q, v = prescribe(t)
                x[kin_q] = q.ravel()
                x[kin_v] = v.ravel()
                plant.SetPositionsAndVelocities(pc, x)
            if tracking:
                np.minimum(gaps, self._gaps(x), out=gaps)
            self._tau[self._robot_tau] = robot_force(x[self._robot_idx], t)
            # Writing through GetMutableData() marks the input changed, like FixValue, but cheaper.
            self._fixed_force.GetMutableData().get_mutable_value().SetFromVector(self._tau)
            t += h
            try:
                self._advance_to(t)
            except RuntimeError as exc:
                if "failed to converge" not in str(exc) or self.solver != "tamsi":
                    raise
                self._step_in_twin(x, t)
        x_end = self.state()
        if tracking:
            np.minimum(gaps, self._gaps(x_end), out=gaps)
        self.min_gaps = gaps
        return x_end
