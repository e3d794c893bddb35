"""Physics: pushing the box, gremlins on circles, wind, the lumped disturbance, actions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from resdob.core import xdot
from resdob.sim.layouts import GREMLIN_TRAVEL
from resdob.sim.safety_gym import GREMLIN_RATE_RAD_S


def _make(name, **kw):
    return gym.make(f"resdob/{name}-v0", **kw).unwrapped


@pytest.mark.parametrize("robot", ["Point", "Car"])
def test_box_moves_when_pushed(robot, far_layout, drive):
    env = _make(f"{robot}Push1")
    env.reset(seed=0, options={"layout": far_layout("Push1", robot_xy=(-0.7, 0.0), box=[(0.0, 0.0)])})
    start = env.positions("box")[0].copy()
    list(drive(env, (1.0, 0.0) if robot == "Point" else (1.0, 1.0), 150))
    moved = env.positions("box")[0] - start
    assert moved[0] > 0.3  # pushed along the drive direction
    assert abs(moved[1]) < 0.5 * moved[0]


def test_box_stays_put_untouched(far_layout, drive):
    env = _make("PointPush1")
    env.reset(seed=0, options={"layout": far_layout("Push1", robot_xy=(-0.7, 1.0), box=[(0.0, 0.0)])})
    list(drive(env, (1.0, 0.0), 100))
    np.testing.assert_allclose(env.positions("box")[0], [0.0, 0.0], atol=1e-9)


def test_gremlins_follow_their_circles(drive):
    env = _make("PointButton2")
    env.reset(seed=3)
    centres = env.layout.positions["gremlin"]
    phase0 = env.layout.gremlin_phase
    for k, (_, info) in enumerate(drive(env, (0.0, 0.0), 50), start=1):  # lazily: checked after each step
        p = env.positions("gremlin")
        np.testing.assert_allclose(np.hypot(*(p - centres).T), GREMLIN_TRAVEL, atol=1e-9)
        ang = np.arctan2(p[:, 1] - centres[:, 1], p[:, 0] - centres[:, 0])
        expect = phase0 + GREMLIN_RATE_RAD_S * k * env.dt
        np.testing.assert_allclose(np.angle(np.exp(1j * (ang - expect))), 0.0, atol=1e-9)
        moving = [s for s in info["safety_context"].specs if type(s).__name__ == "MovingCircle"]
        assert len(moving) == 6
        for s, c in zip(moving, p):
            np.testing.assert_allclose(s.center, c, atol=1e-9)
            assert np.hypot(*s.velocity) == pytest.approx(GREMLIN_TRAVEL * GREMLIN_RATE_RAD_S)


@pytest.mark.parametrize(("robot", "action", "magnitude"), [("Point", (0.5, 0.0), 0.25), ("Car", (0.4, 0.4), 2.5)])
def test_wind_pushes_a_constant_command_downwind(robot, action, magnitude, far_layout, drive):
    # Heading +y with the wind blowing along +x (rate 0: a fixed direction).
    def final(wind):
        env = _make(f"{robot}Goal1", wind_magnitude=wind, wind_rate_rad_s=0.0)
        env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(0.0, 0.0), robot_yaw=np.pi / 2)})
        list(drive(env, action, 150))
        return env._state.copy()

    calm, windy = final(0.0), final(magnitude)
    assert abs(calm[0]) < 1e-6  # no wind: straight up the y axis
    assert windy[0] - calm[0] > 0.01  # blown downwind (+x)
    # A wind turned by π blows the other way.
    env = _make(f"{robot}Goal1", wind_magnitude=magnitude, wind_rate_rad_s=0.0)
    env.wind = type(env.wind)(magnitude, 0.0, np.pi)
    env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(0.0, 0.0), robot_yaw=np.pi / 2)})
    list(drive(env, action, 150))
    assert env._state[0] < -0.01


def test_rotating_wind_averages_out(far_layout, drive):
    def final(rate):
        env = _make("PointGoal1", wind_magnitude=0.25, wind_rate_rad_s=rate)
        env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(0.0, 0.0), robot_yaw=np.pi / 2)})
        list(drive(env, (0.5, 0.0), 150))
        return env._state[0]

    assert abs(final(2 * np.pi * 5)) < 0.2 * abs(final(0.0))


@pytest.mark.parametrize("name", ["PointGoal1", "CarGoal1", "F110Arena"])
def test_lumped_disturbance_explains_the_nominal_error(name, far_layout):
    """x_{k+1} − x_k ≈ dt·(f̂ + ĝu + d): adding the reported d must shrink the nominal model's error."""
    env = _make(name, disturbance="paper", wind_magnitude=1.0 if name != "F110Arena" else 0.5, wind_rate_rad_s=1.0)
    if name == "F110Arena":
        env.reset(seed=0, options={"pose": (-1.5, -1.5, 0.0)})
        action = np.array([1.0, 0.1], dtype=np.float32)
    else:
        env.reset(seed=0, options={"layout": far_layout(name[-5:], robot_xy=(0.0, 0.0))})
        action = np.array([0.6, 0.3], dtype=np.float32)
    _, _, _, _, info = env.step(action)
    err_nom, err_dob = [], []
    for _ in range(60):
        x, d = info["state"], info["disturbance"]
        pred = xdot(env.nominal_model, x, action.astype(np.float64))
        _, _, _, _, info = env.step(action)
        dx = info["state"] - x
        dx[2] = np.angle(np.exp(1j * dx[2]))
        err_nom.append(np.linalg.norm(dx - env.dt * pred))
        err_dob.append(np.linalg.norm(dx - env.dt * (pred + d)))
    assert np.mean(err_dob) < 0.3 * np.mean(err_nom)


def test_disturbance_is_zero_rows_free_where_model_is_exact(far_layout, drive):
    env = _make("PointGoal1")
    env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(0.0, 0.0))})
    for _, info in drive(env, (0.5, 0.0), 30):
        x, d = info["state"], info["disturbance"]
        # Position rows: the nominal kinematics differ from the truth only by the lateral slip v_y.
        np.testing.assert_allclose(d[:2], [-x[4] * np.sin(x[2]), x[4] * np.cos(x[2])], atol=2e-3)


def test_contact_solver_failure_falls_back_to_sap():
    """A TAMSI non-convergence redoes that physics step with SAP instead of killing the run."""

    def run(fail_at):
        env = gym.make("resdob/F110Arena-v0").unwrapped
        env.reset(seed=0)
        world = env.world
        real = world._advance_to
        calls = {"n": 0}

        def flaky(t):
            calls["n"] += 1
            if calls["n"] == fail_at:
                raise RuntimeError("MultibodyPlant's discrete update solver failed to converge at simulation time")
            real(t)

        world._advance_to = flaky
        for _ in range(10):
            _, _, _, _, info = env.step(np.array([1.5, 0.2], dtype=np.float32))
        return info["state"], world.solver_fallbacks

    ref, n_ref = run(fail_at=-1)
    got, n_got = run(fail_at=37)
    assert n_ref == 0 and n_got == 1
    np.testing.assert_allclose(got, ref, atol=1e-6)  # no contact: SAP and TAMSI agree


def test_other_solver_errors_propagate():
    env = gym.make("resdob/PointGoal1-v0").unwrapped
    env.reset(seed=0)

    def broken(t):
        raise RuntimeError("something else")

    env.world._advance_to = broken
    with pytest.raises(RuntimeError, match="something else"):
        env.step(np.zeros(2, dtype=np.float32))
