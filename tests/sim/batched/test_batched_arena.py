"""The batched F1/10 arena against the Drake arena env, and its VecEnv contract."""

from __future__ import annotations

import numpy as np
import pytest

from resdob.core import InvalidInputError
from resdob.sim import arena, check_vec_env
from resdob.sim.batched import BatchedF110Arena, make_vec_env
from resdob.sim.config import SimConfig
from resdob.sim.f110_arena import F110ArenaEnv


def test_check_vec_env() -> None:
    check_vec_env(lambda: make_vec_env("f110", "Arena", 3, SimConfig(episode_length=6, disturbance="paper")))


def test_f110_only_in_the_arena() -> None:
    with pytest.raises(InvalidInputError, match="Arena"):
        make_vec_env("f110", "Goal1", 2)
    with pytest.raises(InvalidInputError, match="Arena"):
        make_vec_env("point", "Arena", 2)


def test_specs_are_the_hazard_then_the_four_walls() -> None:
    env = BatchedF110Arena(2)
    specs = env.reset([0, 1]).specs
    np.testing.assert_array_equal(specs.circle_center[:, 0], [arena.HAZARD.center] * 2)
    assert (specs.circle_radius == arena.HAZARD.radius).all()
    np.testing.assert_array_equal(specs.plane_normal[1], [w.normal for w in arena.WALLS])
    np.testing.assert_array_equal(specs.plane_offset[1], [w.offset for w in arena.WALLS])


def test_contact_free_motion_matches_drake() -> None:
    """Same seeds, random actions, two auto-resets per row: state to 1e-9 (round-off ≈ 1e-14)."""
    cfg = SimConfig(disturbance="paper", episode_length=60)
    seeds = [3, 4]
    batched = BatchedF110Arena(2, cfg)
    first = batched.reset(seeds)
    drake = [F110ArenaEnv(cfg) for _ in seeds]
    for i, (env, seed) in enumerate(zip(drake, seeds)):
        np.testing.assert_array_equal(first.obs[i], env.reset(seed=seed)[0])
    bounds = batched.meta.nominal_model.control_bounds
    rng = np.random.default_rng(0)
    for t in range(150):
        u = rng.uniform(bounds.lower_array, bounds.upper_array, size=(2, 2))
        s = batched.step(u)
        for i, env in enumerate(drake):
            obs, reward, _, truncated, info = env.step(u[i])
            gap = arena.wall_distances(info["state"][:2]).min() - batched.robot_radius
            assert gap > 0.005, f"step {t}: the car reached a wall; pick other seeds"
            np.testing.assert_allclose(s.final_state[i], info["state"], rtol=0, atol=1e-9)
            np.testing.assert_allclose(s.final_obs[i], obs, rtol=0, atol=1e-6)
            np.testing.assert_allclose(s.disturbance[i], info["disturbance"], rtol=0, atol=1e-7)
            assert s.reward[i] == pytest.approx(reward, abs=1e-9)
            assert s.cost[i] == info["cost"]
            assert batched.trip_finished[i] == info["trip_finished"]
            assert s.truncated[i] == truncated
            if truncated:
                obs = env.reset()[0]
            np.testing.assert_allclose(s.obs[i], obs, rtol=0, atol=1e-6)


def test_the_car_stops_against_a_wall_like_drake() -> None:
    """Full throttle east from the centre line: both engines stop the car at the wall and count the steps."""
    batched = BatchedF110Arena(1)
    batched.reset([0])
    drake = F110ArenaEnv()
    drake.reset(seed=0, options={"pose": (1.0, 1.0, 0.0)})
    batched.set_robot_qv([0], np.array([[1.0, 1.0, 0.0, 0.0, 0.0, 0.0]]))
    cost_b = cost_d = 0.0
    for _ in range(100):
        s = batched.step(np.array([[2.0, 0.0]]))
        _, _, _, _, info = drake.step(np.array([2.0, 0.0]))
        cost_b += float(s.cost[0])
        cost_d += info["cost"]
    xb, xd = s.state[0], info["state"]
    limit = arena.HALF_SIDE_M - batched.robot_radius
    # Pressed against the east wall, at rest, in both.
    assert xb[0] == pytest.approx(limit, abs=0.01) and xd[0] == pytest.approx(limit, abs=0.01)
    assert abs(xb[3]) < 0.05 and abs(xd[3]) < 0.05
    # Contact models differ (a MuJoCo soft constraint, Drake point contact): a few steps of bounce apart.
    assert cost_d > 20 and abs(cost_b - cost_d) <= 0.1 * cost_d, (cost_b, cost_d)


@pytest.mark.parametrize("start", ["goals", "anywhere"])
def test_start_poses_match_drake_for_each_seed(start: str) -> None:
    """Both arenas draw an episode's start from one function, so a seed gives the same pose and target."""
    cfg = SimConfig(arena_start=start, episode_length=50)
    seeds = list(range(40))
    batched = make_vec_env("f110", "arena", len(seeds), cfg).reset(seeds)
    env = F110ArenaEnv(cfg)
    targets = []
    for i, seed in enumerate(seeds):
        obs, _ = env.reset(seed=seed)
        np.testing.assert_allclose(obs, batched.obs[i], atol=1e-9)
        targets.append(env.target)
    poses = batched.state[:, :3]
    if start == "goals":
        assert np.all(np.abs(np.abs(poses[:, 0]) - 1.5) <= 0.1 + 1e-12)
    else:
        inner = arena.HALF_SIDE_M - 0.5
        assert np.all(np.abs(poses[:, :2]) <= inner + 1e-12)
        # spread over the whole arena and every heading, both goals as targets
        assert np.ptp(poses[:, 0]) > 2.0 and np.ptp(poses[:, 1]) > 2.0 and np.ptp(poses[:, 2]) > 4.0
        assert set(targets) == {0, 1}


def test_arena_start_is_validated() -> None:
    with pytest.raises(InvalidInputError, match="arena_start"):
        SimConfig(arena_start="somewhere")  # type: ignore[arg-type]
