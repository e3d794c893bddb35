"""Validation helpers, specs and records of resdob.core."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from resdob.core import (
    Circle,
    ControlBounds,
    DisturbanceEstimate,
    FilterResult,
    HalfPlane,
    InvalidInputError,
    ManualClock,
    MovingCircle,
    TransitionBatch,
    as_state,
    ns_to_seconds,
    seconds_to_ns,
    xdot,
)


def test_as_state_accepts_single_and_batch_and_names_the_owner():
    assert as_state([1, 2, 3], 3, owner="M").shape == (3,)
    assert as_state(np.zeros((5, 3)), 3, owner="M").shape == (5, 3)
    with pytest.raises(InvalidInputError, match=r"PointNominal: state must have shape \(6,\) or \(N, 6\)"):
        as_state(np.zeros(5), 6, owner="PointNominal")
    with pytest.raises(InvalidInputError, match="non-finite"):
        as_state([0.0, np.nan, 1.0], 3, owner="M")
    with pytest.raises(InvalidInputError):
        as_state(np.zeros((2, 3)), 3, owner="M", allow_batch=False)


def test_as_state_passes_object_arrays_through():
    x = np.array([object(), object()], dtype=object)
    assert as_state(x, 2, owner="M") is not None


@given(st.integers(min_value=-(10**15), max_value=10**15))
def test_ns_seconds_round_trip(t_ns):
    assert seconds_to_ns(ns_to_seconds(t_ns)) == t_ns


def test_specs_reject_bad_geometry():
    Circle((0.0, 0.0), 0.2)
    MovingCircle((0.0, 0.0), (0.1, 0.0), 0.1)
    HalfPlane((0.0, 1.0), -2.1)
    for bad in (
        lambda: Circle((0.0, np.nan), 0.2),
        lambda: Circle((0.0, 0.0), 0.0),
        lambda: MovingCircle((0.0, 0.0), (np.inf, 0.0), 0.1),
        lambda: HalfPlane((1.0, 1.0), 0.0),
    ):
        with pytest.raises(InvalidInputError):
            bad()


def test_control_bounds_clip_and_contains():
    b = ControlBounds((-1.0, -2.0), (1.0, 2.0))
    assert b.dim == 2
    np.testing.assert_allclose(b.clip(np.array([3.0, -3.0])), [1.0, -2.0])
    assert b.contains(np.array([1.0, 2.0])) and not b.contains(np.array([1.1, 0.0]))
    with pytest.raises(InvalidInputError):
        ControlBounds((1.0,), (0.0,))


def test_filter_result_intervention():
    r = FilterResult(
        u=np.array([0.0, 0.0]),
        u_nominal=np.array([3.0, 4.0]),
        feasible=True,
        slack=0.0,
        active=(0,),
        barriers=np.zeros(1),
        iterations=0,
        solve_time_s=0.0,
        solver="exact",
    )
    assert r.intervention == pytest.approx(5.0) and r.intervened


def test_disturbance_estimate_health():
    assert DisturbanceEstimate(0, np.zeros(3), np.inf).healthy
    assert not DisturbanceEstimate(0, np.zeros(3), np.inf, fault="non-finite input").healthy


def test_transition_batch_validates():
    TransitionBatch(np.zeros((2, 3)), np.zeros((2, 1)), np.zeros((2, 3)), np.full(2, 0.01))
    with pytest.raises(InvalidInputError, match="dt_s"):
        TransitionBatch(np.zeros((2, 3)), np.zeros((2, 1)), np.zeros((2, 3)), np.zeros(2))
    with pytest.raises(InvalidInputError, match="non-finite"):
        TransitionBatch(np.full((2, 3), np.nan), np.zeros((2, 1)), np.zeros((2, 3)), np.full(2, 0.01))


def test_manual_clock_never_goes_back():
    c = ManualClock()
    assert c.advance(10) == 10
    c.set(25)
    assert c.now_ns() == 25
    with pytest.raises(InvalidInputError):
        c.set(5)
    with pytest.raises(InvalidInputError):
        c.advance(-1)


def test_xdot_single_and_batch(unicycle):
    x = np.array([0.0, 0.0, 0.5, 1.0])
    u = np.array([0.2, -0.4])
    single = xdot(unicycle, x, u)
    batch = xdot(unicycle, np.stack([x, x]), np.stack([u, u]))
    np.testing.assert_allclose(batch, np.stack([single, single]))
    np.testing.assert_allclose(single, unicycle.f(x) + unicycle.g(x) @ u)


def test_fault_of_names_only_the_masked_environments() -> None:
    from resdob.core import DisturbanceEstimate

    d = np.zeros((3, 2))
    masked = DisturbanceEstimate(0, d, np.zeros(3), fault="non-finite input", faulted=np.array([False, True, False]))
    assert [masked.fault_of(i) for i in range(3)] == [None, "non-finite input", None]
    everyone = DisturbanceEstimate(0, d, np.zeros(3), fault="gap")  # no mask: the fault applies to all
    assert [everyone.fault_of(i) for i in range(3)] == ["gap"] * 3
    assert DisturbanceEstimate(0, d, np.zeros(3)).fault_of(1) is None
