"""The deadlock escape: which reference it picks, and that the filter's constraints stay what they were."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from resdob.core import Circle, DisturbanceEstimate, HalfPlane, InvalidInputError, SafetyContext
from resdob.dynamics import CarNominal, F110Nominal, PointNominal
from resdob.safety import CBFFilter, CirculationConfig, circulate, method_preset, pack_specs
from tests.safety.helpers import ConstantResidual

MODEL = F110Nominal()
R_P = 0.2
HAZARD = Circle((0.0, 0.0), 0.8)
SPECS = (HazardWall := HalfPlane((1.0, 0.0), -2.1), HAZARD)
S_LIM = math.tan(MODEL.steer_max)
CFG = CirculationConfig()


def _shape(
    x: list[float],
    u: list[float],
    cfg: CirculationConfig = CFG,
    *,
    model: Any = MODEL,
    specs: tuple[Any, ...] = SPECS,
    robot_radius: float = R_P,
) -> tuple[np.ndarray, bool]:
    out, engaged = circulate(
        model,
        cfg,
        np.array([x], dtype=float),
        np.array([u], dtype=float),
        pack_specs([specs]),
        robot_radius=robot_radius,
        position_indices=(0, 1),
        heading_index=2,
    )
    return out[0], bool(engaged[0])


def test_head_on_at_speed_turns_at_full_lock_the_configured_way() -> None:
    u, engaged = _shape([-1.5, 0.0, 0.0, 1.0, 0.0, 0.0], [1.5, 0.0])
    assert engaged and u[1] == pytest.approx(S_LIM) and u[0] == 1.5  # sense +1: left, speed kept
    u, _ = _shape([-1.5, 0.0, 0.0, 1.0, 0.0, 0.0], [1.5, 0.0], CirculationConfig(sense=-1.0))
    assert u[1] == pytest.approx(-S_LIM)


def test_turns_away_from_the_side_the_centre_is_on_and_keeps_steering_speed() -> None:
    # centre slightly to the car's left (car below the x axis heading +x): turn right
    u, engaged = _shape([-1.5, -0.1, 0.0, 0.0, 0.0, 0.0], [0.2, 0.1])
    assert engaged and u[1] == pytest.approx(-S_LIM) and u[0] == pytest.approx(CFG.min_speed)


def test_a_reference_that_misses_the_hazard_passes_unchanged() -> None:
    for x, u in (
        ([-1.5, 0.0, math.pi, 1.0, 0.0, 0.0], [1.5, 0.2]),  # heading away
        ([-1.5, 1.5, 0.0, 1.0, 0.0, 0.0], [1.5, 0.0]),  # the line passes the inflated circle
        ([-1.5, 0.0, 0.0, 1.0, 0.0, 0.0], [-0.5, 0.0]),  # reversing away from it
        ([-1.5, 0.0, 0.0, 1.0, 0.0, 0.0], [0.0, 0.2]),  # not moving
        ([-3.5, 0.0, 0.0, 1.0, 0.0, 0.0], [1.5, 0.0]),  # the circle is beyond the look-ahead
    ):
        out, engaged = _shape(x, u, specs=(HAZARD,))  # the hazard alone (the wall is 0.4 m behind)
        assert not engaged and np.array_equal(out, u), (x, u)


def test_stopped_at_the_margin_facing_the_hazard_backs_out_with_the_opposite_lock() -> None:
    x = [-1.05, 0.0, 0.1, 0.0, 0.0, 0.0]  # h = 0.05, centre to the right: escape turns left
    u, engaged = _shape(x, [1.5, -0.2])
    assert engaged and u[0] == pytest.approx(-CFG.reverse_speed) and u[1] == pytest.approx(-S_LIM)
    # reversing with right lock turns the heading left (θ̇ = k_ω·v·s with v < 0)
    assert MODEL.g(np.array([*x[:3], -0.5, 0.0, 0.0]))[2] @ u > 0


def test_backing_out_goes_on_until_out_of_the_band_then_drives_forward() -> None:
    backing_close = [-1.1, 0.0, 0.6, -0.4, 0.0, 0.0]  # h = 0.1 < band
    u, _ = _shape(backing_close, [1.5, 0.0])
    assert u[0] < 0
    backing_far = [-1.4, -0.2, 0.9, -0.4, 0.0, 0.0]  # out of the band, arc clears
    u, engaged = _shape(backing_far, [1.5, 0.0])
    assert u[0] > 0 and (not engaged or u[1] != 0)


def test_beside_the_hazard_a_reference_turning_into_it_is_straightened() -> None:
    x = [0.0, -1.1, 0.0, 1.0, 0.0, 0.0]  # tangent, centre on the left, h = 0.1
    u, engaged = _shape(x, [1.0, 0.25])  # turning left, into it
    assert engaged and u[1] == 0.0 and u[0] == 1.0
    u, engaged = _shape(x, [1.0, -0.25])  # turning away is left alone
    assert not engaged and u[1] == -0.25


def test_a_reverse_reference_into_the_hazard_is_the_mirror_image() -> None:
    """Backing straight at the hazard: turn the travel direction away, or drive forward out of it."""
    x = [-1.5, -0.1, math.pi, -0.5, 0.0, 0.0]  # tail towards the hazard, centre on the right of travel
    u, engaged = _shape(x, [-0.8, 0.0])
    assert engaged and u[0] == -0.8
    # the travel direction (θ + π) turns away from the centre: with v < 0, θ̇ = k_ω·v·s
    assert (MODEL.g(np.array(x))[2] @ u) * np.sign(-0.1) > 0
    stuck = [-1.05, 0.0, math.pi + 0.1, 0.0, 0.0, 0.0]  # stopped with its tail at the margin
    u, engaged = _shape(stuck, [-1.0, 0.0])
    assert engaged and u[0] == pytest.approx(CFG.reverse_speed)


def test_batch_matches_single_envs() -> None:
    rng = np.random.default_rng(0)
    xs = np.column_stack(
        [
            rng.uniform(-2, 2, 64),
            rng.uniform(-2, 2, 64),
            rng.uniform(-math.pi, math.pi, 64),
            rng.uniform(-1, 2, 64),
            np.zeros((64, 2)),
        ]
    )
    us = np.column_stack([rng.uniform(-1, 3, 64), rng.uniform(-S_LIM, S_LIM, 64)])
    batch, engaged = circulate(
        MODEL, CFG, xs, us, pack_specs([SPECS] * 64), robot_radius=R_P, position_indices=(0, 1), heading_index=2
    )
    assert engaged.any() and not engaged.all()
    for i in range(64):
        single, e = _shape(list(xs[i]), list(us[i]))
        np.testing.assert_array_equal(batch[i], single)
        assert e == engaged[i]


@pytest.mark.parametrize("method", ["cbf", "dob-cbf", "res-cbf", "res-dob-cbf"])
def test_the_filter_enforces_the_same_robust_rows_with_the_escape_on(method: str) -> None:
    """The escape moves the reference only: rows identical, the action meets them, u_nominal is the policy's."""
    residual = ConstantResidual((0.02, 0.0, 0.05, 0.1, 0.0, 0.0), ((0.0, 0.0),) * 6) if "res" in method else None
    est = DisturbanceEstimate(0, np.array([0.05, -0.05, 0.0, 0.1, 0.0, 0.0]), 0.2)
    plain = CBFFilter(MODEL, robot_radius=R_P, residual=residual, config=method_preset(method))
    escape = CBFFilter(
        MODEL, robot_radius=R_P, residual=residual, config=method_preset(method, circulation=CirculationConfig())
    )
    ctx = SafetyContext(specs=SPECS, t_ns=0, disturbance=est if "dob" in method else None)
    rng = np.random.default_rng(1)
    changed = 0
    for _ in range(200):
        x = np.array([rng.uniform(-1.9, -0.95), rng.uniform(-0.8, 0.8), rng.uniform(-1, 1), rng.uniform(-1, 2), 0, 0])
        u_rl = np.array([rng.uniform(0.2, 3.0), rng.uniform(-S_LIM, S_LIM)])
        a = plain.constraints(x, ctx)
        b = escape.constraints(x, ctx)
        np.testing.assert_array_equal(a.a, b.a)
        np.testing.assert_array_equal(a.b, b.b)
        res = escape.filter(x, u_rl, ctx)
        np.testing.assert_array_equal(res.u_nominal, u_rl)
        if res.feasible:
            assert np.all(np.einsum("km,m->k", b.a[0], res.u) >= b.b[0] - 1e-7)
        changed += int(not np.allclose(res.u, plain.filter(x, u_rl, ctx).u))
        batch = escape.filter_batch(x[None], u_rl[None], [ctx])
        np.testing.assert_allclose(batch.u[0], res.u, atol=1e-9)
        np.testing.assert_array_equal(batch.u_nominal[0], u_rl)
    assert changed > 20  # the escape did change what the QP projected


