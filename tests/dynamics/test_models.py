"""Model files: Pinocchio and Drake load the same URDF and agree on its dynamics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from resdob.core import InvalidInputError
from resdob.dynamics import (
    PLANTS,
    ROBOTS,
    STEER_LIMIT_RAD,
    CarParams,
    F110Params,
    PointParams,
    model_path,
    pinocchio_model,
)
from resdob.dynamics.sysid import excitation
from tests.dynamics.drake_helpers import drake_plant, drake_rollout

PARAMS = {"point": PointParams(), "car": CarParams(), "f110": F110Params()}


def test_model_path() -> None:
    for robot in ROBOTS:
        path = model_path(robot)
        assert path.is_file() and path.suffix == ".urdf"
    with pytest.raises(InvalidInputError, match="unknown robot"):
        model_path("quadrotor")


@pytest.mark.parametrize("robot", ROBOTS)
def test_planar_base_mass_and_com(robot: str) -> None:
    model = pinocchio_model(robot)
    assert model.nq == 4 and model.nv == 3, "planar base: x, y prismatic + continuous yaw (cos, sin)"
    assert [model.names[i] for i in range(1, 4)] == ["x", "y", "yaw"]
    data = model.createData()
    q = pin.neutral(model)
    mass = pin.computeTotalMass(model)
    assert mass == pytest.approx(PARAMS[robot].mass, rel=1e-12)
    # The centre of mass sits on the yaw axis (base origin), so wind acts there without a torque.
    com = pin.centerOfMass(model, data, q)
    np.testing.assert_allclose(com[:2], 0.0, atol=1e-12)


def test_f110_matches_f1tenth_parameters() -> None:
    model = pinocchio_model("f110")
    m = pin.crba(model, model.createData(), pin.neutral(model))
    p = F110Params()
    assert (p.mass, p.l_f, p.l_r, p.inertia_z, p.mu, p.c_sf, p.c_sr) == (
        3.74,
        0.15875,
        0.17145,
        0.04712,
        1.0489,
        4.718,
        5.4562,
    )
    assert (p.steer_max, p.steer_rate_max) == (STEER_LIMIT_RAD, 3.2)
    assert m[2, 2] == pytest.approx(0.04712, rel=1e-9)


@pytest.mark.parametrize("robot", ROBOTS)
def test_pinocchio_and_drake_agree_on_dynamics(robot: str) -> None:
    """Mass matrix and forward dynamics at random states and forces, same file, both engines."""
    model = pinocchio_model(robot)
    data = model.createData()
    plant = drake_plant(robot)
    ctx = plant.CreateDefaultContext()
    port = plant.get_applied_generalized_force_input_port()
    rng = np.random.default_rng(7)
    for _ in range(10):
        x, y, th = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)
        v = rng.normal(size=3)
        tau = rng.normal(size=3)
        q_pin = np.array([x, y, np.cos(th), np.sin(th)])
        plant.SetPositions(ctx, [x, y, th])
        plant.SetVelocities(ctx, v)
        port.FixValue(ctx, tau)
        np.testing.assert_allclose(pin.crba(model, data, q_pin), plant.CalcMassMatrix(ctx), atol=1e-12)
        a_pin = pin.aba(model, data, q_pin, v, tau)
        a_drake = plant.EvalTimeDerivatives(ctx).CopyToVector()[3:]
        np.testing.assert_allclose(a_pin, a_drake, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("robot", ROBOTS)
def test_pinocchio_plant_and_drake_integrate_alike(robot: str) -> None:
    """The Pinocchio plant and a Drake rollout of the same file + force law give the same trajectory."""
    dt = 0.02
    commands = excitation(robot, 100, dt, seed=3, hold_s=(0.3, 0.6))
    x0 = np.array([0.3, -0.2, 0.5, 0.0, 0.0, 0.0])
    plant = PLANTS[robot]()
    substep = plant.config.max_substep_s
    plant.reset(x0)
    ours = np.array([plant.step(u, int(dt * 1e9)) for u in commands])
    same_integrator = drake_rollout(robot, PARAMS[robot], x0, commands, dt, substep, use_simulator=False)
    np.testing.assert_allclose(ours, same_integrator, atol=1e-9)
    drake_rk3 = drake_rollout(robot, PARAMS[robot], x0, commands, dt, substep, use_simulator=True)
    pos_err = np.max(np.linalg.norm(ours[:, :2] - drake_rk3[:, :2], axis=1))
    vel_err = np.max(np.abs(ours[:, 3:] - drake_rk3[:, 3:]))
    travelled = np.sum(np.linalg.norm(np.diff(ours[:, :2], axis=0), axis=1))
    assert travelled > 0.3, "the test trajectory must actually move"
    # Semi-implicit Euler vs Drake's error-controlled RK3 over 2 s: first-order integrator difference only.
    assert pos_err < 0.01 and vel_err < 0.05, f"{robot}: position error {pos_err:.2e} m, velocity {vel_err:.2e}"


def _frame_xy(model, name: str) -> np.ndarray:
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    return np.array(data.oMf[model.getFrameId(name)].translation[:2])


def test_model_file_geometry_matches_the_force_laws() -> None:
    car, f110 = pinocchio_model("car"), pinocchio_model("f110")
    c, f = CarParams(), F110Params()
    np.testing.assert_allclose(_frame_xy(car, "wheel_left"), [0.0, c.track / 2], atol=1e-12)
    np.testing.assert_allclose(_frame_xy(car, "wheel_right"), [0.0, -c.track / 2], atol=1e-12)
    np.testing.assert_allclose(_frame_xy(car, "caster"), [c.caster_x, 0.0], atol=1e-12)
    np.testing.assert_allclose(_frame_xy(f110, "wheel_front_left")[0], f.l_f, atol=1e-12)
    np.testing.assert_allclose(_frame_xy(f110, "wheel_rear_right")[0], -f.l_r, atol=1e-12)
    point = pinocchio_model("point")
    assert pin.crba(point, point.createData(), pin.neutral(point))[2, 2] == pytest.approx(PointParams().yaw_inertia)


@pytest.mark.parametrize("robot", ROBOTS)
def test_drake_loads_geometry_with_scene_graph(robot: str) -> None:
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, time_step=0.002)
    Parser(plant).AddModels(str(model_path(robot)))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    assert inspector.num_geometries() >= 1
    assert plant.num_positions() == 3 and plant.num_velocities() == 3
