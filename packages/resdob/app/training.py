"""Algorithm 1 of the paper: one safe-RL training loop for all five methods.

Per vector step, for each of ``N`` environments:

1. the policy proposes ``u_RL`` (one batched forward pass for all envs);
2. the disturbance observer is updated with the measured state and the
   previously applied control, giving ``d̂_t`` and its bound ``γ``;
3. the safety filter returns ``u_safe`` from ``u_RL``, ``d̂_t``, ``γ``
   (and the residual model, inside the filter);
4. the environment is stepped with ``u_safe``;
5. the residual model takes one update on the new transitions ``(x, u_safe, x')``;
6. the transition is stored with the **filtered** action.

After ``rollout_steps`` vector steps the policy is updated (PPO's update over
the rollout is the loop's "G policy updates on mini-batches"). Rollouts are
decoupled from episodes: envs are reset only when their episode ends (inside
the step, by the :class:`~resdob.core.VecEnv`), an episode cut by the time
limit is bootstrapped from ``V(final obs)``, and one still running when a
rollout ends is bootstrapped from ``V(obs)`` and continues in the next.

Log-probability of the filtered action: the stored action is ``u_safe``
mapped back to policy space when the filter intervened, else the raw
Gaussian sample. Its ``log π_old(a|s)`` is scored under the very policy that
acted (same mean and ``σ``) at collection time, so PPO's ratio
``π_θ(a|s)/π_old(a|s)`` is a proper importance weight for the action that was
actually executed; the clipped objective bounds the update when ``u_safe`` is
unlikely under ``π_old``.

Resume: a checkpoint holds everything that carries across epochs except the
simulators' state (agent, residual model, counters, generators). A run (or a
resume) starts by resetting each environment with a seed derived from
``(seed, epoch, env index)`` and the observer with it. So a resumed run is
deterministic (resuming twice from one checkpoint gives identical runs) and
its first ``k`` epochs are the uninterrupted run's, but after the resume it is
not bit-identical to the uninterrupted run, whose episodes ran on through
epoch ``k``'s end instead of being restarted there.
"""

from __future__ import annotations

import copy
import csv
import dataclasses
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from resdob.app.envpool import EnvPool, InProcessPool, PoolVecEnv, SubprocessPool
from resdob.app.threads import limit_blas_threads
from resdob.core import (
    METHOD_NAMES,
    ControlAffineModel,
    DisturbanceEstimate,
    InvalidInputError,
    MethodName,
    ResdobError,
    SpecArrays,
    TransitionBatch,
    VecEnv,
    VecEnvMeta,
    config_from_dict,
    config_to_dict,
    option,
    seconds_to_ns,
)
from resdob.learning import (
    Action,
    ActionMap,
    MLPResidual,
    PolicyIO,
    PPOLagConfig,
    PPOLagrangian,
    ResidualConfig,
    RolloutBuffer,
    load_checkpoint,
    save_checkpoint,
)
from resdob.methods import (
    METHOD_HELP,
    RESIDUAL_HELP,
    SAFETY_HELP,
    MethodSpec,
    SafetyLayer,
    SafetyOptions,
    build_safety_layer,
    default_residual_config,
    method_spec,
    stored_safety_options,
)
from resdob.safety import SpecBatch

ROBOTS = ("point", "car", "f110")
TASKS = ("goal1", "goal2", "button1", "button2", "push1", "push2", "arena")
CHECKPOINT = "last.pt"
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.csv"
CURVE_FILE = "curve.png"
SUMMARY_FILE = "summary.json"
TENSORBOARD_DIR = "tensorboard"
"""Folder of a run directory holding its TensorBoard event files (``tensorboard --logdir RUN``)."""
RUN_FILES = (CHECKPOINT, CONFIG_FILE, METRICS_FILE, CURVE_FILE, SUMMARY_FILE)

TENSORBOARD_SCALARS: dict[str, str] = {
    "episode_return": "train/episode_return",
    "episode_cost": "train/episode_cost",
    "cost_rate": "train/cost_rate",
    "multiplier": "train/lambda",
    "interventions": "safety/interventions",
    "infeasible": "safety/infeasible",
    "fallbacks": "safety/fallbacks",
    "dob_error": "safety/dob_error",
    "dob_error_max": "safety/dob_error_max",
    "dob_over_bound": "safety/dob_over_bound",
    "residual_loss": "loss/residual",
    "policy_loss": "loss/policy",
    "approx_kl": "loss/approx_kl",
}
"""Which :class:`EpochMetrics` field goes to which TensorBoard tag (plus ``perf/steps_per_s``)."""


