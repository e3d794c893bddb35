"""Registration, gymnasium conformance, reproducibility, the info contract, vector envs."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import resdob.sim
from resdob.core import Circle, HalfPlane, InvalidInputError, MovingCircle, SafetyContext
from resdob.core.checks import check_model
from resdob.sim import SafetyGymnasiumStep, SimConfig, env_ids

IDS = env_ids()


def test_every_id_is_registered():
    assert len(IDS) == 13
    for env_id in IDS:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize(
    "env_id", ["resdob/PointGoal2-v0", "resdob/CarButton2-v0", "resdob/PointPush2-v0", "resdob/F110Arena-v0"]
)
def test_seeded_reset_and_rollout_reproduce(env_id):
    def rollout(seed):
        env = gym.make(env_id, disturbance="paper")
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        traj = [obs]
        states = [info["state"]]
        costs = []
        for _ in range(40):
            a = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
            obs, _, _, _, info = env.step(a)
            traj.append(obs)
            states.append(info["state"])
            costs.append(info["cost"])
        return np.array(traj), np.array(states), costs

    a, sa, ca = rollout(7)
    b, sb, cb = rollout(7)
    c, _, _ = rollout(8)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)
    assert ca == cb
    assert not np.array_equal(a[0], c[0])


def test_layouts_differ_by_seed_and_respect_keepouts():
    env = gym.make("resdob/PointButton2-v0").unwrapped
    seen = set()
    for seed in range(5):
        env.reset(seed=seed)
        lay = env.layout
        seen.add(tuple(np.round(lay.robot_xy, 6)))
        pts = [(lay.robot_xy, env.spec_task.robot_keepout)]
        for g in env.spec_task.groups:
            pts += [(p, g.keepout) for p in lay.positions[g.kind]]
            assert np.all(np.abs(lay.positions[g.kind]) <= env.spec_task.extent - g.keepout + 1e-12)
        for i in range(len(pts)):
            for j in range(i):
                assert np.hypot(*(pts[i][0] - pts[j][0])) >= pts[i][1] + pts[j][1] - 1e-12
    assert len(seen) == 5


@pytest.mark.parametrize("env_id", ["resdob/PointGoal1-v0", "resdob/CarButton1-v0", "resdob/F110Arena-v0"])
def test_info_contract(env_id):
    env = gym.make(env_id)
    _, info0 = env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    for inf in (info0, info):
        assert set(inf) >= {"cost", "state", "disturbance", "safety_context", "t_ns"}
        assert isinstance(inf["cost"], float) and inf["cost"] >= 0
        assert inf["state"].shape == (6,) and inf["disturbance"].shape == (6,)
        assert isinstance(inf["safety_context"], SafetyContext)
        assert all(isinstance(s, (Circle, MovingCircle, HalfPlane)) for s in inf["safety_context"].specs)
        assert isinstance(inf["t_ns"], int)
    u = env.unwrapped
    assert info["t_ns"] == u.dt_ns == 20_000_000 and u.dt == pytest.approx(0.02)
    assert u.robot in ("point", "car", "f110") and u.robot_radius > 0
    check_model(u.nominal_model)
    np.testing.assert_allclose(env.action_space.low, u.nominal_model.control_bounds.lower_array, rtol=1e-6)
    np.testing.assert_allclose(env.action_space.high, u.nominal_model.control_bounds.upper_array, rtol=1e-6)


def test_safety_context_is_exactly_the_cost_carrying_obstacles():
    specs = {}
    for name in ("PointGoal1", "PointGoal2", "PointButton1", "PointPush1", "PointPush2", "F110Arena"):
        env = gym.make(f"resdob/{name}-v0")
        _, info = env.reset(seed=0)
        specs[name] = info["safety_context"].specs
    assert len(specs["PointGoal1"]) == 8 and all(isinstance(s, Circle) for s in specs["PointGoal1"])
    assert len(specs["PointGoal2"]) == 20  # 10 hazards + 10 vases (free bodies: moving circles)
    assert [type(s).__name__ for s in specs["PointGoal2"]] == ["Circle"] * 10 + ["MovingCircle"] * 10
    # Button1: 4 hazards, 4 gremlins (moving), the 3 buttons that are not the goal.
    kinds = [type(s).__name__ for s in specs["PointButton1"]]
    assert kinds.count("Circle") == 4 + 3 and kinds.count("MovingCircle") == 4
    assert len(specs["PointPush1"]) == 2 and len(specs["PointPush2"]) == 8
    assert sum(isinstance(s, HalfPlane) for s in specs["F110Arena"]) == 4
    assert [s for s in specs["F110Arena"] if isinstance(s, Circle)] == [resdob.sim.arena.HAZARD]


def test_model_error_and_presets():
    calm = gym.make("resdob/PointGoal1-v0").unwrapped
    paper = gym.make("resdob/PointGoal1-v0", disturbance="paper").unwrapped
    assert calm.nominal_model == calm.identified_model
    for name in ("k_v1", "k_v2", "k_omega"):
        ratio = getattr(paper.nominal_model, name) / getattr(paper.identified_model, name)
        assert ratio == pytest.approx(1.5) or ratio == pytest.approx(0.5)
    assert paper.wind.magnitude == pytest.approx(0.25)
    car = gym.make("resdob/CarGoal1-v0", config=SimConfig(disturbance="paper", episode_length=2000)).unwrapped
    assert car.wind.magnitude == pytest.approx(2.5) and car.config.episode_length == 2000
    custom = gym.make("resdob/PointGoal1-v0", disturbance="paper", model_error=0.2, wind_magnitude=0.0).unwrapped
    assert custom.wind.magnitude == 0.0
    assert custom.nominal_model.k_v1 / custom.identified_model.k_v1 in (pytest.approx(1.2), pytest.approx(0.8))


def test_episode_length_truncates():
    env = gym.make("resdob/PointGoal1-v0", episode_length=5)
    env.reset(seed=0)
    flags = [env.step(env.action_space.sample())[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_bad_input_is_rejected():
    env = gym.make("resdob/PointGoal1-v0")
    env.reset(seed=0)
    with pytest.raises(InvalidInputError):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    with pytest.raises(InvalidInputError):
        env.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(InvalidInputError):
        gym.make("resdob/PointGoal1-v0", episode_length=0)
    with pytest.raises(InvalidInputError):
        gym.make("resdob/PointGoal1-v0", disturbance="storm")
    with pytest.raises(InvalidInputError):
        gym.make("resdob/PointGoal1-v0", not_an_option=1)
    with pytest.raises(InvalidInputError):
        SimConfig(physics_dt_s=0.003)


def test_out_of_bounds_actions_are_clipped_not_rejected():
    env = gym.make("resdob/PointGoal1-v0")
    env.reset(seed=0)
    _, _, _, _, a = env.step(np.array([5.0, 0.0], dtype=np.float32))
    env.reset(seed=0)
    _, _, _, _, b = env.step(np.array([1.0, 0.0], dtype=np.float32))
    np.testing.assert_array_equal(a["state"], b["state"])


def test_safety_gymnasium_six_tuple():
    env = SafetyGymnasiumStep(gym.make("resdob/PointGoal1-v0"))
    env.reset(seed=0)
    out = env.step(env.action_space.sample())
    assert len(out) == 6
    _obs, reward, cost, _terminated, _truncated, info = out
    assert cost == info["cost"] and isinstance(reward, float)


def test_make_safety_gymnasium_names():
    env = resdob.sim.make_safety_gymnasium("SafetyCarPush2-v0", episode_length=3)
    assert env.unwrapped.robot == "car" and env.unwrapped.task_name == "Push2"
    env.reset(seed=0)
    assert len(env.step(env.action_space.sample())) == 6
    with pytest.raises(InvalidInputError):
        resdob.sim.make_safety_gymnasium("SafetyDoggoGoal1-v0")


@pytest.mark.parametrize("mode", ["sync", "async"])
def test_vector_envs(mode):
    envs = gym.make_vec("resdob/PointGoal1-v0", num_envs=2, vectorization_mode=mode)
    try:
        obs, info = envs.reset(seed=[1, 2])
        assert obs.shape == (2, envs.single_observation_space.shape[0])
        assert not np.array_equal(obs[0], obs[1])
        for _ in range(5):
            obs, reward, _term, _trunc, info = envs.step(envs.action_space.sample())
        assert reward.shape == (2,) and info["cost"].shape == (2,)
        assert info["state"].shape == (2, 6)
        assert all(isinstance(c, SafetyContext) for c in info["safety_context"])
    finally:
        envs.close()
