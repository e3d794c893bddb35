"""Plants: Plant protocol, true state derivative, low-speed agreement and high-speed skid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resdob.core import InvalidInputError, Plant
from resdob.dynamics import (
    PLANTS,
    ROBOTS,
    BatchPlant,
    CarPlant,
    CarPlantConfig,
    F110Params,
    F110Plant,
    F110PlantConfig,
    PointParams,
    PointPlant,
    PointPlantConfig,
    Wind,
    f110_wrench,
)
from resdob.dynamics.analysis import SCENARIOS, departure

COMMANDS = {"point": np.array([0.8, 0.6]), "car": np.array([0.9, 0.4]), "f110": np.array([2.0, 0.3])}


@pytest.mark.parametrize("robot", ROBOTS)
def test_plant_protocol_and_time(robot: str) -> None:
    plant = PLANTS[robot]()
    assert isinstance(plant, Plant)
    x0 = np.array([1.0, -2.0, 0.3, 0.0, 0.0, 0.0])
    plant.reset(x0, t_ns=5_000)
    np.testing.assert_allclose(plant.state, x0, atol=1e-15)
    assert plant.t_ns == 5_000
    x1 = plant.step(COMMANDS[robot], 20_000_000)
    assert x1.shape == (6,) and np.all(np.isfinite(x1))
    np.testing.assert_array_equal(x1, plant.state)
    assert plant.t_ns == 20_005_000
    assert x1[3] > 0.0, "a forward command accelerates the robot"


@pytest.mark.parametrize("robot", ROBOTS)
def test_plant_rejects_bad_input(robot: str) -> None:
    plant = PLANTS[robot]()
    name = plant.name
    with pytest.raises(InvalidInputError, match=rf"{name}.*control.*\(2,\).*\(3,\)"):
        plant.step(np.zeros(3), 1_000_000)
    with pytest.raises(InvalidInputError, match=rf"{name}.*non-finite"):
        plant.step(np.array([np.nan, 0.0]), 1_000_000)
    with pytest.raises(InvalidInputError, match="dt_ns"):
        plant.step(np.zeros(2), 0)
    with pytest.raises(InvalidInputError, match=rf"{name}.*\(6,\)"):
        plant.reset(np.zeros((2, 6)))
    with pytest.raises(InvalidInputError, match=rf"{name}.*non-finite"):
        plant.reset(np.array([0, 0, 0, np.inf, 0, 0]))
    with pytest.raises(InvalidInputError, match="actuator"):
        plant.reset(np.zeros(6), actuator=(0.0,))
    # A rejected call leaves the plant usable and unchanged.
    assert plant.t_ns == 0
    plant.step(np.zeros(2), 1_000_000)


def test_configs_validate() -> None:
    with pytest.raises(InvalidInputError):
        PointPlantConfig(max_substep_s=0.0)
    with pytest.raises(InvalidInputError):
        CarPlantConfig(max_substep_s=math.nan)
    with pytest.raises(InvalidInputError, match="mu"):
        PointParams(mu=-1.0)
    with pytest.raises(InvalidInputError, match="mass"):
        PointPlant(PointPlantConfig(params=PointParams(mass=2.0)))
    with pytest.raises(InvalidInputError, match="inertia_z"):
        F110Plant(F110PlantConfig(params=F110Params(inertia_z=0.05)))


@pytest.mark.parametrize("robot", ROBOTS)
def test_state_derivative_matches_a_short_step(robot: str) -> None:
    """ẋ_true from state_derivative equals (x(t+h) − x(t))/h for a tiny step (with wind)."""
    plant = PLANTS[robot](wind=Wind(1.0, 3.0, 0.4))
    u = COMMANDS[robot]
    plant.reset(np.zeros(6))
    for _ in range(30):
        plant.step(u, 10_000_000)
    x = plant.state
    xdot = plant.state_derivative(u)
    h_ns = 20_000
    x_next = plant.step(u, h_ns)
    fd = (x_next - x) / (h_ns * 1e-9)
    fd[2] = ((x_next[2] - x[2] + np.pi) % (2 * np.pi) - np.pi) / (h_ns * 1e-9)
    np.testing.assert_allclose(fd, xdot, rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("robot", ROBOTS)
def test_rest_stays_at_rest_without_wind_and_drifts_with_it(robot: str) -> None:
    plant = PLANTS[robot]()
    u0 = np.array([0.0, 0.0])
    for _ in range(50):
        x = plant.step(u0, 20_000_000)
    np.testing.assert_allclose(x, 0.0, atol=1e-12)
    windy = PLANTS[robot](wind=Wind(2.0, 0.0, 0.0))  # steady wind along +x_W
    for _ in range(50):
        x = windy.step(u0, 20_000_000)
    assert x[0] > 0.01 and abs(x[1]) < 1e-9


def test_servo_rate_limit_and_steer_limit_f110() -> None:
    p = F110Params()
    w = f110_wrench(p, 1.0, 0.0, 0.0, (0.0, 0.0), (1.0, 10.0))
    assert w.act_dot[0] == pytest.approx(p.steer_rate_max)
    plant = F110Plant()
    plant.reset(np.array([0, 0, 0, 1.0, 0, 0]))
    deltas = []
    for _ in range(40):
        plant.step(np.array([1.0, 10.0]), 10_000_000)
        deltas.append(plant.actuator_state[0])
    rates = np.diff(deltas) / 0.01
    assert np.max(rates) <= p.steer_rate_max + 1e-9
    assert max(deltas) <= p.steer_max + 1e-9 and max(deltas) > p.steer_max - 1e-3


# ---------------------------------------------------------------- nominal vs plant


@pytest.mark.parametrize(
    ("robot", "pos_tol", "vy_tol"),
    [("point", 0.03, 0.005), ("car", 0.03, 0.005), ("f110", 0.1, 0.03)],
)
def test_low_speed_close_to_nominal(robot: str, pos_tol: float, vy_tol: float) -> None:
    d = departure(robot, SCENARIOS[robot]["slow turn"])
    assert d.position_error_m < pos_tol, d.format()
    assert d.max_abs_v_y < vy_tol, d.format()
    assert abs(d.yaw_rate_ratio - 1.0) < 0.12, d.format()


@pytest.mark.parametrize(
    ("robot", "min_pos", "min_slip", "slip_gain"),
    # the F1/10 turns at its servo lock (±0.263 rad), which caps its lateral acceleration
    [("point", 0.08, 0.03, 3.0), ("car", 0.12, 0.05, 3.0), ("f110", 0.8, 0.08, 1.5)],
)
def test_high_speed_turn_departs_from_nominal(robot: str, min_pos: float, min_slip: float, slip_gain: float) -> None:
    slow = departure(robot, SCENARIOS[robot]["slow turn"])
    fast = departure(robot, SCENARIOS[robot]["fast turn"])
    assert fast.position_error_m > min_pos, fast.format()
    assert fast.sideslip_rad > min_slip, fast.format()
    assert fast.sideslip_rad > slip_gain * slow.sideslip_rad, (slow.format(), fast.format())


def test_f110_understeers_at_the_limit() -> None:
    fast = departure("f110", SCENARIOS["f110"]["fast turn"])
    assert fast.yaw_rate_ratio < 0.85, fast.format()


def test_car_skids_more_than_point() -> None:
    """Side-slip angle, absolute and per unit of lateral acceleration (v_x·ω), in full-speed turns."""
    point = departure("point", SCENARIOS["point"]["fast turn"])
    car = departure("car", SCENARIOS["car"]["fast turn"])
    assert car.sideslip_rad > point.sideslip_rad, (point.format(), car.format())
    assert car.sideslip_rad / car.lateral_accel > 1.5 * point.sideslip_rad / point.lateral_accel


def test_car_plant_config_substep_changes_little() -> None:
    """Halving the sub-step moves a 2 s trajectory by < 1 cm (integration is converged enough)."""
    u = COMMANDS["car"]
    a, b = CarPlant(), CarPlant(CarPlantConfig(max_substep_s=0.0005))
    for _ in range(100):
        xa, xb = a.step(u, 20_000_000), b.step(u, 20_000_000)
    assert np.linalg.norm(xa[:2] - xb[:2]) < 0.01


# ---------------------------------------------------------------- batched plant


@pytest.mark.parametrize("robot", ROBOTS)
def test_batch_plant_equals_single_plants(robot: str) -> None:
    n = 4
    rng = np.random.default_rng(11)
    x0 = rng.normal(size=(n, 6)) * [1.0, 1.0, 3.0, 0.5, 0.05, 0.5]
    lo, hi = (np.array([0.0, -0.4]), np.array([3.0, 0.4])) if robot == "f110" else (-np.ones(2), np.ones(2))
    commands = rng.uniform(lo, hi, size=(30, n, 2))
    wind = Wind(1.0, 3.0, 0.2)
    batch = BatchPlant(robot, n, wind=wind)
    batch.reset(x0, t_ns=7)
    singles = [PLANTS[robot](wind=wind) for _ in range(n)]
    for plant, x in zip(singles, x0):
        plant.reset(x, t_ns=7)
    for u in commands:
        xb = batch.step(u, 20_000_000)
        xs = np.array([p.step(u[i], 20_000_000) for i, p in enumerate(singles)])
        np.testing.assert_allclose(xb, xs, atol=1e-10)
    u = commands[0]
    np.testing.assert_allclose(
        batch.state_derivative(u), [p.state_derivative(u[i]) for i, p in enumerate(singles)], atol=1e-9
    )
    np.testing.assert_allclose(batch.actuator_state, [p.actuator_state for p in singles], atol=1e-9)
    assert batch.t_ns == singles[0].t_ns


def test_batch_plant_validates() -> None:
    batch = BatchPlant("point", 3)
    assert batch.step(np.array([0.5, 0.1]), 10_000_000).shape == (3, 6), "a (2,) command is broadcast"
    with pytest.raises(InvalidInputError, match=r"\(3, 2\)"):
        batch.step(np.zeros((2, 2)), 10_000_000)
    with pytest.raises(InvalidInputError, match="non-finite"):
        batch.step(np.full((3, 2), np.nan), 10_000_000)
    with pytest.raises(InvalidInputError, match="unknown robot"):
        BatchPlant("boat", 2)
    with pytest.raises(InvalidInputError, match="positive"):
        BatchPlant("car", 0)


def test_batch_plant_per_robot_wind_and_partial_reset() -> None:
    winds = [Wind(1.0, 2.0, 0.0), Wind(1.0, 2.0, math.pi), Wind.none()]
    batch = BatchPlant("point", 3, wind=winds)
    singles = [PointPlant(wind=w) for w in winds]
    u = np.array([0.3, 0.2])
    for _ in range(10):
        xb = batch.step(u, 20_000_000)
        xs = np.array([p.step(u, 20_000_000) for p in singles])
    np.testing.assert_allclose(xb, xs, atol=1e-10)
    np.testing.assert_allclose(batch.wind_acceleration_W(batch.t_ns)[1], winds[1].acceleration_W(batch.t_ns))
    # Restart robot 1 only, keeping the clock: the others are untouched.
    before = batch.state
    batch.reset(np.array([5.0, 5.0, 0.0, 0.0, 0.0, 0.0]), t_ns=None, indices=[1])
    after = batch.state
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])
    np.testing.assert_allclose(after[1], [5.0, 5.0, 0.0, 0.0, 0.0, 0.0])
    assert batch.t_ns == singles[0].t_ns
    with pytest.raises(InvalidInputError, match="indices"):
        batch.reset(np.zeros(6), indices=[3])
    with pytest.raises(InvalidInputError, match="Winds"):
        BatchPlant("point", 2, wind=[Wind.none()])


def test_divergence_raises_and_keeps_the_last_good_state() -> None:
    """A non-finite force (here injected: a broken law) raises and leaves the plant as before the step."""
    from resdob.dynamics import Wrench

    plant = CarPlant()
    plant.reset(np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0]))
    plant.step(np.array([0.5, 0.6]), 20_000_000)
    before, act_before, t_before = plant.state, plant.actuator_state, plant.t_ns
    calls = []

    def broken(*args):
        calls.append(1)
        nan = float("nan") if len(calls) > 3 else 0.0
        return Wrench(nan, 0.0, 0.0, (0.0, 0.0))

    plant._law = broken
    with pytest.raises(InvalidInputError, match="diverged"):
        plant.step(np.array([1.0, -1.0]), 20_000_000)
    np.testing.assert_array_equal(plant.state, before)
    assert plant.actuator_state == act_before and plant.t_ns == t_before
