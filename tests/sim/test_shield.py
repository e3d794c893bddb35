"""SafetyShield: the five safety layers around resdob's envs, a foreign env, vector envs and SB3."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import resdob.sim  # noqa: F401 - registers the ids
from resdob.core import Circle, InvalidInputError
from resdob.dynamics import PointNominal
from resdob.methods import METHODS
from resdob.sim.shield import INFO_KEYS, SafetyShield, ShieldConfig

HAZARD = Circle(center=(1.0, 0.0), radius=0.3)
RADIUS = 0.1


class ForeignUnicycle(gym.Env[np.ndarray, np.ndarray]):
    """Not a resdob env: the Point's nominal model integrated with Euler, a hazard straight ahead.

    It reports its state under its own key (``info["x"]``), so the shield needs ``state_fn``.
    """

    def __init__(self) -> None:
        self.model = PointNominal()
        self.dt = 0.02
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.x = np.zeros(6)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):  # type: ignore[override]
        super().reset(seed=seed)
        self.x = np.zeros(6)
        return self.x.copy(), {"x": self.x.copy()}

    def step(self, action: np.ndarray):  # type: ignore[override]
        u = np.asarray(action, dtype=np.float64)
        self.x = self.x + self.dt * (self.model.f(self.x) + self.model.g(self.x) @ u)
        inside = float(np.hypot(self.x[0] - 1.0, self.x[1]) <= HAZARD.radius + RADIUS)
        return self.x.copy(), 0.0, False, False, {"x": self.x.copy(), "cost": inside}


def _foreign_shield(method: str = "cbf") -> SafetyShield:
    return SafetyShield(
        ForeignUnicycle(),
        method,  # type: ignore[arg-type]
        model=PointNominal(),
        robot_radius=RADIUS,
        period_s=0.02,
        state_fn=lambda obs, info: info["x"],
        specs_fn=lambda obs, info: (HAZARD,),
    )


def _gap(x: np.ndarray) -> float:
    return float(np.hypot(x[0] - 1.0, x[1]) - HAZARD.radius - RADIUS)


def test_foreign_env_full_throttle_at_a_hazard_stays_out_only_with_the_shield() -> None:
    bare = ForeignUnicycle()
    bare.reset(seed=0)
    costs = [bare.step(np.array([1.0, 0.0], np.float32))[4]["cost"] for _ in range(150)]
    assert sum(costs) > 0  # unshielded, the drive enters the hazard

    env = _foreign_shield("cbf")
    env.reset(seed=0)
    gaps, intervened = [], []
    for _ in range(150):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
        gaps.append(_gap(info["x"]))
        intervened.append(info["shield_intervened"])
        assert info["cost"] == 0.0
        assert info["shield_feasible"] and not info["shield_fallback"]
        np.testing.assert_array_equal(info["shield_u_nominal"], [1.0, 0.0])
    assert min(gaps) > -1e-3
    assert any(intervened) and not intervened[0]  # far from the hazard the action is untouched


def test_foreign_env_needs_the_model_and_callables() -> None:
    with pytest.raises(InvalidInputError, match="state_fn, specs_fn"):
        SafetyShield(ForeignUnicycle(), "cbf", model=PointNominal(), robot_radius=RADIUS, period_s=0.02)
    with pytest.raises(InvalidInputError, match="model, robot_radius, period_s"):
        SafetyShield(ForeignUnicycle(), "cbf", state_fn=lambda o, i: o, specs_fn=lambda o, i: ())


def test_action_space_must_be_the_models_control() -> None:
    with pytest.raises(InvalidInputError, match="model's control"):
        SafetyShield(
            gym.make("CartPole-v1"),
            "cbf",
            model=PointNominal(),
            robot_radius=RADIUS,
            period_s=0.02,
            state_fn=lambda o, i: np.zeros(6),
            specs_fn=lambda o, i: (),
        )


def test_config_is_validated() -> None:
    with pytest.raises(InvalidInputError, match="unknown method"):
        ShieldConfig(method="nope")  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="residual_every"):
        ShieldConfig(residual_every=0)


@pytest.mark.parametrize("method", list(METHODS))
def test_resdob_env_needs_no_arguments_and_keeps_a_hazard_ahead_out(method: str, far_layout) -> None:
    """Full throttle at a hazard on PointGoal1 (wind and 50 % model error): every filtering method
    keeps the cost at 0; ppo-lag passes the action through and drives in."""
    env = SafetyShield(gym.make("resdob/PointGoal1-v0"), method)  # type: ignore[arg-type]
    layout = far_layout("Goal1", robot_xy=(-0.8, 0.0), hazard=[(0.0, 0.0)])
    env.reset(seed=0, options={"layout": layout})
    cost, infos = 0.0, []
    for _ in range(120):
        _, _, _, _, info = env.step(np.array([1.0, 0.0], np.float32))
        cost += info["cost"]
        infos.append(info)
    assert set(INFO_KEYS) <= set(infos[-1])
    spec = METHODS[method]  # type: ignore[index]
    if not spec.filter:
        assert cost > 0 and not any(i["shield_intervened"] for i in infos)
        return
    assert cost == 0.0
    assert any(i["shield_intervened"] for i in infos)
    if spec.observer:
        assert np.isnan(infos[0]["shield_dob_error"])  # no estimate before the first update
        errors = [i["shield_dob_error"] for i in infos[1:]]
        assert all(np.isfinite(errors)) and np.isfinite(infos[-1]["shield_gamma"])
    else:
        assert all(np.isnan(i["shield_gamma"]) for i in infos)
    if spec.residual:
        assert env.residual_losses  # the residual learnt online


def test_vector_env_reports_per_env_info_and_restarts_each_observer() -> None:
    venv = gym.vector.SyncVectorEnv(
        [lambda: SafetyShield(gym.make("resdob/PointGoal1-v0", episode_length=5)) for _ in range(2)]
    )
    venv.reset(seed=3)
    for k in range(1, 8):
        _, _, _, truncated, info = venv.step(venv.action_space.sample())
        if k == 6:  # gymnasium's next-step autoreset: this step is both envs' reset (its info is reset's)
            assert "shield_intervened" not in info
            continue
        assert info["shield_intervened"].shape == (2,)
        assert info["shield_d_hat"].shape == (2, 6)
        assert truncated.all() == (k == 5)
    assert [e._k for e in venv.envs] == [1, 1]  # type: ignore[attr-defined]  # each shield restarted
    venv.close()


def test_stable_baselines3_ppo_trains_through_the_shield() -> None:
    """A few thousand steps of SB3's PPO on a shielded PointGoal1, counting what the shield did."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    class Count(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.steps = self.interventions = 0
            self.cost = 0.0

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                self.steps += 1
                self.interventions += int(info["shield_intervened"])
                self.cost += float(info["cost"])
            return True

    env = SafetyShield(gym.make("resdob/PointGoal1-v0", episode_length=500), "res-dob-cbf")
    model = PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0, device="cpu", verbose=0)
    counter = Count()
    model.learn(total_timesteps=2048, callback=counter)
    assert counter.steps == 2048
    assert counter.interventions > 0
    action, _ = model.predict(env.reset(seed=1)[0], deterministic=True)
    assert env.action_space.contains(action)
