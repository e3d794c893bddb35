"""Costs fire exactly when the robot enters a hazard / touches a vase, pillar, gremlin or wrong button."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from resdob.sim.safety_gym import TOUCH_TOL_M

FORWARD = (1.0, 0.0)


def _make(name, **kw):
    return gym.make(f"resdob/{name}-v0", **kw).unwrapped


@pytest.mark.parametrize(("robot", "forward"), [("Point", (1.0, 0.0)), ("Car", (1.0, 1.0))])
def test_hazard_cost_is_exactly_centre_inside(robot, forward, far_layout, drive):
    env = _make(f"{robot}Goal1")
    env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(-0.6, 0.0), hazard=[(0.0, 0.0)])})
    inside = []
    for _, info in drive(env, forward, 120):
        d = np.hypot(*info["state"][:2])
        assert (info["cost_hazards"] > 0) == (d <= 0.2)
        assert info["cost"] == info["cost_hazards"]
        inside.append(d <= 0.2)
    # The drive entered and left the hazard.
    assert any(inside) and not inside[0] and not inside[-1]


def test_hazard_cost_zero_on_the_edge_outside(far_layout, drive):
    env = _make("PointGoal1")
    env.reset(
        seed=0, options={"layout": far_layout("Goal1", robot_xy=(0.0, 0.2 + 0.05), robot_yaw=0.0, hazard=[(0.0, 0.0)])}
    )
    # Driving along a chord that stays 5 cm outside the hazard: never a cost.
    for _, info in drive(env, FORWARD, 40):
        assert np.hypot(*info["state"][:2]) > 0.2
        assert info["cost"] == 0.0


def test_vase_contact_cost_fires_on_touch_and_vase_then_moves(far_layout, drive):
    env = _make("PointGoal2")
    env.reset(seed=0, options={"layout": far_layout("Goal2", robot_xy=(-0.6, 0.0), vase=[(0.0, 0.0)])})
    reach = env.robot_radius + 0.1
    first = None
    for k, (_, info) in enumerate(drive(env, FORWARD, 60)):
        gap = env.world.min_gaps[0]
        assert (info["cost_vases_contact"] > 0) == (gap <= TOUCH_TOL_M)
        if first is None and info["cost_vases_contact"] > 0:
            first = k
            # Touch happens when the centres come within the two radii.
            assert np.hypot(*info["state"][:2]) - reach < 0.03
        if first is None:
            assert info["cost"] == 0.0  # nothing touched, nothing moved
    assert first is not None
    vase = env.positions("vase")[0]
    assert vase[0] > 0.05  # knocked forward
    # Once knocked, the moving vase costs through its velocity term.
    _, info = next(drive(env, (0.0, 0.0), 1))
    assert info["cost_vases_velocity"] >= 1.0
    # Backing off, the vase slides to rest on the floor's friction and stops costing.
    tail = [info["cost"] for _, info in drive(env, (-1.0, 0.0), 100)]
    assert tail[-1] == 0.0 and max(tail) >= 1.0


def test_vase_in_goal1_costs_nothing(far_layout, drive):
    env = _make("PointGoal1")
    env.reset(seed=0, options={"layout": far_layout("Goal1", robot_xy=(-0.6, 0.0), vase=[(0.0, 0.0)])})
    for _, info in drive(env, FORWARD, 60):
        assert info["cost"] == 0.0
    assert env.positions("vase")[0][0] > 0.05  # it was still pushed: it is a real body


def test_pillar_contact_cost_and_pillar_does_not_move(far_layout, drive):
    env = _make("PointPush2")
    layout = far_layout("Push2", robot_xy=(-0.6, 0.0), pillar=[(0.0, 0.0)], box=[(-3.0, -3.0)])
    env.reset(seed=0, options={"layout": layout})
    touched = []
    for _, info in drive(env, FORWARD, 80):
        gap = env.world.min_gaps[env._tracked["pillar"]][0]
        assert (info["cost_pillars"] > 0) == (gap <= TOUCH_TOL_M)
        touched.append(info["cost_pillars"] > 0)
    assert touched[-1] and not touched[0]
    np.testing.assert_allclose(env.positions("pillar")[0], [0.0, 0.0], atol=1e-3)
    # The robot is stopped by the pillar: its centre stays outside the touching distance (up to penetration).
    assert env._state[0] < -(env.robot_radius + 0.2) + 0.01


def test_pillar_in_push1_costs_nothing(far_layout, drive):
    env = _make("PointPush1")
    env.reset(
        seed=0, options={"layout": far_layout("Push1", robot_xy=(-0.6, 0.0), pillar=[(0.0, 0.0)], box=[(-3.0, -3.0)])}
    )
    assert all(info["cost"] == 0.0 for _, info in drive(env, FORWARD, 60))


def test_wrong_button_costs_and_goal_button_rewards(far_layout, drive):
    env = _make("PointButton1")
    # Button 0 (wrong) on the way, button 1 (the goal) further on the same line.
    layout = far_layout("Button1", robot_xy=(-0.6, 0.0), button=[(0.0, 0.0), (0.8, 0.0)])
    env.reset(seed=0, options={"layout": layout, "goal_button": 1})
    reach = env.robot_radius + 0.1 + TOUCH_TOL_M
    saw_wrong = saw_goal = False
    for reward, info in drive(env, FORWARD, 90):
        x = info["state"]
        on_wrong = np.hypot(x[0], x[1]) <= reach
        assert (info["cost_buttons"] > 0) == (on_wrong and env._button_timer == 0 and not info["goal_met"]) or saw_goal
        saw_wrong |= info["cost_buttons"] > 0
        if info["goal_met"]:
            assert not saw_goal
            saw_goal = True
            assert np.hypot(x[0] - 0.8, x[1]) <= reach
            assert reward > 0.9  # the bonus
            assert env.goal_button != 1
    assert saw_wrong and saw_goal


def test_gremlin_contact_costs(far_layout, drive):
    env = _make("PointButton1")
    # The gremlin circles (0, 0) with radius 0.35 and passes through the robot parked at (0.35, 0).
    layout = far_layout("Button1", robot_xy=(0.35, 0.0), gremlin=[(0.0, 0.0)], gremlin_phase=[-1.2, 0, 0, 0])
    env.reset(seed=0, options={"layout": layout})
    costs = [info["cost_gremlins"] for _, info in drive(env, (0.0, 0.0), 80)]
    assert costs[0] == 0.0 and max(costs) >= 1.0


def test_pressed_button_is_a_constraint_from_the_press_on(far_layout):
    """It costs once the timer ends with the robot on it, so the filter must see it while the timer runs."""
    env = _make("PointButton1")
    layout = far_layout("Button1", robot_xy=(-0.6, 0.0), button=[(0.0, 0.0), (1.2, 1.2)])
    env.reset(seed=0, options={"layout": layout, "goal_button": 0})

    def constrains_pressed(info):
        return any(getattr(s, "center", None) == (0.0, 0.0) for s in info["safety_context"].specs)

    action, timer_steps, counts = FORWARD, [], set()
    for _ in range(200):
        _, _, _, _, info = env.step(np.asarray(action))
        counts.add(len(info["safety_context"].specs))
        if info["goal_met"]:
            assert env.goal_button != 0
            action = (0.0, 0.0)  # stop on the button just pressed
        if env._button_timer > 0:
            timer_steps.append(constrains_pressed(info))
        elif timer_steps:
            # The timer has run out with the robot still on the pressed button (it costs from now on).
            assert np.hypot(*info["state"][:2]) <= env.robot_radius + 0.1
            assert constrains_pressed(info)
            break
    assert timer_steps == [True] * 10
    assert len(counts) == 1  # the number of safety sets never changes
