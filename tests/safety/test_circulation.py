"""The deadlock escape: which reference it picks, and that the filter's constraints stay what they were."""

from __future__ import annotations

import math

import numpy as np
import pytest

from resdob.core import Circle, DisturbanceEstimate, HalfPlane, InvalidInputError, SafetyContext
from resdob.dynamics import F110Nominal
from resdob.safety import CBFFilter, CirculationConfig, circulate, method_preset, pack_specs
from tests.safety.helpers import ConstantResidual

MODEL = F110Nominal()
R_P = 0.2
HAZARD = Circle((0.0, 0.0), 0.8)
SPECS = (HazardWall := HalfPlane((1.0, 0.0), -2.1), HAZARD)
S_LIM = math.tan(MODEL.steer_max)
CFG = CirculationConfig()


def _shape(x: list[float], u: list[float], cfg: CirculationConfig = CFG) -> tuple[np.ndarray, bool]:
    out, engaged = circulate(
        MODEL,
        cfg,
        np.array([x], dtype=float),
        np.array([u], dtype=float),
        pack_specs([SPECS]),
        robot_radius=R_P,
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
        out, engaged = _shape(x, u)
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


def test_wall_only_scene_is_not_shaped() -> None:
    out, engaged = circulate(
        MODEL,
        CFG,
        np.array([[1.9, 0.0, 0.0, 1.0, 0.0, 0.0]]),
        np.array([[1.0, 0.0]]),
        pack_specs([(HazardWall,)]),
        robot_radius=R_P,
        position_indices=(0, 1),
        heading_index=2,
    )
    assert not engaged.any() and np.array_equal(out, [[1.0, 0.0]])
