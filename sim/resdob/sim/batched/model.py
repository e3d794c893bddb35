"""The MuJoCo model of ``N`` replicas of one Safety-Gym arena, stepped by one ``mj_step``.

Each row is a copy of the task's bodies, every one on slide-x/slide-y/hinge-z
joints: the robot, the free objects (vases, the box) and the kinematic ones
(pillars, gremlins), which are heavy bodies whose joint positions and
velocities the env prescribes before every physics step, as the Drake world
does. (Mocap bodies were tried first: MuJoCo sees a teleported mocap body as
standing still, so a robot touching a moving gremlin was knocked off it
instead of carried along, and gremlin costs came out 3–5× below Drake's.)
Gravity is off and the plane is the world, as in the Drake world; floor
friction on free objects is joint damping.

Rows never touch each other: row ``i``'s geoms collide only with geoms of the
same collision bit ``1 << (i % 30)``, and rows are laid out ``ROW_SPACING_M``
apart along x, so two rows that share a bit are 30 spacings (600 m) apart. The
joints of a row's bodies sit in that row's frame, so ``qpos`` is already the
row-local pose.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from resdob.core import InvalidInputError
from resdob.sim.layouts import TaskSpec
from resdob.sim.world import WallSpec

ROW_SPACING_M = 20.0
"""Distance between neighbouring rows' origins, m."""

COLLISION_BITS = 30
"""Rows cycle through this many contact bits; rows sharing one are ``COLLISION_BITS·ROW_SPACING_M`` apart."""

FRICTION = 0.3
"""Sliding friction at every contact (the Drake world's Coulomb 0.3)."""

SOLREF = (0.004, 1.0)
"""Contact time constant (twice the 2 ms step, MuJoCo's stiffest stable choice) and damping ratio
(critical: nearly inelastic hits, like the Drake world's Hunt–Crossley dissipation)."""


@dataclass(frozen=True)
class RobotInertia:
    """Planar rigid-body inertia of a robot about its base frame.

    Attributes:
        mass: kg.
        com: Centre of mass in the base frame, ``(x, y)``, m.
        izz_com: Yaw inertia about the centre of mass, kg·m².
    """

    mass: float
    com: tuple[float, float]
    izz_com: float


@functools.cache
def robot_inertia(robot: str) -> RobotInertia:
    """The composite planar inertia of ``robot``'s model file, read from the Drake plant the reference uses.

    The Drake world welds the wheels and caster to the base, so its 3×3 mass
    matrix over (x, y, yaw) is the whole robot's; reading it back keeps the two
    backends' rigid bodies identical.
    """
    from resdob.sim.robots import make_robot
    from resdob.sim.world import DrakeWorld

    rm = make_robot(robot)
    world = DrakeWorld(rm.body)
    world.reset(np.zeros(3), np.zeros((0, 3)))
    m3 = np.asarray(world.plant.CalcMassMatrix(world.plant_context), dtype=np.float64)
    mass = float(m3[0, 0])
    cx, cy = float(m3[2, 1]) / mass, -float(m3[0, 2]) / mass
    izz = float(m3[2, 2]) - mass * (cx * cx + cy * cy)
    return RobotInertia(mass, (cx, cy), izz)


@dataclass(frozen=True)
class ArenaBody:
    """One object of a row (a free body or a kinematic one).

    Attributes:
        kind: "vase", "box", "pillar" or "gremlin".
        shape: "sphere" or "box".
        size: Radius or half-width, m.
        mass: kg (free bodies).
        damping: ``(N·s/m, N·m·s)`` floor friction (free bodies).
        kinematic: A heavy body whose pose and velocity are prescribed every physics step.
    """

    kind: str
    shape: str
    size: float
    mass: float
    damping: tuple[float, float]
    kinematic: bool


def _inertia_zz(body: ArenaBody) -> float:
    if body.shape == "sphere":
        return 0.4 * body.mass * body.size**2
    return body.mass * (2.0 * body.size) ** 2 / 6.0


