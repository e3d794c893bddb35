"""The Drake world on its own: contact between free bodies, kinematic bodies, validation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from resdob.core import InvalidInputError
from resdob.sim.robots import make_robot
from resdob.sim.world import BodySpec, DrakeWorld, RobotBodySpec


def _push(qv, t):
    return (1.0 - 2.0 * qv[3], 0.0, 0.0)  # speed servo towards 0.5 m/s along +x


def test_robot_pushes_a_free_body_and_momentum_flows():
    world = DrakeWorld(RobotBodySpec("r", 0.1, 1.0, 0.005), (BodySpec("v", "sphere", 0.1, 0.5, (0.0, 0.0)),))
    world.reset(np.zeros(3), np.array([[0.5, 0.0, 0.0]]))
    for _ in range(100):
        world.step(_push, 10)
    q, _ = world.body_qv()
    assert q[0, 0] > 0.6 and abs(q[0, 1]) < 1e-9  # pushed straight ahead
    assert world.robot_qv()[0] < q[0, 0] - 0.19  # never passes through it


def test_kinematic_body_does_not_yield():
    world = DrakeWorld(RobotBodySpec("r", 0.1, 1.0, 0.005), (BodySpec("p", "sphere", 0.2, 1000.0, kinematic=True),))
    world.reset(np.zeros(3), np.array([[0.5, 0.0, 0.0]]))
    hold = (np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3)))
    for _ in range(100):
        world.step(_push, 10, lambda t: hold)
    q, _ = world.body_qv()
    np.testing.assert_allclose(q[0], [0.5, 0.0, 0.0], atol=1e-3)
    assert world.robot_qv()[0] < 0.5 - 0.3 + 2e-3


def test_model_file_robot_and_mass_check():
    robot = make_robot("car")
    world = DrakeWorld(robot.body)
    assert world.nq == 3  # the file's wheels are welded: only x, y, yaw move
    wrong = dataclasses.replace(robot.body, mass=2.0)
    with pytest.raises(InvalidInputError, match="mass"):
        DrakeWorld(wrong)


def test_bad_world_input():
    with pytest.raises(InvalidInputError):
        DrakeWorld(RobotBodySpec("r", 0.1, 1.0, 0.005), solver="pgs")
    with pytest.raises(InvalidInputError):
        DrakeWorld(RobotBodySpec("r", 0.1, 1.0, 0.005), (BodySpec("v", "cone", 0.1, 0.5),))
    with pytest.raises(InvalidInputError):
        make_robot("drone")