def test_config_is_validated() -> None:
    for bad in ({"lookahead_m": -1.0}, {"min_speed": math.inf}, {"sense": 0.0}, {"speed_control": 1}):
        with pytest.raises(InvalidInputError):
            CirculationConfig(**bad)  # type: ignore[arg-type]


def test_non_finite_rows_are_left_to_the_filter_fallback() -> None:
    flt = CBFFilter(MODEL, robot_radius=R_P, config=method_preset("cbf", circulation=CFG))
    res = flt.filter(np.array([np.nan, 0, 0, 1, 0, 0]), np.array([1.0, 0.0]), SafetyContext(specs=SPECS))
    assert res.fallback is not None and np.array_equal(res.u, flt.backup_action)


def _wall(x: list[float], u: list[float]) -> tuple[np.ndarray, bool]:
    return _shape(x, u, specs=(HazardWall,))  # x ≥ −2.1 alone


def test_a_reference_that_does_not_close_on_a_wall_passes_unchanged() -> None:
    for x, u in (
        ([1.9, 0.0, 0.0, 1.0, 0.0, 0.0], [1.0, 0.0]),  # heading away from it
        ([-1.6, 0.0, math.pi / 2, 1.0, 0.0, 0.0], [1.0, 0.0]),  # along it, outside the band
        ([-0.9, 0.0, math.pi, 1.0, 0.0, 0.0], [1.0, 0.0]),  # at it, but beyond the look-ahead
        ([-0.9, 0.0, 0.0, 0.0, 0.0, 0.0], [-0.5, 0.0]),  # reversing at it beyond the look-ahead
    ):
        out, engaged = _wall(x, u)
        assert not engaged and np.array_equal(out, u), (x, u)


