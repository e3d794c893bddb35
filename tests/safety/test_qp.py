"""The QP: exact fast path against OSQP, optimality, slack."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from resdob.safety import OsqpBatch, OsqpQP, normalise_rows, solve_exact

LO = np.array([-1.0, -2.0])
HI = np.array([1.0, 2.0])


def _osqp(weights: np.ndarray, lo: np.ndarray = LO, hi: np.ndarray = HI) -> OsqpQP:
    return OsqpQP(
        weights, lo, hi, capacity=12, slack_weight=100.0, eps_abs=1e-9, eps_rel=1e-9, max_iter=50000, polish=True
    )


def _problem(seed: int, k: int, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(1, k, 2))
    b = rng.normal(size=(1, k)) * scale
    u0 = rng.uniform(-2.5, 2.5, size=(1, 2))
    w = rng.uniform(0.2, 3.0, size=2)
    return a, b, u0, w


@settings(max_examples=60)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 12), scale=st.floats(0.05, 1.0))
def test_exact_agrees_with_osqp_to_1e_6(seed: int, k: int, scale: float) -> None:
    a, b, u0, w = _problem(seed, k, scale)
    an, bn, _ = normalise_rows(a, b, w)
    sol = solve_exact(u0, an, bn, w, LO, HI)
    u, s, status, _ = _osqp(w).solve(u0[0], an[0], bn[0])
    # OSQP (first order) can stall on slivers of nearly parallel rows; the filter then
    # falls back to the exact answer. Agreement is required wherever OSQP converges;
    # test_osqp_converges_on_most_random_problems bounds how rare the stalls are.
    assume(status == "solved")
    if sol.feasible[0]:
        np.testing.assert_allclose(sol.u[0], u, atol=1e-6)
        assert sol.slack[0] == 0.0 and s <= 1e-6
        assert np.all((an[0] @ sol.u[0]) >= bn[0] - 1e-8)
    else:
        # Infeasible: the exact path minimises the shared slack first; OSQP's weighted
        # slack can never be smaller, and both relax the rows by what they report.
        assert sol.slack[0] > 0
        assert sol.slack[0] <= s + 1e-6
        assert np.all((an[0] @ sol.u[0]) + sol.slack[0] >= bn[0] - 1e-7)
    assert np.all(sol.u[0] >= LO) and np.all(sol.u[0] <= HI)


@settings(max_examples=40)
@given(seed=st.integers(0, 2**31 - 1), k=st.integers(1, 10))
def test_exact_is_optimal_against_sampled_feasible_points(seed: int, k: int) -> None:
    """No feasible point (sampled densely) has a lower cost than the exact solution."""
    a, b, u0, w = _problem(seed, k, 0.3)
    an, bn, _ = normalise_rows(a, b, w)
    sol = solve_exact(u0, an, bn, w, LO, HI)
    grid = np.stack(np.meshgrid(np.linspace(-1, 1, 161), np.linspace(-2, 2, 321)), axis=-1).reshape(-1, 2)
    if sol.feasible[0]:
        ok = np.all(grid @ an[0].T >= bn[0], axis=1)
    else:
        ok = np.all(grid @ an[0].T + sol.slack[0] >= bn[0] - 1e-9, axis=1)
        viol = np.max(bn[0] - grid @ an[0].T, axis=1)
        assert viol.min() >= sol.slack[0] - 1e-9  # s* is the minimal uniform relaxation
    cost = lambda u: 0.5 * np.sum(w * (u - u0[0]) ** 2, axis=-1)  # noqa: E731
    if ok.any():
        assert cost(sol.u[0]) <= cost(grid[ok]).min() + 1e-9


def test_osqp_converges_on_most_random_problems() -> None:
    solved = agree = 0
    trials = 300
    for seed in range(trials):
        a, b, u0, w = _problem(seed, 1 + seed % 12, 0.05 + (seed % 20) / 20)
        an, bn, _ = normalise_rows(a, b, w)
        sol = solve_exact(u0, an, bn, w, LO, HI)
        u, s, status, _ = _osqp(w).solve(u0[0], an[0], bn[0])
        if status == "solved":
            solved += 1
            agree += bool(np.abs(u - sol.u[0]).max() <= 1e-6) if sol.feasible[0] else bool(sol.slack[0] <= s + 1e-6)
    assert solved >= 0.97 * trials
    assert agree == solved


def test_unconstrained_returns_nominal_and_box_clips() -> None:
    w = np.ones(2)
    a = np.array([[[1.0, 0.0]]])
    b = np.array([[-10.0]])
    an, bn, _ = normalise_rows(a, b, w)
    sol = solve_exact(np.array([[0.3, -0.4]]), an, bn, w, LO, HI)
    np.testing.assert_array_equal(sol.u[0], [0.3, -0.4])
    assert sol.stage[0] == 0
    sol = solve_exact(np.array([[3.0, -4.0]]), an, bn, w, LO, HI)
    np.testing.assert_allclose(sol.u[0], [1.0, -2.0])


def test_single_active_constraint_is_the_weighted_projection() -> None:
    w = np.array([1.0, 4.0])
    a = np.array([[[1.0, 1.0]]])
    b = np.array([[0.5]])
    an, bn, _ = normalise_rows(a, b, w)
    sol = solve_exact(np.zeros((1, 2)), an, bn, w, LO, HI)
    # min u1² + 4u2² (halved) s.t. u1 + u2 ≥ 0.5 → u = (0.4, 0.1).
    np.testing.assert_allclose(sol.u[0], [0.4, 0.1], atol=1e-12)
    assert sol.stage[0] == 1


def test_zero_rows_are_reported_not_solved() -> None:
    w = np.ones(2)
    a = np.zeros((1, 2, 2))
    a[0, 1] = [1.0, 0.0]
    b = np.array([[0.7, 0.0]])
    an, bn, const = normalise_rows(a, b, w)
    assert const[0] == 0.7 and bn[0, 0] < -1e29
    sol = solve_exact(np.array([[-0.5, 0.0]]), an, bn, w, LO, HI)
    np.testing.assert_allclose(sol.u[0], [0.0, 0.0], atol=1e-12)


def test_one_control_exact_matches_osqp() -> None:
    rng = np.random.default_rng(5)
    lo, hi = np.array([-1.0]), np.array([1.0])
    w = np.array([2.0])
    for _ in range(50):
        k = int(rng.integers(1, 6))
        a = rng.normal(size=(1, k, 1))
        b = rng.normal(size=(1, k)) * 0.5
        u0 = rng.uniform(-2, 2, size=(1, 1))
        an, bn, _ = normalise_rows(a, b, w)
        sol = solve_exact(u0, an, bn, w, lo, hi)
        u, s, _status, _ = _osqp(w, lo, hi).solve(u0[0], an[0], bn[0])
        if sol.feasible[0]:
            np.testing.assert_allclose(sol.u[0], u, atol=1e-6)
        else:
            assert sol.slack[0] <= s + 1e-6


def test_batch_equals_row_by_row() -> None:
    rng = np.random.default_rng(11)
    n, k = 64, 9
    a = rng.normal(size=(n, k, 2))
    b = rng.normal(size=(n, k)) * 0.6 - rng.uniform(0.0, 3.0, size=(n, 1)) ** 2
    u0 = rng.uniform(-2, 2, size=(n, 2))
    w = np.array([1.0, 0.5])
    an, bn, _ = normalise_rows(a, b, w)
    batch = solve_exact(u0, an, bn, w, LO, HI)
    assert set(np.unique(batch.stage)) >= {0, 1, 2, 3}
    for i in range(n):
        one = solve_exact(u0[i : i + 1], an[i : i + 1], bn[i : i + 1], w, LO, HI)
        np.testing.assert_array_equal(one.u[0], batch.u[i])
        assert one.slack[0] == batch.slack[i]


def _batch(m: int, max_iter: int) -> OsqpBatch:
    return OsqpBatch(
        np.ones(m),
        -np.ones(m),
        np.ones(m),
        np.zeros(m),
        slack_weight=100.0,
        eps=1e-9,
        max_iter=max_iter,
        polish=True,
        exact_tol=1e-9,
    )


def test_osqp_batch_solves_each_environment_and_falls_back_when_osqp_fails() -> None:
    # Two environments, two controls: the nominal action violates u₀ + u₁ ≥ 1 in the first only.
    a = np.array([[[1.0, 1.0]], [[1.0, 0.0]]])
    b = np.array([[1.0], [-0.5]])
    an, bn, const = normalise_rows(a, b, np.ones(2))
    u0 = np.array([[0.0, 0.0], [0.3, -0.2]])
    ref = solve_exact(u0, an, bn, np.ones(2), -np.ones(2), np.ones(2))
    for max_iter in (50000, 1):  # 1 iteration: OSQP stops early and the exact answer stands in
        u, feasible, iters = _batch(2, max_iter).solve(u0, an, bn, const)
        np.testing.assert_allclose(u, ref.u, atol=1e-6)
        assert feasible.tolist() == [True, True] and (iters >= 1).all()
    # Three controls have no exact solver: a failed OSQP solve gives the backup action, infeasible.
    a3 = np.array([[[1.0, 1.0, 1.0]]])
    an3, bn3, const3 = normalise_rows(a3, np.array([[1.5]]), np.ones(3))
    u, feasible, _ = _batch(3, 1).solve(np.zeros((1, 3)), an3, bn3, const3)
    assert u.tolist() == [[0.0, 0.0, 0.0]] and not feasible[0]
    u, feasible, _ = _batch(3, 50000).solve(np.zeros((1, 3)), an3, bn3, const3)
    np.testing.assert_allclose(u, [[0.5, 0.5, 0.5]], atol=1e-6)
    assert feasible[0]
