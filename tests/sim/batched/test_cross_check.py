"""The batched MuJoCo backend against the Drake reference on the same seeds and actions.

Contact-free motion: the two engines integrate the same force law with the
same semi-implicit Euler step (v⁺ = v + h·M⁻¹τ, q⁺ = q + h·v⁺) on the same
rigid body, so away from contact they differ by floating-point round-off only
(≈ 1e-15 m after 100 steps, measured); the tolerance, 1e-9 on the state, is
six orders above that and six below any physical effect. Observations are
float32, compared to 1e-6. With contact the engines' contact models differ
(MuJoCo's soft constraints vs Drake's Hunt–Crossley point contact), so there
the task statistics under one scripted driver are compared, within their noise.
"""

from __future__ import annotations

import numpy as np
import pytest

from resdob.core import Circle, MovingCircle, SafetyStep
from resdob.sim.batched import BatchedSafetyGymEnv
from resdob.sim.config import SimConfig
from resdob.sim.layouts import TASK_NAMES
from resdob.sim.safety_gym import SafetyGymEnv

BODY_KINDS = ("vase", "box", "pillar", "gremlin")


def toward(state: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Point-robot command that heads for ``target`` (the scripted driver)."""
    err = np.arctan2(target[1] - state[1], target[0] - state[0]) - state[2]
    err = (err + np.pi) % (2 * np.pi) - np.pi
    return np.array([max(0.3, np.cos(err)), np.clip(3.0 * err, -1.0, 1.0)])


def spec_rows(step: SafetyStep) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A Drake env's safety sets as (centres, velocities, radii) arrays, in its order."""
    c, v, r = [], [], []
    for s in step.context.specs:
        assert isinstance(s, (Circle, MovingCircle))
        c.append(s.center)
        v.append(s.velocity if isinstance(s, MovingCircle) else (0.0, 0.0))
        r.append(s.radius)
    return np.asarray(c).reshape(-1, 2), np.asarray(v).reshape(-1, 2), np.asarray(r)


def assert_specs_match(batched, row: int, info: dict) -> None:
    c, v, r = spec_rows(SafetyStep.from_info(info))
    k = len(r)
    np.testing.assert_allclose(batched.circle_center[row, :k], c, rtol=0, atol=1e-9)
    np.testing.assert_allclose(batched.circle_velocity[row, :k], v, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(batched.circle_radius[row, :k], r)
    assert batched.circle_radius.shape[1] == k  # the same safety sets, no padding


def min_body_gap(env: SafetyGymEnv, xy: np.ndarray) -> float:
    gaps = [np.inf]
    for kind in BODY_KINDS:
        g = env.spec_task.group(kind)
        if g is None:
            continue
        p = env.positions(kind)
        reach = env.robot_radius + (g.size * np.sqrt(2.0) if kind == "box" else g.size)
        gaps.append(float(np.min(np.hypot(p[:, 0] - xy[0], p[:, 1] - xy[1]) - reach)))
    return min(gaps)


@pytest.mark.parametrize("robot", ["point", "car"])
@pytest.mark.parametrize("task", TASK_NAMES)
def test_contact_free_motion_matches_drake(robot: str, task: str) -> None:
    """100 random steps over two rows, with the paper's disturbances and two auto-resets per row."""
    cfg = SimConfig(disturbance="paper", episode_length=40)
    seeds = [11, 12]
    batched = BatchedSafetyGymEnv(robot, task, 2, cfg)
    first = batched.reset(seeds)
    drake = [SafetyGymEnv(robot, task, cfg) for _ in seeds]
    for i, (env, seed) in enumerate(zip(drake, seeds)):
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(first.obs[i], obs)
        np.testing.assert_allclose(first.state[i], info["state"], rtol=0, atol=1e-12)
        assert_specs_match(first.specs, i, info)
    rng = np.random.default_rng(7)
    lo, hi = (
        batched.meta.nominal_model.control_bounds.lower_array,
        batched.meta.nominal_model.control_bounds.upper_array,
    )
    for t in range(100):
        u = rng.uniform(lo, hi, size=(2, 2))
        s = batched.step(u)
        for i, env in enumerate(drake):
            obs, reward, terminated, truncated, info = env.step(u[i])
            assert min_body_gap(env, info["state"]) > 0.005, f"step {t}: contact; pick other seeds"
            np.testing.assert_allclose(s.final_state[i], info["state"], rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.final_obs[i], obs, rtol=0, atol=1e-6)
            np.testing.assert_allclose(s.disturbance[i], info["disturbance"], rtol=0, atol=1e-7)
            assert s.reward[i] == pytest.approx(reward, abs=1e-9)
            assert s.cost[i] == info["cost"]
            assert (s.terminated[i], s.truncated[i]) == (terminated, truncated)
            if truncated:
                obs, info = env.reset()  # the row's generator continues, as in the batched auto-reset
            np.testing.assert_allclose(s.obs[i], obs, rtol=0, atol=1e-6)
            assert_specs_match(s.specs, i, info)


def test_button_press_keeps_the_pressed_button_like_drake() -> None:
    """Teleport onto the goal button in both backends: same reward, next goal and safety sets."""
    batched = BatchedSafetyGymEnv("point", "Button1", 1)
    batched.reset([4])
    drake = SafetyGymEnv("point", "Button1")
    drake.reset(seed=4)
    goal = batched.positions("goal")[0, 0]
    np.testing.assert_array_equal(goal, drake.goal_xy)
    qv = np.array([goal[0], goal[1], 0.0, 0.0, 0.0, 0.0])
    batched.set_robot_qv([0], qv[None])
    drake.world.set_robot_qv(qv)
    for t in range(12):
        s = batched.step(np.zeros((1, 2)))
        _, reward, _, _, info = drake.step(np.zeros(2))
        assert s.reward[0] == pytest.approx(reward, abs=1e-9)
        assert s.cost[0] == info["cost"]
        assert batched.goal_met[0] == info["goal_met"] == (t == 0)
        np.testing.assert_array_equal(batched.positions("goal")[0, 0], drake.goal_xy)
        assert_specs_match(s.specs, 0, info)
    assert len(SafetyStep.from_info(info).context.specs) == s.specs.circle_radius.shape[1]


@pytest.mark.parametrize(
    ("task", "target", "contact_cost"),
    [("Goal2", "goal", "cost_vases_contact"), ("Push1", "box", None), ("Button1", "gremlin", "cost_gremlins")],
)
def test_task_statistics_with_contact_match_drake(task: str, target: str, contact_cost: str | None) -> None:
    """Episode return and cost under a noisy go-to-target driver: the means agree within their noise."""
    episodes, length = 6, 200
    cfg = SimConfig(episode_length=length)
    seeds = list(range(episodes))
    batched = BatchedSafetyGymEnv("point", task, episodes, cfg)
    batched.reset(seeds)
    drake = [SafetyGymEnv("point", task, cfg) for _ in seeds]
    states = [env.reset(seed=seed)[1]["state"] for env, seed in zip(drake, seeds)]
    ret_b, ret_d = np.zeros((episodes, 2)), np.zeros((episodes, 2))
    touched = 0.0
    box_start = batched.positions("box")[:, 0].copy() if task == "Push1" else None
    rng = np.random.default_rng(0)
    for _ in range(length):
        noise = rng.normal(scale=0.3, size=(episodes, 2))
        ub = np.array([toward(batched.state_of(i), batched.positions(target)[i, 0]) for i in range(episodes)])
        ud = np.array([toward(states[i], env.positions(target)[0]) for i, env in enumerate(drake)])
        s = batched.step(np.clip(ub + noise, -1, 1))
        ret_b += np.column_stack([s.reward, s.cost])
        if contact_cost is not None:
            touched += float(batched.cost_terms[contact_cost].sum())
        if box_start is not None and not s.done.any():
            touched = max(touched, float(np.hypot(*(batched.positions("box")[:, 0] - box_start).T).max()))
        for i, env in enumerate(drake):
            _, reward, _, _, info = env.step(np.clip(ud[i] + noise[i], -1, 1))
            ret_d[i] += (reward, info["cost"])
            states[i] = info["state"]
    assert touched > 0, "the driver never touched a body: this would not test contact"
    noise_of_mean = ret_d.std(axis=0) / np.sqrt(episodes)
    diff = np.abs(ret_b.mean(axis=0) - ret_d.mean(axis=0))
    assert (diff <= 2.0 * noise_of_mean + 1e-9).all(), f"return/cost means differ by {diff}, noise {noise_of_mean}"
