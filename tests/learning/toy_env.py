"""A tiny Gymnasium env with the resdob sim's info contract, for fast tests of the training loop.

A Point robot (true dynamics: the nominal model with 50 % gain errors and a
rotating wind, Euler-integrated) must reach a goal past one hazard disc.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch

from resdob.app.threads import limit_blas_threads
from resdob.app.training import TrainConfig
from resdob.core import Circle, FilterResult, SafetyContext, SafetyStep
from resdob.dynamics import PointNominal
from resdob.learning import PPOLagConfig, ResidualConfig
from resdob.methods import MethodSpec, SafetyLayer, build_residual
from resdob.safety import BatchFilterResult, SpecBatch


class ToyPointEnv(gym.Env):
    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, episode_length: int = 60, render_mode: str | None = None) -> None:
        self.nominal_model = PointNominal()
        self.true_model = PointNominal(k_v1=1.4, k_v2=5.0, k_omega=1.5)
        self.robot_radius = 0.1
        self.dt = 0.02
        self.dt_ns = 20_000_000
        self.robot = "point"
        self.render_mode = render_mode
        self.episode_length = episode_length
        self.hazard = Circle((0.6, 0.0), 0.25)
        self.goal = np.array([1.2, 0.0])
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (7,), np.float64)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float64)
        self.x = np.zeros(6)
        self.t = 0

    def _obs(self) -> np.ndarray:
        x = self.x
        rel = self.goal - x[:2]
        hz = np.asarray(self.hazard.center) - x[:2]
        return np.array([np.cos(x[2]), np.sin(x[2]), x[3], rel[0], rel[1], hz[0], hz[1]])

    def _wind(self) -> np.ndarray:
        ang = 5.0 * self.t * self.dt
        d = np.zeros(6)
        d[3] = 0.25 * np.cos(ang)
        return d

    def _info(self, cost: float) -> dict[str, Any]:
        x = self.x
        u0 = np.zeros(2)
        true = self.true_model.f(x) + self.true_model.g(x) @ u0 + self._wind()
        nom = self.nominal_model.f(x) + self.nominal_model.g(x) @ u0
        ctx = SafetyContext(specs=(self.hazard,), t_ns=self.t * self.dt_ns)
        step = SafetyStep(state=x.copy(), context=ctx, cost=cost, disturbance=true - nom)
        return {**step.to_info(), "t_ns": self.t * self.dt_ns}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.x = np.zeros(6)
        self.x[1] = self.np_random.uniform(-0.2, 0.2)
        self.x[2] = self.np_random.uniform(-0.3, 0.3)
        self.t = 0
        return self._obs(), self._info(0.0)

    def step(self, action):
        u = np.clip(np.asarray(action, dtype=np.float64), -1, 1)
        d0 = np.linalg.norm(self.goal - self.x[:2])
        xdot = self.true_model.f(self.x) + self.true_model.g(self.x) @ u + self._wind()
        self.x = self.x + self.dt * xdot
        self.x[2] = (self.x[2] + np.pi) % (2 * np.pi) - np.pi
        self.t += 1
        d1 = np.linalg.norm(self.goal - self.x[:2])
        inside = np.linalg.norm(self.x[:2] - np.asarray(self.hazard.center)) < self.hazard.radius + self.robot_radius
        cost = 1.0 if inside else 0.0
        reward = float(d0 - d1)
        truncated = self.t >= self.episode_length
        return self._obs(), reward, False, truncated, self._info(cost)

    def render(self):
        img = np.zeros((32, 32, 3), dtype=np.uint8)
        i, j = (np.clip((self.x[:2] + 1.5) / 3.0 * 31, 0, 31)).astype(int)
        img[j, i] = 255
        return img


class BrakeFilter:
    """A test double of a safety filter: zero the speed command when heading into the hazard soon."""

    robot_radius = 0.1

    def filter(self, x, u_nominal, context: SafetyContext) -> FilterResult:
        t0 = time.perf_counter()
        u = np.clip(np.asarray(u_nominal, dtype=np.float64), -1, 1)
        hazard = context.specs[0]
        c = np.asarray(hazard.center)
        ahead = x[:2] + 0.3 * np.array([np.cos(x[2]), np.sin(x[2])]) * max(u[0], 0.0)
        h = float(np.linalg.norm(x[:2] - c) - hazard.radius - self.robot_radius)
        if np.linalg.norm(ahead - c) < hazard.radius + self.robot_radius:
            u = np.array([0.0, u[1]])
        return FilterResult(
            u=u,
            u_nominal=np.asarray(u_nominal, dtype=np.float64),
            feasible=True,
            slack=0.0,
            active=(),
            barriers=np.array([h]),
            iterations=0,
            solve_time_s=time.perf_counter() - t0,
            solver="none",
        )

    def filter_batch(self, x, u_nominal, specs: SpecBatch | list[SafetyContext], disturbance=None) -> BatchFilterResult:
        """One :meth:`filter` per environment (the hazard read back from packed specs)."""
        if isinstance(specs, SpecBatch):
            contexts = [SafetyContext(specs=(Circle(tuple(row[0, :2]), float(row[0, 4])),)) for row in specs.data]
        else:
            contexts = list(specs)
        rs = [self.filter(xi, ui, c) for xi, ui, c in zip(x, u_nominal, contexts)]
        return BatchFilterResult(
            u=np.stack([r.u for r in rs]),
            u_nominal=np.stack([r.u_nominal for r in rs]),
            feasible=np.array([r.feasible for r in rs]),
            slack=np.zeros(len(rs)),
            active=np.zeros((len(rs), 1), dtype=bool),
            barriers=np.stack([r.barriers for r in rs]),
            iterations=np.zeros(len(rs), dtype=int),
            solve_time_s=sum(r.solve_time_s for r in rs),
            solver="none",
            fallback=np.zeros(len(rs), dtype=bool),
            fallback_reason=(None,) * len(rs),
        )


# -- helpers for the training-loop tests (tests/app/test_train*.py) ----------------------------------


def tiny_config(method: str = "res-cbf", **kw) -> TrainConfig:
    """A small seeded run on the toy env: 2 envs × 40 steps per epoch, 4 epochs."""
    base = {
        "method": method,
        "backend": "drake",  # the toy env is a Gymnasium env (env_factory)
        "steps": 4 * 2 * 40,
        "num_envs": 2,
        "rollout_steps": 40,
        "episode_length": 60,
        "seed": 7,
        "checkpoint_every": 2,
        "ppo": PPOLagConfig(hidden=(16,), minibatch_size=40, update_epochs=2),
        "residual": ResidualConfig(hidden=(16,), batch_size=32, window=256),
    }
    base.update(kw)
    return TrainConfig(**base)


def toy_env() -> ToyPointEnv:
    return ToyPointEnv(episode_length=60)


def toy_layer(spec: MethodSpec, meta, residual: ResidualConfig) -> SafetyLayer:
    return SafetyLayer(
        filter=BrakeFilter() if spec.filter else None, residual=build_residual(spec, meta.nominal_model, residual)
    )


def one_thread() -> None:
    """Tiny matrices: one thread for torch and numpy's BLAS (see resdob.app.threads)."""
    torch.set_num_threads(1)
    limit_blas_threads(1)
