"""Conformance check of a :class:`~resdob.core.VecEnv`, like Gymnasium's ``check_env``.

Every backend (the batched MuJoCo envs, the pool of Drake envs) is held to the
same contract by :func:`check_vec_env`: shapes and dtypes of every result,
auto-reset on the time limit, seeded reproducibility, rows independent of one
another, and clear errors on bad input. It raises ``AssertionError`` naming the
first broken promise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import numpy as np

from resdob.core import SpecArrays, VecEnv, VecReset, VecStepResult
from resdob.core.checks import _expect_invalid  # the same helper as the core checks


def _check_specs(specs: SpecArrays, n: int, where: str) -> None:
    if not isinstance(specs, SpecArrays):
        raise AssertionError(f"{where}: specs must be SpecArrays, got {type(specs).__name__}")
    if specs.num_envs != n:
        raise AssertionError(f"{where}: specs has {specs.num_envs} rows, expected {n}")
    for name in ("circle_center", "circle_velocity", "circle_radius", "plane_normal", "plane_offset"):
        arr = getattr(specs, name)
        if not np.all(np.isfinite(arr)):
            raise AssertionError(f"{where}: specs.{name} holds non-finite values")
    if np.any(specs.circle_radius < 0):
        raise AssertionError(f"{where}: negative circle radius")
    if specs.plane_normal.shape[1] and not np.allclose(np.linalg.norm(specs.plane_normal, axis=2), 1.0):
        raise AssertionError(f"{where}: plane normals must be unit vectors")


def _array(value: Any, shape: tuple[int, ...], dtype: type, where: str) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise AssertionError(f"{where}: expected an ndarray, got {type(value).__name__}")
    if value.shape != shape:
        raise AssertionError(f"{where}: shape {value.shape}, expected {shape}")
    if not np.issubdtype(value.dtype, dtype):
        raise AssertionError(f"{where}: dtype {value.dtype}, expected {np.dtype(dtype).name}")
    return value


def _check_reset(r: VecReset, n: int, obs_dim: int, state_dim: int) -> None:
    if not isinstance(r, VecReset):
        raise AssertionError(f"reset must return VecReset, got {type(r).__name__}")
    for name, dim in (("obs", obs_dim), ("state", state_dim)):
        arr = _array(getattr(r, name), (n, dim), np.floating, f"reset().{name}")
        if not np.all(np.isfinite(arr)):
            raise AssertionError(f"reset().{name} holds non-finite values")
    _check_specs(r.specs, n, "reset()")


def _check_step(s: VecStepResult, n: int, obs_dim: int, state_dim: int) -> None:
    if not isinstance(s, VecStepResult):
        raise AssertionError(f"step must return VecStepResult, got {type(s).__name__}")
    for name, dim in (("obs", obs_dim), ("final_obs", obs_dim)):
        _array(getattr(s, name), (n, dim), np.floating, f"step().{name}")
    for name in ("state", "final_state", "disturbance"):
        _array(getattr(s, name), (n, state_dim), np.floating, f"step().{name}")
    for name in ("reward", "cost"):
        _array(getattr(s, name), (n,), np.floating, f"step().{name}")
    for name in ("terminated", "truncated"):
        _array(getattr(s, name), (n,), np.bool_, f"step().{name}")
    if not (np.all(np.isfinite(s.obs)) and np.all(np.isfinite(s.state))):
        raise AssertionError("step(): obs and state must be finite (rows are reset after a failure)")
    live = ~s.terminated
    if not (np.all(np.isfinite(s.reward[live])) and np.all(np.isfinite(s.cost[live]))):
        raise AssertionError("step(): reward and cost must be finite")
    if np.any(s.cost < 0):
        raise AssertionError("step(): cost must be >= 0")
    keep = ~s.done
    if not (np.array_equal(s.obs[keep], s.final_obs[keep]) and np.array_equal(s.state[keep], s.final_state[keep])):
        raise AssertionError("step(): final_obs/final_state must equal obs/state in rows that did not reset")
    _check_specs(s.specs, n, "step()")


def _results(s: VecStepResult) -> tuple[np.ndarray, ...]:
    return (s.obs, s.reward, s.cost, s.terminated, s.truncated, s.state, s.final_obs, s.disturbance)


def check_vec_env(make: Callable[[], VecEnv], *, steps: int | None = None, seed: int = 0) -> None:
    """Run the VecEnv contract on envs built by ``make`` (it is called twice; give it ``N ≥ 2``).

    Args:
        make: Builds a fresh env of the backend under test.
        steps: Steps per rollout; by default ``episode_length + 2`` so every row
            is truncated and auto-reset once (keep ``episode_length`` short).
        seed: Seed of the rows and of the random actions.

    Raises:
        AssertionError: The first broken promise, named.
    """
    env = make()
    other = make()
    try:
        if not isinstance(env, VecEnv):
            raise AssertionError(f"{type(env).__name__} does not implement the VecEnv protocol")
        n, meta = env.num_envs, env.meta
        if n < 2:
            raise AssertionError("check_vec_env needs num_envs >= 2 to check row independence")
        model = meta.nominal_model
        nx, nu = model.state_dim, model.control_dim
        if not (meta.obs_dim > 0 and meta.dt_s > 0 and meta.robot_radius > 0 and meta.episode_length > 0):
            raise AssertionError(f"meta must have positive obs_dim, dt_s, robot_radius, episode_length: {meta}")
        length = meta.episode_length + 2 if steps is None else steps
        lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
        rng = np.random.default_rng(seed)
        actions = rng.uniform(lo, hi, size=(length, n, nu))
        seeds = [seed + i for i in range(n)]

        _expect_invalid(lambda: env.reset(seeds[:-1]), "reset with too few seeds")
        first = env.reset(seeds)
        _check_reset(first, n, meta.obs_dim, nx)
        _expect_invalid(lambda: env.step(np.zeros((n + 1, nu))), "step with the wrong number of rows")
        for bad in (np.nan, np.inf):
            u = np.zeros((n, nu))
            u[n - 1, 0] = bad
            _expect_invalid(functools.partial(env.step, u), f"step with a {bad} action")

        run_a = []
        for t in range(length):
            s = env.step(actions[t])
            _check_step(s, n, meta.obs_dim, nx)
            run_a.append(s)
            if t + 1 == meta.episode_length and not np.all(s.done):
                raise AssertionError(f"rows must end their episode at episode_length={meta.episode_length}")
            if t + 1 < meta.episode_length and np.any(s.truncated):
                raise AssertionError(f"a row was truncated at step {t + 1} < episode_length")
        for t, s in enumerate(run_a):
            if t + 1 == meta.episode_length and np.array_equal(s.obs, s.final_obs):
                raise AssertionError("auto-reset rows must return the new episode's first obs, not the final one")

        # Same seeds and actions reproduce; a row does not depend on the other rows' seeds.
        again = env.reset(seeds)
        if not np.array_equal(again.obs, first.obs):
            raise AssertionError("reset with the same seeds must reproduce the observations")
        mixed = [seeds[0], *(seed + 1000 + i for i in range(1, n))]
        other.reset(mixed)
        for t in range(min(length, 20)):
            s_same = env.step(actions[t])
            s_other = other.step(actions[t])
            for a, b, c in zip(_results(s_same), _results(run_a[t]), _results(s_other)):
                if not np.array_equal(a, b, equal_nan=True):
                    raise AssertionError(f"step {t}: same seeds and actions gave different results")
                if not np.array_equal(a[0], c[0], equal_nan=True):
                    raise AssertionError(f"step {t}: row 0 changed when the other rows' seeds changed")
    finally:
        env.close()
        other.close()
