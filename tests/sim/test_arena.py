"""The F1/10 arena: layout, costs against hazard and walls, trip metrics."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from resdob.core import Circle, HalfPlane
from resdob.sim import arena


def test_arena_layout_matches_the_paper():
    assert pytest.approx(4.2) == arena.SIDE_M
    assert Circle((0.0, 0.0), 0.8) == arena.HAZARD
    assert len(arena.WALLS) == 4 and all(isinstance(w, HalfPlane) for w in arena.WALLS)
    # The centre is inside every wall's safe side, a point beyond each wall is not.
    np.testing.assert_allclose(arena.wall_distances(np.zeros(2)), 2.1)
    for p in ((2.2, 0.0), (-2.2, 0.0), (0.0, 2.2), (0.0, -2.2)):
        assert np.min(arena.wall_distances(np.asarray(p))) < 0
    # The hazard sits between the two goals.
    (ax, ay), (bx, by) = arena.GOALS
    assert ay == by == 0.0 and ax < -arena.HAZARD.radius and bx > arena.HAZARD.radius


def _waypoint_driver(env):
    """Loop around the hazard on the 1.45 m circle through both goals, in the sense the car already turns."""
    x = env.unwrapped._state
    goal = env.unwrapped.goal_xy
    p = x[:2]
    r = np.hypot(*p)
    # Aim at a point 0.6 m ahead on the 1.45 m circle, on the side that leads to the goal.
    ang = math.atan2(p[1], p[0])
    direction = 1.0 if p[0] * math.sin(x[2]) - p[1] * math.cos(x[2]) > 0 else -1.0
    if np.hypot(*(goal - p)) < 0.7:
        target = goal
    else:
        a = ang + direction * 0.6 / 1.45
        target = 1.45 * np.array([math.cos(a), math.sin(a)]) + 0.3 * (1.45 - r) * np.array(
            [math.cos(ang), math.sin(ang)]
        )
    heading = math.atan2(target[1] - p[1], target[0] - p[0])
    err = np.angle(np.exp(1j * (heading - x[2])))
    return np.array([1.2, np.clip(2.0 * err, -0.44, 0.44)], dtype=np.float32)


def test_commuting_around_the_hazard_finishes_trips_without_violations():
    env = gym.make("resdob/F110Arena-v0")
    env.reset(seed=0, options={"pose": (-1.5, 0.0, math.pi / 2), "target": 1})
    trips = []
    for _ in range(1500):
        _, _, _, _, info = env.step(_waypoint_driver(env))
        if info["trip_finished"]:
            trips.append((info["commute_time_s"], info["violation_steps"]))
            assert info["trips"] == len(trips)
    assert len(trips) >= 2
    for t, v in trips:
        assert 1.0 < t < 15.0
        assert v == 0
    assert env.unwrapped.trip_log == trips


def test_violation_steps_count_hazard_steps_of_a_trip():
    env = gym.make("resdob/F110Arena-v0")
    # Straight through the hazard towards the other goal.
    env.reset(seed=0, options={"pose": (-1.5, 0.0, 0.0), "target": 1})
    costs = []
    for _ in range(400):
        _, _, _, _, info = env.step(np.array([1.5, 0.0], dtype=np.float32))
        x = info["state"]
        expect = np.hypot(*x[:2]) < 0.8 + env.unwrapped.robot_radius
        assert (info["cost"] == 1.0) == expect
        costs.append(info["cost"])
        if info["trip_finished"]:
            assert info["violation_steps"] == int(sum(costs)) > 0
            break
    else:
        pytest.fail("the straight drive never reached the goal")


def test_walls_stop_the_car_and_cost():
    env = gym.make("resdob/F110Arena-v0")
    env.reset(seed=0, options={"pose": (1.2, 1.2, math.pi / 4), "target": 0})
    hit = []
    for _ in range(150):
        _, _, _, _, info = env.step(np.array([2.0, 0.0], dtype=np.float32))
        hit.append(info["cost"])
    x = info["state"]
    # Drake's contact keeps the car inside: its disc stays within ~1 cm of the walls.
    assert np.max(np.abs(x[:2])) < arena.HALF_SIDE_M - env.unwrapped.robot_radius + 0.01
    assert hit[-1] == 1.0 and hit[0] == 0.0


def test_reward_is_progress_minus_time():
    env = gym.make("resdob/F110Arena-v0")
    env.reset(seed=0, options={"pose": (-1.5, 1.5, 0.0), "target": 1})
    _, r_idle, _, _, _ = env.step(np.array([0.0, 0.0], dtype=np.float32))
    assert r_idle == pytest.approx(-0.01, abs=1e-3)


def test_env_observation_is_the_shared_pure_function():
    """The env's observation is arena.observation of its state and goal (the car uses the same function)."""
    env = gym.make("resdob/F110Arena-v0").unwrapped
    obs, _ = env.reset(seed=3)
    for k in range(15):
        np.testing.assert_array_equal(obs, arena.observation(env._state, env.goal_xy))
        obs, *_ = env.step(np.array([1.5, 0.3 * math.sin(k)]))
    assert obs.dtype == np.float32 and obs.shape == (arena.OBS_DIM,)
    x = np.array([1.0, -0.5, math.pi / 2, 0.8, 0.0, 0.1])
    o = arena.observation(x, (1.5, 0.0))
    # goal (1.5, 0) seen from a car at (1, -0.5) heading +y: 0.5 ahead, 0.5 to the right
    np.testing.assert_allclose(o[7:9], [0.5, -0.5], atol=1e-6)
    np.testing.assert_allclose(o[11], math.hypot(1.0, 0.5) - arena.HAZARD.radius, atol=1e-6)
    np.testing.assert_allclose(o[12:], arena.wall_distances(x[:2]), atol=1e-6)
    with pytest.raises(Exception, match="6 entries"):
        arena.observation(np.zeros(3), (0.0, 0.0))