def test_closing_on_a_wall_at_speed_turns_along_it_at_full_lock() -> None:
    # heading 45° into the west wall, 0.5 m off it: the full-lock arc clears, so turn (right: the wall is
    # on the left of a car heading north-west), speed kept
    x = [-1.4, 0.0, 3 * math.pi / 4, 1.0, 0.0, 0.0]
    u, engaged = _wall(x, [1.2, 0.0])
    assert engaged and u[1] == pytest.approx(-S_LIM) and u[0] == 1.2
    # the mirror image turns the other way
    u, _ = _wall([-1.4, 0.0, -3 * math.pi / 4, 1.0, 0.0, 0.0], [1.2, 0.0])
    assert u[1] == pytest.approx(S_LIM)


def test_nose_to_a_wall_at_rest_backs_out_then_drives_away_along_the_arc() -> None:
    """The wall deadlock: the car is held nose-first at a wall its turning circle cannot clear."""
    x = [-1.85, 0.1, math.pi - 0.1, 0.0, 0.0, 0.0]  # h = 0.05, heading slightly left of due west
    u, engaged = _wall(x, [1.0, 0.0])
    assert engaged and u[0] == pytest.approx(-CFG.reverse_speed)
    # the wall lies slightly left of the heading: the escape turns right (towards north, the nearer
    # way to run parallel), so reversing takes the opposite (left) lock, which turns the heading
    # right (θ̇ = k_ω·v·s with v < 0)
    assert u[1] == pytest.approx(S_LIM)
    assert MODEL.g(np.array([*x[:3], -0.5, 0.0, 0.0]))[2] @ u < 0
    # still backing, out of the band and with room for the arc: forward again, at full lock away
    u, engaged = _wall([-0.6, 0.1, math.pi - 0.4, -0.5, 0.0, 0.0], [1.0, 0.0])
    assert u[0] > 0 and (not engaged or u[1] == pytest.approx(-S_LIM))


def test_in_a_corner_the_shut_way_out_is_not_taken() -> None:
    """Nose at the north wall, tail at the west wall: backing out would run into the west wall."""
    north = HalfPlane((0.0, -1.0), -2.1)  # y ≤ 2.1
    x = [-1.85, 1.85, math.pi / 2 - 0.3, 0.0, 0.0, 0.0]  # stopped, h = 0.05 to both walls
    u, engaged = _shape(x, [1.0, 0.0], specs=(north,))
    assert engaged and u[0] == pytest.approx(-CFG.reverse_speed)  # the north wall alone: back out
    u, engaged = _shape(x, [1.0, 0.0], specs=(north, HazardWall))
    # the tail is 0.17 m from the west wall along the line of travel (< stall_band_m): drive on instead,
    # at the reference's speed and full lock away from the north wall (it lies left of the heading: right)
    assert engaged and u[0] == 1.0 and u[1] == pytest.approx(-S_LIM)


