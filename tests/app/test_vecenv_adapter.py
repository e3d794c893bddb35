"""The Drake pools behind the VecEnv contract: arrays, spec order, auto-reset, the backend switch."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.app.envpool import InProcessPool, PoolVecEnv, spec_arrays
from resdob.app.training import TrainConfig, make_vec_env
from resdob.core import Circle, HalfPlane, InvalidInputError, MovingCircle, VecEnv
from resdob.safety import SpecBatch, pack_specs
from tests.learning.toy_env import toy_env


def test_spec_arrays_put_circles_and_moving_circles_first_then_planes():
    specs = [
        (HalfPlane((0.0, 1.0), -2.0), Circle((1.0, 2.0), 0.3), MovingCircle((3.0, 4.0), (0.5, -0.5), 0.2)),
        (HalfPlane((1.0, 0.0), 1.5), Circle((-1.0, 0.0), 0.4), MovingCircle((0.0, 0.0), (1.0, 0.0), 0.1)),
    ]
    a = spec_arrays(specs)
    np.testing.assert_array_equal(a.circle_center[0], [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(a.circle_velocity[0], [[0.0, 0.0], [0.5, -0.5]])
    np.testing.assert_array_equal(a.circle_radius[1], [0.4, 0.1])
    np.testing.assert_array_equal(a.plane_normal[:, 0], [[0.0, 1.0], [1.0, 0.0]])
    np.testing.assert_array_equal(a.plane_offset[:, 0], [-2.0, 1.5])
    got = SpecBatch.from_arrays(a.circle_center, a.circle_velocity, a.circle_radius, a.plane_normal, a.plane_offset)
    np.testing.assert_array_equal(got.data, pack_specs(specs).data)  # the same rows the filter got before
    with pytest.raises(InvalidInputError):
        spec_arrays([specs[0], specs[0][:2]])


def test_pool_vec_env_steps_resets_and_reports_final_rows():
    env = PoolVecEnv(InProcessPool(toy_env, 2, episode_length=5), episode_length=5)
    try:
        assert isinstance(env, VecEnv) and env.num_envs == 2 and env.meta.episode_length == 5
        first = env.reset([1, 2])
        assert first.obs.shape == (2, env.meta.obs_dim) and first.specs.circle_radius.shape == (2, 1)
        u = np.array([[1.0, 0.0], [0.5, 0.1]])
        for k in range(5):
            r = env.step(u)
            assert r.reward.shape == r.cost.shape == (2,) and np.isfinite(r.disturbance).all()
            if k < 4:
                assert not r.done.any()
                np.testing.assert_array_equal(r.obs, r.final_obs)
                np.testing.assert_array_equal(r.state, r.final_state)
        assert r.truncated.all() and not r.terminated.any()
        # reset rows start the next episode at the origin; the final rows are where the episode ended
        np.testing.assert_array_equal(r.state[:, 0], 0.0)
        assert (r.final_state[:, 0] > 0.0).all()
        assert not np.array_equal(r.obs, r.final_obs)
    finally:
        env.close()


def test_backend_mujoco_builds_the_batched_env_from_the_cli_task_names():
    from resdob.sim.batched import BatchedSafetyGymEnv

    cfg = TrainConfig(backend="mujoco", num_envs=2, task="goal1")
    with pytest.raises(InvalidInputError, match="env_factory"):
        make_vec_env(cfg, env_factory=toy_env)
    env = make_vec_env(cfg)
    try:
        assert isinstance(env, BatchedSafetyGymEnv) and isinstance(env, VecEnv) and env.num_envs == 2
        first = env.reset([0, 1])
        assert first.obs.shape == (2, env.meta.obs_dim) and first.specs.num_envs == 2
    finally:
        env.close()
    with pytest.raises(InvalidInputError):
        TrainConfig(backend="bullet")  # type: ignore[arg-type]