def env_id(robot: str, task: str) -> str:
    """Gymnasium id of ``robot`` × ``task``, e.g. ``resdob/PointGoal1-v0``, ``resdob/F110Arena-v0``."""
    if robot not in ROBOTS or task not in TASKS:
        raise InvalidInputError(f"unknown robot/task {robot!r}/{task!r}; robots {ROBOTS}, tasks {TASKS}")
    if (robot == "f110") != (task == "arena"):
        raise InvalidInputError("the arena task is the F1/10 car's, and the F1/10 car has only the arena task")
    name = {"point": "Point", "car": "Car", "f110": "F110"}[robot] + task[0].upper() + task[1:]
    return f"resdob/{name}-v0"


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run depends on; written resolved to ``config.json``."""

    robot: Literal["point", "car", "f110"] = option("point", help="robot")
    task: Literal["goal1", "goal2", "button1", "button2", "push1", "push2", "arena"] = option(
        "goal1", help="Safety-Gym task (arena: the F1/10 car's)"
    )
    method: MethodName = option("res-dob-cbf", help=METHOD_HELP)
    backend: Literal["drake", "mujoco"] = option(
        "mujoco",
        help="simulator: 'mujoco' (all envs stepped in one call, resdob.sim.batched) or 'drake' (the reference "
        "Gymnasium envs, one Drake world each; --env-workers spreads them over processes)",
    )
    steps: int = option(300_000, help="total environment steps (rounded up to whole updates); default fits `make run`")
    seed: int = option(0, help="seed of everything random in the run")
    num_envs: int = option(64, help="environments stepped together (vectorised rollouts)")
    rollout_steps: int = option(64, help="vector steps per policy update (an epoch); episodes run on across updates")
    disturbance: Literal["none", "paper"] = option(
        "paper", help="'paper': 50 %% nominal-model error plus rotating wind; 'none': no disturbance"
    )
    episode_length: int = option(1000, help="environment steps per episode before truncation")
    arena_start: Literal["goals", "anywhere"] = option(
        "goals",
        help="F1/10 arena: start episodes at a goal facing the other ('goals') or at any pose ('anywhere')",
    )
    residual_every: int = option(1, help="vector steps between residual updates")
    env_workers: int = option(
        0, help="worker processes stepping the envs (0: in this process); results do not depend on it"
    )
    checkpoint_every: int = option(5, help="epochs between numbered checkpoints (last.pt is written every epoch)")
    safety: SafetyOptions = option(factory=SafetyOptions, help=SAFETY_HELP)
    ppo: PPOLagConfig = option(factory=PPOLagConfig, help="PPO-Lagrangian settings")
    residual: ResidualConfig = option(factory=default_residual_config, help=RESIDUAL_HELP)

    def __post_init__(self) -> None:
        env_id(self.robot, self.task)
        method_spec(self.method)
        if self.arena_start not in ("goals", "anywhere"):
            raise InvalidInputError(f"TrainConfig: arena_start must be 'goals' or 'anywhere', got {self.arena_start!r}")
        if self.arena_start != "goals" and self.task != "arena":
            raise InvalidInputError("TrainConfig: arena_start applies to the F1/10 arena (--task arena) only")
        if self.backend not in ("drake", "mujoco"):
            raise InvalidInputError(f"TrainConfig: backend must be 'drake' or 'mujoco', got {self.backend!r}")
        for name in ("steps", "num_envs", "rollout_steps", "episode_length"):
            if getattr(self, name) < 1:
                raise InvalidInputError(f"TrainConfig: {name} must be ≥ 1, got {getattr(self, name)}")
        if self.residual_every < 1 or self.checkpoint_every < 1 or self.env_workers < 0:
            raise InvalidInputError("TrainConfig: residual_every, checkpoint_every ≥ 1 and env_workers ≥ 0 needed")
        if self.env_workers > 0 and self.backend != "drake":
            raise InvalidInputError(
                "TrainConfig: env_workers spread the drake backend's envs over processes; the mujoco backend "
                "steps all envs in one call (use --backend drake with --env-workers)"
            )

    @property
    def env_id(self) -> str:
        """Gymnasium id of the environment."""
        return env_id(self.robot, self.task)

    @property
    def steps_per_epoch(self) -> int:
        """Environment steps per epoch, all envs together."""
        return self.num_envs * self.rollout_steps

    @property
    def epochs(self) -> int:
        """Epochs to run ``steps``."""
        return -(-self.steps // self.steps_per_epoch)


def sim_config(cfg: TrainConfig) -> Any:
    """The :class:`resdob.sim.config.SimConfig` of ``cfg``'s environments (both backends)."""
    from resdob.sim.config import SimConfig

    return SimConfig(episode_length=cfg.episode_length, disturbance=cfg.disturbance, arena_start=cfg.arena_start)


def make_env(cfg: TrainConfig, *, render_mode: str | None = None) -> Any:
    """One environment of ``cfg`` through Gymnasium (registers the resdob ids)."""
    import gymnasium as gym

    import resdob.sim  # noqa: F401  (registers the ids)

    sim = sim_config(cfg)
    kwargs: dict[str, Any] = {"config": sim}
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    return gym.make(cfg.env_id, **kwargs)


def derive_seed(*parts: int) -> int:
    """A 32-bit seed from integers, stable across runs and platforms."""
    return int(np.random.SeedSequence([int(p) & 0xFFFFFFFF for p in parts]).generate_state(1)[0])