def test_the_more_urgent_of_a_wall_and_the_hazard_decides() -> None:
    # nose to the west wall, the hazard well behind: the wall's escape (reverse) even though the
    # hazard is the nearer obstacle by centre distance
    u, engaged = _shape([-1.85, 0.1, math.pi - 0.1, 0.0, 0.0, 0.0], [1.0, 0.0])
    assert engaged and u[0] == pytest.approx(-CFG.reverse_speed)
    # heading at the hazard, the wall behind: the hazard's escape (turn at full lock)
    u, engaged = _shape([-1.5, 0.0, 0.0, 1.0, 0.0, 0.0], [1.5, 0.0])
    assert engaged and u[1] == pytest.approx(S_LIM) and u[0] == 1.5


# -- robots that turn in place: the cone-edge escape ----------------------------------------------------

POINT = PointNominal()
CAR = CarNominal()
P_HAZARD = Circle((0.0, 0.0), 0.2)
P_RP = 0.1


def _turn(model: Any, x: list[float], u: list[float], cfg: CirculationConfig = CFG) -> tuple[np.ndarray, bool]:
    return _shape(x, u, cfg, model=model, specs=(P_HAZARD,), robot_radius=P_RP)


def _yaw_and_drive(model: Any, u: np.ndarray) -> tuple[float, float]:
    g = model.g(np.zeros(6))
    return float(g[2] @ u), float(g[3] @ u)


@pytest.mark.parametrize("model", [POINT, CAR], ids=["point", "car"])
def test_turn_in_place_robot_turns_towards_the_cone_edge_away_from_the_centre(model: Any) -> None:
    forward = [0.8, 0.0] if model is POINT else [0.4, 0.4]
    # the centre slightly to the left of the heading: turn right (yaw rate < 0), keep some forward drive
    u, engaged = _turn(model, [-0.6, -0.05, 0.0, 0.5, 0.0, 0.0], forward)
    yaw, drive = _yaw_and_drive(model, u)
    assert engaged and yaw < 0 and 0 < drive < _yaw_and_drive(model, np.array(forward))[1]
    # mirrored: the centre to the right, turn left
    u, engaged = _turn(model, [-0.6, 0.05, 0.0, 0.5, 0.0, 0.0], forward)
    assert engaged and _yaw_and_drive(model, u)[0] > 0
    # exactly head-on: the configured sense
    u, _ = _turn(model, [-0.6, 0.0, 0.0, 0.5, 0.0, 0.0], forward, CirculationConfig(sense=-1.0))
    assert _yaw_and_drive(model, u)[0] < 0


def test_the_cone_edge_turn_aims_at_the_tangent_of_the_inflated_circle() -> None:
    """Heading along the computed edge (plus a hair outward) the line no longer enters the circle."""
    x = [-0.6, -0.05, 0.0, 0.5, 0.0, 0.0]
    cfg = CirculationConfig(turn_time_s=1.0)  # yaw rate = angle error, read back through the model's k_ω
    u, _ = _turn(POINT, x, [0.3, 0.0], cfg)
    err = float(POINT.g(np.zeros(6))[2] @ u)
    r_hit = 0.2 + P_RP + cfg.turn_margin_m
    bearing = math.atan2(0.05, 0.6)
    assert err == pytest.approx(bearing - math.asin(r_hit / math.hypot(0.6, 0.05)), abs=1e-12)
    out, engaged = _turn(POINT, [x[0], x[1], err - 1e-6, 0.5, 0.0, 0.0], [0.3, 0.0], cfg)
    assert not engaged and np.array_equal(out, [0.3, 0.0])