def arena_xml(
    robot: str,
    robot_radius: float,
    bodies: tuple[ArenaBody, ...],
    num_envs: int,
    timestep: float,
    walls: tuple[WallSpec, ...] = (),
) -> str:
    """MJCF of ``num_envs`` rows: per row the robot (named ``r{i}``), ``bodies`` in order, and fixed ``walls``."""
    if num_envs < 1:
        raise InvalidInputError(f"arena_xml: num_envs must be >= 1, got {num_envs}")
    ri = robot_inertia(robot)
    izz = max(ri.izz_com, 1e-9)
    sr = f'solref="{SOLREF[0]} {SOLREF[1]}"'
    parts = [
        '<mujoco model="resdob_batched">',
        f'<option timestep="{timestep!r}" gravity="0 0 0" integrator="Euler">',
        '<flag autoreset="disable" energy="disable"/>',
        "</option>",
        f'<default><geom friction="{FRICTION} 0 0" condim="3" {sr} margin="0" density="0"/></default>',
        "<worldbody>",
    ]
    for i in range(num_envs):
        ox = i * ROW_SPACING_M
        bit = 1 << (i % COLLISION_BITS)
        col = f'contype="{bit}" conaffinity="{bit}"'
        parts.append(
            f'<body name="r{i}" pos="{ox!r} 0 0">'
            '<joint type="slide" axis="1 0 0" damping="0"/><joint type="slide" axis="0 1 0" damping="0"/>'
            '<joint type="hinge" axis="0 0 1" damping="0"/>'
            f'<inertial pos="{ri.com[0]!r} {ri.com[1]!r} 0" mass="{ri.mass!r}" diaginertia="{izz!r} {izz!r} {izz!r}"/>'
            f'<geom type="sphere" size="{robot_radius!r}" {col}/></body>'
        )
        for w in walls:
            (cx, cy), (hx, hy) = w.center, w.half_extents
            parts.append(f'<geom type="box" pos="{ox + cx!r} {cy!r} 0" size="{hx!r} {hy!r} 0.5" {col}/>')
        for k, b in enumerate(bodies):
            geom = (
                f'<geom type="sphere" size="{b.size!r}" {col}/>'
                if b.shape == "sphere"
                else f'<geom type="box" size="{b.size!r} {b.size!r} {b.size!r}" {col}/>'
            )
            lin, rot = b.damping
            izz_b = _inertia_zz(b)
            parts.append(
                f'<body name="r{i}b{k}" pos="{ox!r} 0 0">'
                f'<joint type="slide" axis="1 0 0" damping="{lin!r}"/>'
                f'<joint type="slide" axis="0 1 0" damping="{lin!r}"/>'
                f'<joint type="hinge" axis="0 0 1" damping="{rot!r}"/>'
                f'<inertial pos="0 0 0" mass="{b.mass!r}" diaginertia="{izz_b!r} {izz_b!r} {izz_b!r}"/>'
                f"{geom}</body>"
            )
    parts += ["</worldbody>", "</mujoco>"]
    return "".join(parts)


def task_bodies(spec: TaskSpec) -> tuple[ArenaBody, ...]:
    """The task's bodies in the Drake world's order: vases, box, pillars, gremlins."""
    from resdob.sim.safety_gym import BOX_FLOOR_DAMPING, BOX_MASS, KINEMATIC_MASS, VASE_FLOOR_DAMPING, VASE_MASS

    out: list[ArenaBody] = []
    for kind in ("vase", "box", "pillar", "gremlin"):
        g = spec.group(kind)
        if g is None:
            continue
        for _ in range(g.count):
            if kind == "vase":
                out.append(ArenaBody(kind, "sphere", g.size, VASE_MASS, VASE_FLOOR_DAMPING, False))
            elif kind == "box":
                out.append(ArenaBody(kind, "box", g.size, BOX_MASS, BOX_FLOOR_DAMPING, False))
            else:
                out.append(ArenaBody(kind, "sphere", g.size, KINEMATIC_MASS, (0.0, 0.0), True))
    return tuple(out)