@dataclass
class EpochMetrics:
    """One row of ``metrics.csv``."""

    epoch: int
    steps: int
    episodes: int
    episode_return: float
    episode_cost: float
    cost_rate: float
    interventions: float
    infeasible: int
    fallbacks: int
    multiplier: float
    dob_error: float
    residual_loss: float
    policy_loss: float
    approx_kl: float
    wall_s: float = 0.0
    dob_error_max: float = math.nan
    """The largest ``‖d̂ − d‖`` of the epoch (``dob_error`` is the mean)."""
    dob_over_bound: float = math.nan
    """Share of the epoch's estimates whose error exceeded the ``γ`` the filter subtracted:
    the observer's guarantee checked against the running system (0 when it held)."""

    @classmethod
    def columns(cls) -> list[str]:
        """CSV header."""
        return [f.name for f in dataclasses.fields(cls)]

    def row(self) -> list[str]:
        """CSV row; floats written with ``repr`` so they read back exactly."""
        return [repr(v) if isinstance(v, float) else str(v) for v in dataclasses.astuple(self)]


@dataclass
class VecStep:
    """One vector step through the safety layer (Algorithm 1, lines 3–6, for all envs)."""

    u: np.ndarray
    stored: np.ndarray
    logp: np.ndarray
    reward: np.ndarray
    cost: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    intervened: np.ndarray
    infeasible: int
    fallbacks: int
    dob_errors: list[float]
    dob_over: list[bool]
    """For each of ``dob_errors``: whether it exceeded the bound the filter subtracted (the Euclidean
    ``γ``, ``gamma_cap`` before convergence, or any row's ``γ_i`` where per-row bounds apply)."""
    transitions: tuple[np.ndarray, np.ndarray, np.ndarray]
    final_obs: np.ndarray
    finished: list[tuple[float, float]]


LayerFactory = Callable[[MethodSpec, VecEnvMeta, ResidualConfig], SafetyLayer]


def make_vec_env(
    cfg: TrainConfig, *, env_factory: Callable[[], Any] | None = None, workers: int | None = None
) -> VecEnv:
    """The run's ``num_envs`` environments behind :class:`resdob.core.VecEnv`, from ``cfg.backend``.

    ``"drake"``: a pool of the Gymnasium envs (``env_factory`` builds one, default
    :func:`make_env`), in this process or in ``workers`` processes, through
    :class:`~resdob.app.envpool.PoolVecEnv`. ``"mujoco"``: the batched simulator
    ``resdob.sim.batched.make_vec_env``, imported only when asked for.

    Raises:
        InvalidInputError: ``env_factory`` given with the batched backend (it builds Gymnasium envs).
    """
    if cfg.backend == "mujoco":
        if env_factory is not None:
            raise InvalidInputError("env_factory builds Gymnasium envs for the drake backend, not for mujoco")
        from resdob.sim.batched import make_vec_env as make_batched

        return make_batched(cfg.robot, cfg.task, cfg.num_envs, sim_config(cfg))
    factory = env_factory or partial(make_env, cfg)
    nw = cfg.env_workers if workers is None else workers
    pool: EnvPool = (
        SubprocessPool(factory, cfg.num_envs, cfg.episode_length, nw)
        if nw > 0
        else InProcessPool(factory, cfg.num_envs, cfg.episode_length)
    )
    return PoolVecEnv(pool, cfg.episode_length)