def test_turn_in_place_references_that_miss_pass_unchanged_and_the_box_holds() -> None:
    for x, u in (
        ([-0.6, 0.0, math.pi, 0.5, 0.0, 0.0], [0.8, 0.2]),  # heading away
        ([-0.6, 0.0, 0.0, 0.5, 0.0, 0.0], [-0.5, 0.0]),  # reversing away
        ([-0.6, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0]),  # turning on the spot
        ([-2.0, 0.0, 0.0, 0.5, 0.0, 0.0], [0.8, 0.0]),  # beyond the look-ahead
        ([-0.6, 0.8, 0.0, 0.5, 0.0, 0.0], [0.8, 0.0]),  # the line passes the inflated circle
    ):
        out, engaged = _turn(POINT, x, u)
        assert not engaged and np.array_equal(out, u), (x, u)
    rng = np.random.default_rng(3)
    for model in (POINT, CAR):
        xs = np.column_stack(
            [rng.uniform(-1, 1, 256), rng.uniform(-1, 1, 256), rng.uniform(-4, 4, 256), rng.uniform(-1, 1, 256)]
            + [np.zeros(256)] * 2
        )
        us = rng.uniform(-1, 1, (256, 2))
        out, engaged = circulate(
            model,
            CFG,
            xs,
            us,
            pack_specs([(P_HAZARD,)] * 256),
            robot_radius=P_RP,
            position_indices=(0, 1),
            heading_index=2,
        )
        assert engaged.any() and not engaged.all()
        assert np.all(out >= -1 - 1e-12) and np.all(out <= 1 + 1e-12)
        np.testing.assert_array_equal(out[~engaged], us[~engaged])


def _drive_point_past_a_hazard(method: str, y0: float, heading: float) -> tuple[float, float, float]:
    """Nominal Point (Euler, 2 ms) driven by a go-to-goal law at a goal straight behind the hazard.

    Returns ``(min h, longest standstill in s, final distance to the goal)``.
    """
    residual = ConstantResidual((0.0,) * 6, ((0.0, 0.0),) * 6) if "res" in method else None
    flt = CBFFilter(POINT, robot_radius=P_RP, residual=residual, config=method_preset(method, circulation=CFG))
    goal = np.array([1.2, 0.0])
    est = DisturbanceEstimate(0, np.zeros(6), 0.358)
    x = np.array([-1.2, y0, heading, 0.0, 0.0, 0.0])
    h_min, still, longest = math.inf, 0.0, 0.0
    for k in range(1500):  # 30 s of 20 ms control steps
        err = math.atan2(goal[1] - x[1], goal[0] - x[0]) - x[2]
        err = (err + math.pi) % (2 * math.pi) - math.pi
        u_rl = np.array([max(0.3, math.cos(err)), float(np.clip(3.0 * err, -1.0, 1.0))])
        ctx = SafetyContext(specs=(P_HAZARD,), t_ns=k * 20_000_000, disturbance=est if "dob" in method else None)
        u = flt.filter(x, u_rl, ctx).u
        for _ in range(10):
            x = x + 0.002 * (POINT.f(x) + POINT.g(x) @ u)
        h_min = min(h_min, math.hypot(x[0], x[1]) - 0.2 - P_RP)
        still = still + 0.02 if abs(x[3]) < 0.02 else 0.0
        longest = max(longest, still)
        if math.hypot(*(goal - x[:2])) < 0.1:
            break
    return h_min, longest, float(math.hypot(*(goal - x[:2])))


@pytest.mark.parametrize("method", ["cbf", "res-dob-cbf"])
@pytest.mark.parametrize(("y0", "heading"), [(0.0, 0.0), (0.05, 0.3), (-0.1, -0.4), (0.0, math.pi)])
def test_a_point_driving_at_a_goal_behind_a_hazard_gets_past(method: str, y0: float, heading: float) -> None:
    """Without the escape the filter holds it on the line to the centre; with it the Point reaches the goal."""
    h_min, longest, left = _drive_point_past_a_hazard(method, y0, heading)
    assert h_min >= 0.0 and longest <= 1.0 and left < 0.1, (h_min, longest, left)


class _PointLosingAuthority(PointNominal):
    """A Point whose yaw input vanishes at ``v_x = 1``: it turns in place, but not at that speed."""

    def g(self, x: Any) -> Any:
        x = np.asarray(x, dtype=float)
        out = np.array(super().g(x), dtype=float)
        out[..., 2, 1] *= 1.0 - x[..., 3]
        return out


def test_a_model_singular_at_the_state_takes_the_bicycle_escape_instead_of_failing() -> None:
    model = _PointLosingAuthority()
    out, _ = _turn(model, [-0.6, 0.0, 0.0, 1.0, 0.0, 0.0], [0.8, 0.0])
    assert np.all(np.isfinite(out))
    u, engaged = _turn(model, [-0.6, -0.05, 0.0, 0.5, 0.0, 0.0], [0.8, 0.0])  # invertible here: cone edge
    assert engaged and _yaw_and_drive(POINT, u)[0] < 0
