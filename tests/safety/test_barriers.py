"""Barrier functions: values, scalar-generic evaluation, vectorised kernel, packing."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.autodiffutils import InitializeAutoDiff
from pydrake.symbolic import Evaluate, MakeVectorContinuousVariable

from resdob.core import Circle, HalfPlane, InvalidInputError, MovingCircle, SafetyContext
from resdob.safety import barrier, barrier_terms, pack_specs
from tests.safety.helpers import random_scene

R = 0.15


def test_circle_value_is_distance_minus_radii() -> None:
    spec = Circle((1.0, 2.0), 0.5)
    x = np.array([4.0, 6.0, 0, 0, 0, 0])
    assert barrier(spec, x, robot_radius=R) == pytest.approx(5.0 - 0.5 - R)


def test_moving_circle_moves_with_time() -> None:
    spec = MovingCircle((0.0, 0.0), (1.0, 0.0), 0.2)
    x = np.array([3.0, 0.0, 0, 0, 0, 0])
    assert barrier(spec, x, 0.0, robot_radius=R) == pytest.approx(3.0 - 0.2 - R)
    assert barrier(spec, x, 2.0, robot_radius=R) == pytest.approx(1.0 - 0.2 - R)


def test_half_plane_is_signed_distance() -> None:
    wall = HalfPlane((0.0, -1.0), -2.1)  # safe where y ≤ 2.1
    assert barrier(wall, np.array([0.0, 1.0, 0, 0, 0, 0]), robot_radius=R) == pytest.approx(1.1 - R)
    assert barrier(wall, np.array([0.0, 2.5, 0, 0, 0, 0]), robot_radius=R) < 0


def test_position_indices_are_respected() -> None:
    spec = Circle((0.0, 0.0), 1.0)
    x = np.array([9.0, 9.0, 3.0, 4.0])
    assert barrier(spec, x, robot_radius=0.0, position_indices=(2, 3)) == pytest.approx(4.0)


@pytest.mark.parametrize(
    "spec",
    [Circle((0.3, -0.2), 0.4), MovingCircle((0.3, -0.2), (0.5, -0.1), 0.4), HalfPlane((0.6, 0.8), -1.0)],
)
def test_scalar_generic_autodiff_and_symbolic_agree(spec: object) -> None:
    x = np.array([1.1, 0.7, 0.2, 0.5, 0.0, 0.1])
    value = barrier(spec, x, 0.3, robot_radius=R)  # type: ignore[arg-type]
    xa = InitializeAutoDiff(x).reshape(-1)
    ha = barrier(spec, xa, 0.3, robot_radius=R)  # type: ignore[arg-type]
    assert ha.value() == pytest.approx(value, abs=1e-12)
    xs = MakeVectorContinuousVariable(6, "x")
    hs = barrier(spec, xs, 0.3, robot_radius=R)  # type: ignore[arg-type]
    env = {xs[i]: float(x[i]) for i in range(6)}
    assert float(Evaluate(np.array([[hs]]), env)[0, 0]) == pytest.approx(value, abs=1e-12)
    assert ha.derivatives().shape == (6,)


def test_kernel_matches_scalar_function_and_autodiff_gradient() -> None:
    rng = np.random.default_rng(3)
    specs = random_scene(rng)
    x = np.array([0.4, -0.3, 0.0, 0.0, 0.0, 0.0])
    bt = barrier_terms(x[None, :2], pack_specs([specs]), R)
    o = bt.order
    for k, spec in enumerate(specs):
        xa = InitializeAutoDiff(x[:2]).reshape(-1)
        ha = barrier(spec, np.array([xa[0], xa[1]], dtype=object), robot_radius=R)
        assert bt.h[0, o[k]] == pytest.approx(ha.value(), abs=1e-12)
        grad = ha.derivatives()
        np.testing.assert_allclose([bt.nx[0, o[k]], bt.ny[0, o[k]]], grad, atol=1e-12)
        vel = spec.velocity if isinstance(spec, MovingCircle) else (0.0, 0.0)
        np.testing.assert_allclose([bt.vx[0, o[k]], bt.vy[0, o[k]]], vel)


def test_pack_specs_keeps_order_and_rejects_mismatched_envs() -> None:
    a = (HalfPlane((1.0, 0.0), 0.0), Circle((1.0, 1.0), 0.2), MovingCircle((2.0, 0.0), (0.1, 0.0), 0.3))
    b = (HalfPlane((0.0, 1.0), 1.0), Circle((3.0, 1.0), 0.5), MovingCircle((0.0, 0.0), (0.0, 0.1), 0.1))
    packed = pack_specs([SafetyContext(a), SafetyContext(b)])
    assert packed.num_envs == 2 and packed.num_specs == 3
    assert packed.circle_radius.tolist() == [[0.2, 0.3], [0.5, 0.1]]
    assert list(packed.order) == [2, 0, 1]
    with pytest.raises(InvalidInputError):
        pack_specs([a, a[:2]])
    with pytest.raises(InvalidInputError):
        pack_specs([a, (a[1], a[0], a[2])])