class Trainer:
    """Runs Algorithm 1 for one :class:`TrainConfig` on a pool of ``num_envs`` environments.

    One safety layer serves the whole pool: the filter is called once per
    vector step (``filter_batch``) and the observer runs batched
    on the loop's own clock (``t = k·dt``), with rows restarted when their env
    starts a new episode.

    Args:
        cfg: The run.
        env_factory: Builds one environment (default :func:`make_env`); tests pass a small one.
        layer_factory: Builds the :class:`~resdob.methods.SafetyLayer` from ``(spec, env meta,
            residual settings)`` (default: :func:`resdob.methods.build_safety_layer`); its
            residual model, if any, is the one the loop trains.
        workers: Worker processes stepping the envs (0: in this process). Results do not depend on it.
    """

    def __init__(
        self,
        cfg: TrainConfig,
        *,
        env_factory: Callable[[], Any] | None = None,
        layer_factory: LayerFactory | None = None,
        workers: int | None = None,
    ) -> None:
        torch.set_num_threads(1)  # small networks: one thread is fastest and keeps runs bit-exact
        limit_blas_threads(1)
        self.cfg = cfg
        self.spec = method_spec(cfg.method)
        self.envs: VecEnv = make_vec_env(cfg, env_factory=env_factory, workers=workers)
        meta = self.envs.meta
        self.meta = meta
        self.model: ControlAffineModel = meta.nominal_model
        self.dt_s = meta.dt_s
        self.dt_ns = seconds_to_ns(meta.dt_s)
        self.obs_dim = meta.obs_dim
        self.act_dim = self.model.control_dim
        self.amap = ActionMap(self.model)
        # the residual's seed is mixed with the run's, so --seed changes its initial weights too
        res_cfg = dataclasses.replace(cfg.residual, seed=derive_seed(cfg.seed, 3, cfg.residual.seed))
        factory = layer_factory or self._default_layer
        self.layer = factory(self.spec, meta, res_cfg)
        self.residual: MLPResidual | None = self.layer.residual
        self.agent = PPOLagrangian(self.obs_dim, self.act_dim, cfg.ppo, seed=derive_seed(cfg.seed, 1))
        self.buffer = RolloutBuffer(cfg.rollout_steps, cfg.num_envs, self.obs_dim, self.act_dim)
        self.epoch = 0
        self.steps = 0
        self.total_cost = 0.0
        self.history: list[EpochMetrics] = []
        n = cfg.num_envs
        self.obs = np.zeros((n, self.obs_dim))
        self.x = np.zeros((n, self.model.state_dim))
        self.specs: SpecArrays | None = None
        self.true_d = np.full((n, self.model.state_dim), np.nan)
        self.u_prev = np.zeros((n, self.act_dim))
        self.fresh = np.ones(n, dtype=bool)
        self.ep_return = np.zeros(n)
        self.ep_cost = np.zeros(n)
        self.k = 0  # vector steps since the last full reset (the observer's clock)
        self.needs_reset = True  # reset every env before the next rollout (start, resume)
        self._packed: tuple[SpecArrays, SpecBatch] | None = None
        self._snapshot = self.state_dict()

    def _default_layer(self, spec: MethodSpec, meta: VecEnvMeta, residual: ResidualConfig) -> SafetyLayer:
        return build_safety_layer(
            spec,
            model=meta.nominal_model,
            robot_radius=meta.robot_radius,
            period_s=meta.dt_s,
            options=self.cfg.safety,
            residual=residual,
        )

    # -- environment bookkeeping ----------------------------------------------------------------
    def reset(self, seeds: list[int | None]) -> None:
        """Reset every env (``seeds`` per env) and restart the observer."""
        r = self.envs.reset(seeds)
        self.obs, self.x, self.specs = r.obs.copy(), r.state.copy(), r.specs
        self.true_d = np.full_like(self.x, np.nan)
        self.u_prev[:] = 0.0
        self.fresh[:] = True
        self.ep_return[:] = 0.0
        self.ep_cost[:] = 0.0
        self.k = 0
        self.needs_reset = False
        if self.layer.observer is not None:
            self.layer.observer.reset(0, self.x.copy())

    def _estimate(self) -> DisturbanceEstimate | None:
        dob = self.layer.observer
        if dob is None:
            return None
        if self.k == 0:
            return dob.estimate
        t = self.k * self.dt_ns
        est = dob.update(t, self.x.copy(), self.u_prev.copy())
        if self.fresh.any():
            dob.reset(t, self.x.copy(), envs=self.fresh.copy())
            est = dob.estimate
        return est

    def _model_input(self, u: np.ndarray, est: DisturbanceEstimate | None) -> np.ndarray:
        """The input the model saw over the step: ``u``, or with a modelled lag the hold's mean of ``ū``."""
        lag = self.layer.input_lag
        if lag is None or est is None or est.input_state is None:
            return u.copy()
        u_bar = np.broadcast_to(np.asarray(est.input_state, dtype=np.float64), u.shape)
        return lag.advance(u_bar, u, self.dt_s)[0]

    def _specs(self) -> SpecBatch:
        """The step's safety sets for the filter, converted once per :class:`SpecArrays` the envs hand back."""
        a = self.specs
        if a is None:
            raise ResdobError("Trainer: reset the environments before stepping them")
        if self._packed is not None and self._packed[0] is a:
            return self._packed[1]
        packed = SpecBatch.from_arrays(
            a.circle_center, a.circle_velocity, a.circle_radius, a.plane_normal, a.plane_offset
        )
        self._packed = (a, packed)
        return packed

    def _filter(self, u_rl: np.ndarray, est: DisturbanceEstimate | None) -> tuple[np.ndarray, np.ndarray, int, int]:
        """``(u_safe, intervened, infeasible count, fallback count)`` for all envs."""
        flt = self.layer.filter
        n = self.cfg.num_envs
        if flt is None:
            return u_rl, np.zeros(n, dtype=bool), 0, 0
        fr = flt.filter_batch(self.x, u_rl, self._specs(), disturbance=est)
        u = np.asarray(fr.u, dtype=np.float64)
        return u, fr.intervention > 1e-9, int(np.count_nonzero(~fr.feasible)), int(np.count_nonzero(fr.fallback))

    def vector_step(self, action: Action) -> VecStep:
        """Lines 4–6 and 8 of Algorithm 1 for all envs: DOB estimate, filter, env step, stored action."""
        n = self.cfg.num_envs
        u_rl = self.amap.to_control(action.action)
        est = self._estimate()
        u, intervened, infeasible, fallbacks = self._filter(u_rl, est)
        dob_errors: list[float] = []
        dob_over: list[bool] = []
        if est is not None and self.layer.dob_channels:
            ch = list(self.layer.dob_channels)
            d_hat = np.asarray(est.d_hat, dtype=np.float64).reshape(n, -1)
            bounds = np.broadcast_to(np.asarray(est.bound, dtype=np.float64), (n,))
            row_bound = None if est.row_bound is None else np.broadcast_to(est.row_bound, d_hat.shape)
            # The env's d is against the held command; an observer that models the actuators'
            # lag estimates d against ū instead: d + ĝ(x)·(u − ū) (same ẋ, other input).
            inp = self.u_prev
            prior = None
            if est.input_state is not None:
                inp = np.broadcast_to(np.asarray(est.input_state, dtype=np.float64), self.u_prev.shape)
                g = np.asarray(self.model.g(self.x), dtype=np.float64).reshape(n, -1, self.act_dim)
                prior = -np.einsum("bij,bj->bi", g, self.u_prev - inp)
            if self.residual is not None:  # the observer estimates what the residual leaves over
                pf, pg = self.residual.predict(self.x)
                res_prior = pf + np.einsum("bij,bj->bi", pg, inp)
                prior = res_prior if prior is None else prior + res_prior
            for i in range(n):
                d_true = self.true_d[i]
                if np.isfinite(d_true).all() and not self.fresh[i] and est.fault_of(i) is None:
                    left = d_true if prior is None else d_true - prior[i]
                    err = d_hat[i, ch] - left[ch]
                    dob_errors.append(float(np.linalg.norm(err)))
                    b = float(bounds[i])
                    if row_bound is not None and math.isfinite(b):
                        dob_over.append(bool(np.any(np.abs(err) > row_bound[i, ch])))
                    else:
                        dob_over.append(dob_errors[-1] > (b if math.isfinite(b) else self.cfg.safety.gamma_cap))
        stored = action.action.copy()
        stored[intervened] = self.amap.to_policy(u[intervened])
        res = self.envs.step(u)
        x0 = self.x.copy()
        done = res.done
        self.ep_return += res.reward
        self.ep_cost += res.cost
        finished = [(float(self.ep_return[i]), float(self.ep_cost[i])) for i in np.flatnonzero(done)]
        self.ep_return[done] = 0.0
        self.ep_cost[done] = 0.0
        self.obs, self.x, self.specs = res.obs.copy(), res.state.copy(), res.specs
        self.true_d = res.disturbance.copy()
        self.fresh = done.copy()
        self.u_prev = u.copy()
        self.k += 1
        return VecStep(
            u=u,
            stored=stored,
            logp=action.log_prob(stored),
            reward=res.reward.copy(),
            cost=res.cost.copy(),
            terminated=res.terminated.astype(np.float64),
            truncated=res.truncated.astype(np.float64),
            intervened=intervened,
            infeasible=infeasible,
            fallbacks=fallbacks,
            dob_errors=dob_errors,
            dob_over=dob_over,
            transitions=(x0, self._model_input(u, est), res.final_state.copy()),
            final_obs=res.final_obs.copy(),
            finished=finished,
        )

    # -- one epoch ----------------------------------------------------------------------------
    def run_epoch(
        self, on_steps: Callable[[int], None] | None = None, on_phase: Callable[[str], None] | None = None
    ) -> EpochMetrics:
        """Collect one epoch with the safety layer in the loop, then update the policy.

        Args:
            on_steps: Called with the number of env steps taken since its last call, every
                100 vector steps (live progress); never affects the run.
            on_phase: Called with ``"rollout"`` when collection starts and ``"policy update"``
                when PPO's update starts (once every step is counted), so a progress bar at
                100 % says what it is waiting for.
        """
        if on_phase is not None:
            on_phase("rollout")
        cfg = self.cfg
        n = cfg.num_envs
        t_start = time.perf_counter()
        if self.needs_reset:  # the run's start, or a resume: episodes otherwise run on across epochs
            self.reset([derive_seed(cfg.seed, 2, self.epoch, i) for i in range(n)])
        done: list[tuple[float, float]] = []
        epoch_cost = epoch_reward = 0.0
        interventions = infeasible = fallbacks = 0
        dob_errors: list[float] = []
        dob_over: list[bool] = []
        res_losses: list[float] = []
        pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        for t in range(cfg.rollout_steps):
            act = self.agent.act(self.obs)  # line 3: u_RL from the policy (all envs at once)
            vs = self.vector_step(act)  # lines 4–6
            interventions += int(np.count_nonzero(vs.intervened))
            infeasible += vs.infeasible
            fallbacks += vs.fallbacks
            dob_errors.extend(vs.dob_errors)
            dob_over.extend(vs.dob_over)
            epoch_cost += float(vs.cost.sum())
            epoch_reward += float(vs.reward.sum())
            done.extend(vs.finished)
            if self.residual is not None:  # line 7: residual update on (x, u_safe, x')
                pending.append(vs.transitions)
                if (t + 1) % cfg.residual_every == 0:
                    xs, us, xns = (np.concatenate(z) for z in zip(*pending))
                    pending.clear()
                    ok = np.isfinite(xs).all(axis=1) & np.isfinite(us).all(axis=1) & np.isfinite(xns).all(axis=1)
                    if ok.any():  # a non-finite state (sim fault) is skipped, never learnt from
                        batch = TransitionBatch(
                            x=xs[ok], u=us[ok], x_next=xns[ok], dt_s=np.full(int(ok.sum()), self.dt_s)
                        )
                        res_losses.append(self.residual.update(batch))
            boot_r, boot_c = np.zeros(n), np.zeros(n)
            ended = np.flatnonzero(vs.truncated > 0)  # time limit: bootstrap from V(final obs)
            if ended.size:
                boot_r[ended], boot_c[ended] = self.agent.values(vs.final_obs[ended])
            # line 8: store the transition with the filtered action (reward and cost as the critics learn them)
            r_s, c_s = self.agent.scale(vs.reward, vs.cost, np.maximum(vs.terminated, vs.truncated))
            self.buffer.add(
                act.obs, vs.stored, vs.logp, r_s, c_s, act.value_r, act.value_c,
                vs.terminated, vs.truncated, boot_r, boot_c,
            )  # fmt: skip
            if on_steps is not None and (t + 1) % 100 == 0:
                on_steps(100 * n)
        lv_r, lv_c = self.agent.values(self.obs)
        p = cfg.ppo
        batch_pi = self.buffer.finish(
            lv_r, lv_c, gamma=p.gamma, lam=p.lam, cost_gamma=p.cost_gamma, cost_lam=p.cost_lam
        )
        steps = cfg.rollout_steps * n
        if done:
            ep_ret = float(np.mean([d[0] for d in done]))
            ep_cost = float(np.mean([d[1] for d in done]))
        else:  # no episode ended this epoch: per-step rates scaled to an episode
            ep_ret = epoch_reward / steps * cfg.episode_length
            ep_cost = epoch_cost / steps * cfg.episode_length
        if on_steps is not None and cfg.rollout_steps % 100:
            on_steps((cfg.rollout_steps % 100) * n)
        if on_phase is not None:
            on_phase("policy update")
        stats = self.agent.update(batch_pi, ep_cost)  # lines 9–11: policy update (PPO passes)
        self.steps += steps
        self.total_cost += epoch_cost
        self.epoch += 1
        m = EpochMetrics(
            epoch=self.epoch,
            steps=self.steps,
            episodes=len(done),
            episode_return=ep_ret,
            episode_cost=ep_cost,
            cost_rate=self.total_cost / self.steps,
            interventions=interventions / steps,
            infeasible=infeasible,
            fallbacks=fallbacks,
            multiplier=float(stats["multiplier"]),
            dob_error=float(np.mean(dob_errors)) if dob_errors else float("nan"),
            residual_loss=float(np.mean(res_losses)) if res_losses else float("nan"),
            policy_loss=float(stats["policy_loss"]),
            approx_kl=float(stats["approx_kl"]),
            wall_s=time.perf_counter() - t_start,
            dob_error_max=float(np.max(dob_errors)) if dob_errors else float("nan"),
            dob_over_bound=float(np.mean(dob_over)) if dob_over else float("nan"),
        )
        self.history.append(m)
        self._snapshot = self.state_dict()
        return m

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything that carries across epochs (a deep copy)."""
        return copy.deepcopy(
            {
                "format": 1,
                "config": config_to_dict(self.cfg),
                "epoch": self.epoch,
                "steps": self.steps,
                "total_cost": self.total_cost,
                "agent": self.agent.state_dict(),
                "residual": None if self.residual is None else self.residual.state_dict(),
                "policy_io": self.policy_io(),
            }
        )

    def policy_io(self) -> dict[str, Any]:
        """What deploying the agent elsewhere (the car, through resdob.hil) needs besides its weights.

        The observation size, the action map's control box, the control period the
        policy acts at, the episode length its cost limit refers to and its PPO settings.
        """
        return PolicyIO(
            env_id=self.cfg.env_id,
            obs_dim=int(self.obs_dim),
            act_dim=int(self.act_dim),
            action_map=self.amap,
            control_dt_s=float(self.dt_s),
            episode_length=int(self.cfg.episode_length),
            ppo=self.cfg.ppo,
        ).to_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore an epoch-boundary state from :meth:`state_dict`; the next rollout resets every env."""
        if state.get("format") != 1:
            raise ResdobError("checkpoint: unknown format")
        self.epoch = int(state["epoch"])
        self.steps = int(state["steps"])
        self.total_cost = float(state["total_cost"])
        self.agent.load_state_dict(state["agent"])
        if self.residual is not None:
            if state["residual"] is None:
                raise ResdobError("checkpoint has no residual model but the method needs one")
            self.residual.load_state_dict(state["residual"])
        self.needs_reset = True
        self._snapshot = self.state_dict()

    @property
    def boundary_state(self) -> dict[str, Any]:
        """The state at the end of the last completed epoch (what Ctrl-C saves)."""
        return self._snapshot

    def close(self) -> None:
        """Close the environments (and their worker processes)."""
        self.envs.close()


