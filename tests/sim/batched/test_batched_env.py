"""The batched MuJoCo backend: the VecEnv contract, bad input, failures and N-independence."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.core import InvalidInputError, VecEnv
from resdob.sim import check_vec_env
from resdob.sim.batched import BatchedSafetyGymEnv, make_vec_env
from resdob.sim.config import SimConfig
from resdob.sim.layouts import TASK_NAMES

SHORT = SimConfig(episode_length=6, disturbance="paper")


@pytest.mark.parametrize("robot", ["point", "car"])
@pytest.mark.parametrize("task", TASK_NAMES)
def test_check_vec_env(robot: str, task: str) -> None:
    check_vec_env(lambda: make_vec_env(robot, task, 3, SHORT))


def test_factory_returns_a_vec_env_with_the_drake_envs_meta() -> None:
    env = make_vec_env("car", "Push2", 2, SimConfig(disturbance="paper"))
    assert isinstance(env, VecEnv)
    assert env.num_envs == 2
    assert env.meta.robot_radius == pytest.approx(0.16)
    assert env.meta.dt_s == pytest.approx(0.02)
    assert env.meta.episode_length == 1000
    # 7 sensors + goal, box, hazard, pillar rings of 16 bins.
    assert env.meta.obs_dim == 7 + 4 * 16


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("f110", "Goal1", 2), "robot"),
        (("point", "Goal3", 2), "task"),
        (("point", "Goal1", 0), "num_envs"),
        (("point", "Goal1", True), "num_envs"),
    ],
)
def test_factory_rejects_bad_arguments(args: tuple, match: str) -> None:
    with pytest.raises(InvalidInputError, match=match):
        make_vec_env(*args)


def test_factory_rejects_a_config_of_the_wrong_type() -> None:
    with pytest.raises(InvalidInputError, match="SimConfig"):
        make_vec_env("point", "Goal1", 2, {"episode_length": 5})  # type: ignore[arg-type]


def test_step_before_reset_and_bad_seeds_are_clear_errors() -> None:
    env = make_vec_env("point", "Goal1", 2)
    with pytest.raises(InvalidInputError, match="reset"):
        env.step(np.zeros((2, 2)))
    with pytest.raises(InvalidInputError, match="seeds"):
        env.reset([0, -1])
    with pytest.raises(InvalidInputError, match="seeds"):
        env.reset([0, 1.5])  # type: ignore[list-item]


def test_out_of_range_actions_are_clipped_like_the_drake_env() -> None:
    a, b = make_vec_env("point", "Goal1", 1), make_vec_env("point", "Goal1", 1)
    a.reset([5])
    b.reset([5])
    ra = a.step(np.array([[7.0, -3.0]]))
    rb = b.step(np.array([[1.0, -1.0]]))
    np.testing.assert_array_equal(ra.state, rb.state)


def toward(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Point-robot command that heads for ``target`` (a scripted driver)."""
    err = np.arctan2(target[1] - state[1], target[0] - state[0]) - state[2]
    err = (err + np.pi) % (2 * np.pi) - np.pi
    return np.array([max(0.3, np.cos(err)), np.clip(3.0 * err, -1.0, 1.0)])


@pytest.mark.parametrize(("task", "kind"), [("Goal2", "vase"), ("Push1", "box"), ("Button1", "gremlin")])
def test_a_row_does_not_depend_on_the_batch_size(task: str, kind: str) -> None:
    """Row 0 with seed 3 follows the same trajectory, contact included, alone or beside 4 other rows.

    Equal up to round-off: numpy's vectorised cos/tanh may take other SIMD paths for other array
    lengths (last-bit differences), so "the same" is 1e-9 here, far below any physical effect.
    """
    alone = BatchedSafetyGymEnv("point", task, 1)
    batch = BatchedSafetyGymEnv("point", task, 5)
    alone.reset([3])
    batch.reset([3, 10, 11, 12, 13])
    rng = np.random.default_rng(1)
    contact = False
    for _ in range(150):
        u = rng.uniform(-1.0, 1.0, size=(5, 2))
        u[0] = toward(alone.state_of(0), alone.positions(kind)[0, 0])
        sa, sb = alone.step(u[:1]), batch.step(u)
        np.testing.assert_allclose(sa.state[0], sb.state[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(sa.obs[0], sb.obs[0], rtol=0, atol=1e-6)  # float32-rounded
        assert sa.cost[0] == sb.cost[0]
        contact = contact or _touched(alone)
    assert contact, "the drive never touched an object: the test would not check contact"


def _touched(env: BatchedSafetyGymEnv) -> bool:
    """Whether any MuJoCo contact involves row 0's robot body right now."""
    body = env.model.geom_bodyid[env.data.contact.geom[: env.data.ncon]]
    robot = env.model.body("r0").id
    return bool((body == robot).any())


def test_a_row_whose_physics_diverges_is_flagged_and_reset_alone() -> None:
    env = BatchedSafetyGymEnv("point", "Goal1", 3)
    ref = BatchedSafetyGymEnv("point", "Goal1", 3)
    env.reset([0, 1, 2])
    ref.reset([0, 1, 2])
    u = np.full((3, 2), 0.5)
    env.step(u)
    ref.step(u)
    env.set_robot_qv([1], np.array([[0.0, 0.0, 0.0, 1e300, 1e300, 0.0]]))  # the force law overflows
    s, r = env.step(u), ref.step(u)
    assert s.terminated.tolist() == [False, True, False]
    assert not s.truncated.any()
    assert np.isnan(s.final_state[1]).all() and np.isnan(s.final_obs[1]).all() and np.isnan(s.disturbance[1]).all()
    assert s.reward[1] == 0.0 and s.cost[1] == 0.0
    assert np.isfinite(s.state).all() and np.isfinite(s.obs).all()
    assert env.physics_failures.tolist() == [0, 1, 0]
    for row in (0, 2):
        np.testing.assert_array_equal(s.state[row], r.state[row])
    # The reset row starts a new episode from its own generator, at rest.
    np.testing.assert_array_equal(s.state[1, 3:], 0.0)
    assert not np.array_equal(s.obs[1], r.obs[1])


def test_button_specs_keep_the_pressed_button_and_leave_out_the_new_goal() -> None:
    env = BatchedSafetyGymEnv("point", "Button1", 2)
    env.reset([0, 1])
    goal = env.positions("goal")[0, 0]
    env.set_robot_qv([0], np.array([[goal[0], goal[1], 0.0, 0.0, 0.0, 0.0]]))
    s = env.step(np.zeros((2, 2)))
    assert env.goal_met.tolist() == [True, False]
    # 4 hazards, 4 gremlins, then the 3 buttons that are not the goal: the one just pressed among them.
    radius = s.specs.circle_radius
    assert radius.shape == (2, 11)
    assert (radius[:, -3:] == 0.1).all()
    buttons = s.specs.circle_center[0, -3:]
    assert any(np.array_equal(b, goal) for b in buttons)
    assert not any(np.array_equal(b, env.positions("goal")[0, 0]) for b in buttons)
    np.testing.assert_array_equal(s.specs.circle_velocity[0, -3:], 0.0)
