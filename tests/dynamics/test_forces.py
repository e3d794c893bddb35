"""Force laws: friction limits, tyre shape, servo and motor limits, scalar == array evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from resdob.dynamics import (
    ARRAY_OPS,
    FORCE_LAWS,
    GRAVITY,
    ROBOTS,
    CarParams,
    F110Params,
    PointParams,
    car_wrench,
    f110_wrench,
    friction_circle,
    generalized_force,
    pacejka_lateral,
    point_wrench,
)
from resdob.dynamics.forces import clip_to_circle

PARAMS = {"point": PointParams(), "car": CarParams(), "f110": F110Params()}
finite = st.floats(-50.0, 50.0, allow_nan=False)


@given(fx=finite, fy=finite, limit=st.floats(0.1, 100.0))
def test_friction_circle_never_exceeds_the_limit_and_keeps_direction(fx, fy, limit) -> None:
    gx, gy = friction_circle(fx, fy, limit)
    assert math.hypot(gx, gy) <= limit * (1 + 1e-12)
    assert math.hypot(gx, gy) <= math.hypot(fx, fy) + 1e-12
    assert gx * fy - gy * fx == pytest.approx(0.0, abs=1e-9 * (1 + abs(fx) + abs(fy)) ** 2)
    hx, hy = clip_to_circle(fx, fy, limit)
    assert math.hypot(hx, hy) <= limit * (1 + 1e-12)
    if math.hypot(fx, fy) <= limit * (1 - 1e-12):
        assert (hx, hy) == (fx, fy)  # strictly inside: untouched
    elif math.hypot(fx, fy) <= limit:  # on the rim the magnitude's rounding may scale by 1 ulp
        assert (hx, hy) == pytest.approx((fx, fy), rel=1e-12, abs=1e-300)


def test_friction_circle_is_transparent_for_small_forces() -> None:
    gx, gy = friction_circle(0.03, -0.04, 5.0)
    assert (gx, gy) == pytest.approx((0.03, -0.04), rel=1e-8)
    assert friction_circle(0.0, 0.0, 1.0) == (0.0, 0.0)


def test_pacejka_matches_f1tenth_cornering_stiffness_and_saturates() -> None:
    p = F110Params()
    load = p.load_front
    slope = pacejka_lateral(1e-6, load, p.mu, p.c_sf, p.pacejka_c, p.pacejka_e) / 1e-6
    assert slope == pytest.approx(p.mu * load * p.c_sf, rel=1e-6)
    alphas = np.linspace(0, 1.2, 500)
    forces = [pacejka_lateral(a, load, p.mu, p.c_sf, p.pacejka_c, p.pacejka_e) for a in alphas]
    assert max(forces) <= p.mu * load + 1e-9
    assert max(forces) > 0.99 * p.mu * load
    assert p.load_front + p.load_rear == pytest.approx(p.mass * GRAVITY)


@given(vy=finite, om=finite)
def test_point_ground_force_within_friction(vy, om) -> None:
    p = PointParams()
    w = point_wrench(p, 0.5, vy, om, (0.0, 0.0), (0.0, 0.0))
    assert abs(w.F_y + p.drag * vy) <= p.mu * p.mass * GRAVITY * (1 + 1e-12)
    assert abs(w.tau_z) <= p.tau_max


@given(vx=finite, vy=finite, om=st.floats(-20, 20), wl=st.floats(-100, 100), wr=st.floats(-100, 100))
def test_car_tyre_forces_within_friction(vx, vy, om, wl, wr) -> None:
    p = CarParams()
    w = car_wrench(p, vx, vy, om, (wl, wr), (1.0, -1.0))
    caster = math.hypot(p.caster_drag * vx, p.caster_drag * (vy + om * p.caster_x))
    assert math.hypot(w.F_x, w.F_y) <= p.mu * p.mass * GRAVITY + caster + 1e-9


def test_f110_motor_and_servo_limits() -> None:
    p = F110Params()
    # Far below the speed command: the force command sits on the torque-speed line.
    w = f110_wrench(p, 10.0, 0.0, 0.0, (0.0, 0.0), (20.0, 0.0))
    assert w.act_dot[1] == pytest.approx(p.f_max * (1 - 10.0 / p.v_no_load) / p.tau_motor)
    w = f110_wrench(p, 1.0, 0.0, 0.0, (0.0, 0.0), (-5.0, 0.0))
    assert w.act_dot[1] == pytest.approx(-p.f_brake / p.tau_motor)
    w = f110_wrench(p, 1.0, 0.0, 0.0, (0.3, 0.0), (1.0, -10.0))
    assert w.act_dot[0] == pytest.approx(-p.steer_rate_max)
    # Standstill with steering: finite forces (regularised slip).
    w = f110_wrench(p, 0.0, 0.0, 0.0, (0.4, 0.0), (0.0, 0.4))
    assert all(math.isfinite(v) for v in (w.F_x, w.F_y, w.tau_z))


def test_generalized_force_rotates_and_adds_wind() -> None:
    w = point_wrench(PointParams(), 0.3, 0.1, 0.2, (0.5, 0.5), (0.5, 0.5))
    th = 0.7
    gx, gy, gz = generalized_force(w, math.cos(th), math.sin(th), 2.0, (0.5, -1.0))
    assert math.hypot(gx - 1.0, gy + 2.0) == pytest.approx(math.hypot(w.F_x, w.F_y))
    assert gz == w.tau_z


@pytest.mark.parametrize("robot", ROBOTS)
def test_scalar_and_array_evaluation_agree(robot: str) -> None:
    law, params = FORCE_LAWS[robot], PARAMS[robot]
    rng = np.random.default_rng(2)
    n = 50
    vx, vy, om = rng.normal(0, 2, n), rng.normal(0, 0.5, n), rng.normal(0, 2, n)
    act = (rng.normal(0, 0.5, n), rng.normal(0, 5, n))
    u = (rng.uniform(-1, 3, n), rng.uniform(-1, 1, n))
    wa = law(params, vx, vy, om, act, u, ARRAY_OPS)
    for i in range(n):
        ws = law(params, vx[i], vy[i], om[i], (act[0][i], act[1][i]), (u[0][i], u[1][i]))
        np.testing.assert_allclose(
            [wa.F_x[i], wa.F_y[i], wa.tau_z[i]], [ws.F_x, ws.F_y, ws.tau_z], rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose([r[i] for r in wa.act_dot], ws.act_dot, rtol=1e-12, atol=1e-9)


def test_f110_load_transfer_moves_load_rearwards_under_drive() -> None:
    p = F110Params()
    front, rear = p.axle_loads(20.0)
    assert front + rear == pytest.approx(p.mass * GRAVITY)
    assert rear - p.load_rear == pytest.approx(p.h_cg * 20.0 / p.wheelbase)
    assert front < p.load_front
    assert p.axle_loads(1e6)[0] == 0.0, "a load never goes negative"