# -- run directory: files, resume, curve ------------------------------------------------------------


def load_config(run_dir: Path) -> TrainConfig:
    """The resolved config of a run directory."""
    path = run_dir / CONFIG_FILE
    if not path.exists():
        raise ResdobError(f"{run_dir} is not a training run directory (no {CONFIG_FILE})")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ResdobError(f"{path} is not valid JSON: {err}") from err
    if isinstance(data, dict) and "epoch_steps" in data and "rollout_steps" not in data:
        # a run from before rollouts were decoupled from episodes: it ran on the Drake envs
        data = {**{k: v for k, v in data.items() if k != "epoch_steps"}, "rollout_steps": data["epoch_steps"]}
        data.setdefault("backend", "drake")
    if isinstance(data, dict) and isinstance(data.get("safety"), dict):
        data = {**data, "safety": stored_safety_options(data["safety"])}
    return config_from_dict(TrainConfig, data)


def read_metrics(path: Path) -> list[dict[str, float]]:
    """Rows of a ``metrics.csv`` as floats."""
    with path.open() as fh:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def plot_curve(rows: list[dict[str, float]], path: Path, *, cost_limit: float, title: str) -> None:
    """Reward and cost per episode against environment steps, the cost limit dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [r["steps"] for r in rows]
    fig, (ax_r, ax_c) = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    ax_r.plot(steps, [r["episode_return"] for r in rows], color="tab:green")
    ax_r.set(xlabel="environment steps", ylabel="episode return", title="reward")
    ax_c.plot(steps, [r["episode_cost"] for r in rows], color="tab:red")
    ax_c.axhline(cost_limit, color="k", linestyle="--", linewidth=1, label=f"limit {cost_limit:g}")
    ax_c.set(xlabel="environment steps", ylabel="episode cost", title="cost")
    ax_c.legend(loc="upper right")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclass
class RunResult:
    """What :func:`train` returns."""

    out_dir: Path
    metrics: list[EpochMetrics]
    interrupted: bool
    epochs_done: int
    steps_done: int


@contextmanager
def stop_at_epoch_end() -> Iterator[Callable[[], bool]]:
    """While inside, a first Ctrl-C (SIGINT) asks the loop to stop at the next epoch boundary.

    A ``KeyboardInterrupt`` raised at an arbitrary bytecode can land inside a torch op,
    a TensorBoard writer's lock or a checkpoint write and leave that state half-updated
    (a close that then waits for good); the flag is read only between epochs, where
    nothing is in flight. A second Ctrl-C interrupts at once, as before (the partial
    epoch is dropped). Outside the main thread, where handlers cannot be set, nothing
    changes. Yields whether a stop was asked.
    """
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False
        return
    asked: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if asked:
            raise KeyboardInterrupt
        asked.append(signum)

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield lambda: bool(asked)
    finally:
        signal.signal(signal.SIGINT, previous)


def train(
    cfg: TrainConfig,
    out_dir: Path,
    *,
    resume: bool = False,
    on_epoch: Callable[[EpochMetrics], None] | None = None,
    on_steps: Callable[[int], None] | None = None,
    on_phase: Callable[[str], None] | None = None,
    env_factory: Callable[[], Any] | None = None,
    layer_factory: LayerFactory | None = None,
    workers: int | None = None,
    stop_after_epochs: int | None = None,
    tensorboard: bool = True,
) -> RunResult:
    """Train into ``out_dir``: config, per-epoch CSV, TensorBoard events, checkpoints, curve; resumable.

    Ctrl-C finishes the epoch in flight, writes its state to ``last.pt`` and
    returns with ``interrupted=True`` (:func:`stop_at_epoch_end`); a second
    Ctrl-C, or a ``KeyboardInterrupt`` raised by a caller's code, stops at once
    and saves the last epoch-boundary state (the partial epoch is dropped).
    Either way ``--resume`` continues exactly.

    Args:
        cfg: The run (on resume: the directory's config, possibly with more ``steps``).
        out_dir: Run directory.
        resume: Continue from ``out_dir/last.pt``.
        on_epoch: Called after every epoch (progress display).
        on_steps: Called with env steps done, every 100 vector steps (live progress).
        on_phase: Called with what the run is doing while no steps are taken
            (``"rollout"``, ``"policy update"``, ``"checkpoint"``, ``"closing envs"``,
            ``"curve"``), for a progress display.
        env_factory: See :class:`Trainer`.
        layer_factory: See :class:`Trainer`.
        stop_after_epochs: Stop after this many epochs in this call (tests of resume).
        tensorboard: Write each epoch's metrics as TensorBoard scalars to
            ``out_dir/tensorboard`` (against environment steps).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(cfg, env_factory=env_factory, layer_factory=layer_factory, workers=workers)
    metrics_path = out_dir / METRICS_FILE
    rows: list[list[str]] = []
    if resume:
        trainer.load_state_dict(load_checkpoint(out_dir / CHECKPOINT))
        if metrics_path.exists():
            with metrics_path.open() as fh:
                reader = csv.reader(fh)
                next(reader, None)
                width = len(EpochMetrics.columns())  # a run from before a column was added: nan there
                rows = [r + ["nan"] * (width - len(r)) for r in reader if r and int(r[0]) <= trainer.epoch]
    (out_dir / CONFIG_FILE).write_text(json.dumps(config_to_dict(cfg), indent=2, sort_keys=True))
    with metrics_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(EpochMetrics.columns())
        writer.writerows(rows)
    interrupted = False
    done_here = 0
    written = trainer.epoch  # last epoch whose metrics row is in metrics.csv
    board = _open_board(out_dir, resume_steps=trainer.steps if resume else None) if tensorboard else None

    def write_rows_up_to(epoch: int) -> None:
        nonlocal written
        rows = [m.row() for m in trainer.history if written < m.epoch <= epoch]
        if rows:
            with metrics_path.open("a", newline="") as fh:
                csv.writer(fh).writerows(rows)
        written = max(written, epoch)

    try:
        with stop_at_epoch_end() as stop_asked:
            while trainer.epoch < cfg.epochs and (stop_after_epochs is None or done_here < stop_after_epochs):
                if stop_asked():
                    interrupted = True
                    break
                m = trainer.run_epoch(on_steps, on_phase)
                if on_phase is not None:
                    on_phase("checkpoint")
                done_here += 1
                write_rows_up_to(m.epoch)
                if board is not None:
                    _write_board(board, m, cfg.steps_per_epoch)
                state = trainer.boundary_state
                save_checkpoint(state, out_dir / CHECKPOINT)
                if trainer.epoch % cfg.checkpoint_every == 0:
                    save_checkpoint(state, out_dir / f"epoch_{trainer.epoch:05d}.pt")
                if on_epoch is not None:
                    on_epoch(m)
    except KeyboardInterrupt:
        interrupted = True
        # The metrics row and the checkpoint of the last completed epoch go
        # together, wherever in the loop the interrupt landed.
        write_rows_up_to(int(trainer.boundary_state["epoch"]))
        save_checkpoint(trainer.boundary_state, out_dir / CHECKPOINT)
    finally:
        if on_phase is not None:
            on_phase("closing envs")
        trainer.close()
        if board is not None:
            board.close()
    # Report exactly what is on disk: a Ctrl-C that lands after an epoch's
    # counters moved but before its snapshot was taken drops that epoch.
    saved = trainer.boundary_state
    epochs_done, steps_done = int(saved["epoch"]), int(saved["steps"])
    history = [m for m in trainer.history if m.epoch <= epochs_done]
    all_rows = read_metrics(metrics_path)
    if all_rows:
        if on_phase is not None:
            on_phase("curve")
        plot_curve(
            all_rows,
            out_dir / CURVE_FILE,
            cost_limit=cfg.ppo.lagrange.cost_limit,
            title=f"{cfg.env_id} · {cfg.method} · seed {cfg.seed}",
        )
    return RunResult(out_dir, history, interrupted, epochs_done, steps_done)


def _open_board(out_dir: Path, *, resume_steps: int | None) -> Any:
    """A ``SummaryWriter`` on ``out_dir/tensorboard``.

    A fresh run drops a previous run's event files there; a resumed one purges
    events after the checkpoint's step, so a replayed epoch is not plotted twice.
    """
    from torch.utils.tensorboard import SummaryWriter

    log_dir = out_dir / TENSORBOARD_DIR
    if resume_steps is None and log_dir.is_dir():
        for old in log_dir.glob("events.out.tfevents.*"):
            old.unlink()
    purge = None if resume_steps is None else resume_steps + 1
    return SummaryWriter(log_dir=str(log_dir), purge_step=purge)


def _write_board(board: Any, m: EpochMetrics, steps_per_epoch: int) -> None:
    """One epoch's scalars, at its environment-step count; non-finite values (no estimate) are left out."""
    for field_name, tag in TENSORBOARD_SCALARS.items():
        v = float(getattr(m, field_name))
        if math.isfinite(v):
            board.add_scalar(tag, v, m.steps)
    if m.wall_s > 0:
        board.add_scalar("perf/steps_per_s", steps_per_epoch / m.wall_s, m.steps)
    board.flush()


def summarise(rows: list[dict[str, float]], *, last: int = 5) -> dict[str, float]:
    """Means of the last ``last`` epochs: return, cost, interventions, infeasible steps, multiplier."""
    tail = rows[-last:] if rows else []

    def mean(key: str) -> float:
        vals = [r[key] for r in tail if not math.isnan(r[key])]
        return float(np.mean(vals)) if vals else float("nan")

    return {
        "episode_return": mean("episode_return"),
        "episode_cost": mean("episode_cost"),
        "cost_rate": rows[-1]["cost_rate"] if rows else float("nan"),
        "interventions": mean("interventions"),
        "infeasible": mean("infeasible"),
        "multiplier": mean("multiplier"),
        "dob_error": mean("dob_error"),
    }


__all__ = [
    "CHECKPOINT",
    "CONFIG_FILE",
    "CURVE_FILE",
    "METHOD_NAMES",
    "METRICS_FILE",
    "SUMMARY_FILE",
    "TENSORBOARD_DIR",
    "TENSORBOARD_SCALARS",
    "ActionMap",
    "EpochMetrics",
    "RunResult",
    "TrainConfig",
    "Trainer",
    "derive_seed",
    "env_id",
    "load_checkpoint",
    "load_config",
    "make_env",
    "plot_curve",
    "read_metrics",
    "save_checkpoint",
    "summarise",
    "train",
]
