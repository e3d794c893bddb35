"""A PPO-Lagrangian policy on the car: loaded from a simulator checkpoint, trained on through the harness.

The paper pre-trains the car's policy in the simulator ignoring the hazard and
then continues training on the car. :func:`load_policy_checkpoint` reads a
``resdob train`` checkpoint (``last.pt``) of the simulated F1/10 arena;
:class:`OnCarAgent` drives with it through the harness:

* the observation is :func:`resdob.sim.arena.observation` — the very function
  the simulated env uses — and actions go through the training's
  :class:`~resdob.learning.ActionMap` (its control box is in the checkpoint);
* the policy acts at the control period it was trained at (the simulator's
  20 ms; the harness's faster periods hold the action in between), while the
  observer and the filter run every harness period;
* with training on it stores ``(obs, action, logp, reward, cost, V_r, V_c)``
  per decision — the reward is the simulator's (progress, a time penalty per
  decision, a bonus per goal), the cost is 1 when any period of the decision
  violated — the *filtered* action when the filter changed it, scored under
  the acting policy, and every ``update_every`` decisions runs a
  PPO-Lagrangian update with the multiplier on (pre-training held it at 0).

Updates never block the real-time loop: with a thread worker the update runs
on a learner copy in a background thread and the new weights are swapped in
between two control steps (each step acts on one consistent snapshot). In
lock-step runs the update runs in the step itself, so runs stay deterministic.
:class:`BackgroundResidual` does the same for the online residual model.
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from resdob.core import (
    FloatArray,
    InvalidInputError,
    ResdobError,
    TimeNs,
    TransitionBatch,
    option,
)
from resdob.hil.limits import check_range
from resdob.learning import (
    MLPResidual,
    PolicyIO,
    PPOLagrangian,
    RolloutBuffer,
    gaussian_log_prob,
    load_checkpoint,
)
from resdob.sim import arena

WorkerKind = Literal["auto", "thread", "inline"]


@dataclass(frozen=True)
class PolicyConfig:
    """Which policy drives the car, and whether it keeps learning there."""

    policy: str = option(
        "scripted", help="'scripted' (the goal-seeking stand-in) or 'checkpoint:PATH' (a `resdob train` last.pt)"
    )
    train: bool = option(False, help="continue PPO-Lagrangian training on the car (needs a checkpoint policy)")
    update_every: int = option(500, help="policy decisions between on-car PPO-Lagrangian updates")
    deterministic: bool = option(False, help="without --train: drive with the policy mean instead of sampling")
    policy_seed: int = option(0, help="seed of the on-car action sampling")
    cost_limit: float = option(-1.0, help="on-car cost limit per episode (< 0: the checkpoint's)")
    worker: WorkerKind = option(
        "auto",
        help="where PPO updates run: thread (background thread), inline (in the step), "
        "auto (thread in real time, inline in lock-step)",
    )

    def __post_init__(self) -> None:
        if self.policy != "scripted" and not self.policy.startswith("checkpoint:"):
            raise InvalidInputError(
                f"PolicyConfig: policy must be 'scripted' or 'checkpoint:PATH', got {self.policy!r}"
            )
        if self.policy.startswith("checkpoint:") and not self.checkpoint:
            raise InvalidInputError("PolicyConfig: 'checkpoint:' needs a path")
        if self.train and self.policy == "scripted":
            raise InvalidInputError("PolicyConfig: --train needs a learnt policy (--policy checkpoint:PATH)")
        check_range("PolicyConfig", "update_every", self.update_every, 2, 1_000_000)
        check_range("PolicyConfig", "cost_limit", self.cost_limit, -1e9, 1e9)
        check_range("PolicyConfig", "policy_seed", self.policy_seed, 0, 2**63 - 1)
        if self.worker not in ("auto", "thread", "inline"):
            raise InvalidInputError(f"PolicyConfig: worker must be auto, thread or inline, got {self.worker!r}")

    @property
    def checkpoint(self) -> str | None:
        """The checkpoint path, or ``None`` for the scripted policy."""
        return self.policy.split(":", 1)[1] if self.policy.startswith("checkpoint:") else None

    def background(self, lockstep: bool) -> bool:
        """Whether updates run in a background thread (``auto``: in real-time runs)."""
        return self.worker == "thread" or (self.worker == "auto" and not lockstep)


def load_policy_checkpoint(path: str | Path) -> tuple[PPOLagrangian, PolicyIO]:
    """The agent of a ``resdob train`` checkpoint of the F1/10 arena, ready for the car.

    Raises:
        ResdobError: No file, an unreadable file, or not a resdob training checkpoint.
        InvalidInputError: The checkpoint's policy does not fit the car (observation or action size).
    """
    p = Path(path)
    try:
        state = load_checkpoint(p)
    except ResdobError as err:
        raise ResdobError(f"policy {err} (train one: resdob train --robot f110 --task arena)") from err
    if "agent" not in state:
        raise ResdobError(f"policy checkpoint {p} is not a resdob training checkpoint (no agent)")
    try:
        io = PolicyIO.from_dict(state.get("policy_io"))
    except ResdobError as err:
        raise ResdobError(f"policy checkpoint {p}: {err}") from err
    ppo = io.ppo
    if io.obs_dim != arena.OBS_DIM:
        raise InvalidInputError(
            f"policy checkpoint {p}: observation size {io.obs_dim} (from {io.env_id}), but the car's arena "
            f"observation has {arena.OBS_DIM} entries ({', '.join(arena.OBS_NAMES)}); use an F110Arena checkpoint"
        )
    if io.act_dim != 2 or io.action_map.dim != 2:
        raise InvalidInputError(f"policy checkpoint {p}: {io.act_dim} actions, the car takes 2 ([c_v, tan δ])")
    if not (io.control_dt_s > 0 and io.episode_length > 0):
        raise ResdobError(f"policy checkpoint {p}: control_dt_s and episode_length must be > 0")
    agent = PPOLagrangian(io.obs_dim, io.act_dim, ppo)
    try:
        agent.load_state_dict(state["agent"])
    except (KeyError, RuntimeError) as err:
        raise InvalidInputError(
            f"policy checkpoint {p}: weights do not fit a {io.obs_dim}-input policy: {err}"
        ) from err
    return agent, io


class _Inline:
    """An executor that runs the job at once (lock-step runs: deterministic)."""

    def submit(self, fn: Callable[..., Any], *args: Any) -> Future[Any]:
        fut: Future[Any] = Future()
        try:
            fut.set_result(fn(*args))
        except BaseException as err:  # handed to the caller through the future, like a thread's
            fut.set_exception(err)
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        del wait, cancel_futures


@dataclass
class _Decision:
    obs: FloatArray  # normalised, as the policy saw it
    action: FloatArray  # sampled, policy space
    mean: FloatArray
    log_std: FloatArray
    value_r: float
    value_c: float
    u_nom: FloatArray
    stored: FloatArray | None = None
    periods: int = 0
    reward: float = 0.0
    cost: float = 0.0


@dataclass
class LearningEvent:
    """One learning event for the log's ``/hil/learning`` topic."""

    kind: str
    data: dict[str, Any] = field(default_factory=dict)


class OnCarAgent:
    """Drives the car with a PPO-Lagrangian policy and (optionally) keeps training it.

    Args:
        agent: The pre-trained agent (from :func:`load_policy_checkpoint`); with a
            background worker it becomes the learner and a copy acts.
        io: Its interface (action map, control period, episode length).
        goal: Returns the target goal ``p_WG`` (the task's, after it saw the current state).
        period_ns: The harness period.
        config: Policy settings.
        background: Run updates in a background thread (real time) instead of inline.
    """

    def __init__(
        self,
        agent: PPOLagrangian,
        io: PolicyIO,
        goal: Callable[[], tuple[float, float]],
        period_ns: TimeNs,
        config: PolicyConfig,
        *,
        background: bool,
    ) -> None:
        if config.train:
            torch.set_num_threads(1)  # small networks: one thread is fastest and keeps updates bit-exact
        self.io = io
        self.config = config
        self.goal = goal
        self.amap = io.action_map
        self.train = config.train
        self.background = background and config.train
        self.worker = "thread" if self.background else "inline"
        self.decimation = max(1, round(io.control_dt_s * 1e9 / period_ns))
        lag = agent.config.lagrange
        limit = lag.cost_limit if config.cost_limit < 0 else config.cost_limit
        # on the car the Lagrangian is on, whatever pre-training did with it
        agent.multiplier.config = replace(lag, fixed=False, cost_limit=limit)
        self.learner = agent
        self.actor = copy.deepcopy(agent) if self.background else agent
        self.rng = np.random.default_rng(config.policy_seed)
        self.buffer = RolloutBuffer(config.update_every, 1, io.obs_dim, io.act_dim)
        self._exec: ThreadPoolExecutor | _Inline = (
            ThreadPoolExecutor(max_workers=1, thread_name_prefix="resdob-ppo") if self.background else _Inline()
        )
        self._lock = threading.Lock()
        self._ready: tuple[PPOLagrangian, dict[str, float], int] | None = None
        self._futures: list[Future[Any]] = []
        self._open: _Decision | None = None
        self._rollout_cost = 0.0
        self.decisions = 0
        self.updates = 0  # updates finished (and swapped in)
        self.submitted = 0
        self.interrupts = 0
        self.multiplier = float(agent.multiplier.value)
        self.last_stats: dict[str, float] = {}
        self.error: BaseException | None = None
        self.update_threads: set[int] = set()  # threads the updates ran on (diagnostics, tests)
        self.update_cpu_ns: list[int] = []  # CPU time of each update on its thread

    # -- acting -------------------------------------------------------------------------------
    def observation(self, x: FloatArray) -> FloatArray:
        """The policy observation for state ``x`` (the simulator's, :func:`resdob.sim.arena.observation`)."""
        return arena.observation(x, np.asarray(self.goal(), dtype=np.float64))

    def control(self, x: FloatArray, task_rec: dict[str, Any] | None) -> FloatArray:
        """The nominal control for this period; a new decision every ``decimation`` periods.

        ``task_rec`` is the commute task's record of this period (reward, cost), which
        belongs to the decision that led here.
        """
        d = self._open
        if d is not None:
            d.periods += 1
            if task_rec is not None:
                d.reward += float(task_rec.get("reward", 0.0))
                d.cost = max(d.cost, float(task_rec.get("cost", 0.0)))
            if d.periods < self.decimation:
                return d.u_nom
        obs = self.observation(x)[None, :].astype(np.float64)
        act = self.actor.act(obs, deterministic=True, update_stats=False)
        mean = act.mean[0]
        if self.train or not self.config.deterministic:
            a = mean + np.exp(act.log_std) * self.rng.standard_normal(mean.shape)
        else:
            a = mean.copy()
        new = _Decision(
            obs=act.obs[0].copy(),
            action=a,
            mean=mean.copy(),
            log_std=act.log_std.copy(),
            value_r=float(act.value_r[0]),
            value_c=float(act.value_c[0]),
            u_nom=self.amap.to_control(a),
        )
        if d is not None and self.train:
            self._store(d, new)
        self._open = new
        self.decisions += 1
        return new.u_nom

    def applied(self, u: FloatArray) -> None:
        """The control the car got in a decision's first period (filtered / clipped)."""
        d = self._open
        if d is None or d.stored is not None:
            return
        u = np.asarray(u, dtype=np.float64)
        # store what was executed: the filtered action in policy space when the filter (or the
        # servo box) changed the policy's, else the sample itself (as the simulator training does)
        d.stored = d.action.copy() if np.allclose(u, d.u_nom, atol=1e-9) else self.amap.to_policy(u)

    def interrupt(self) -> None:
        """The car stopped driving (e-stop): drop the open decision, end the stored trajectory there."""
        d, self._open = self._open, None
        if d is None:
            return
        self.interrupts += 1
        if self.train and self.buffer.ptr > 0:
            self.buffer.mark_truncated(d.value_r, d.value_c)

    def _store(self, d: _Decision, nxt: _Decision) -> None:
        stored = d.stored if d.stored is not None else d.action
        logp = gaussian_log_prob(stored[None], d.mean[None], d.log_std)
        reward = d.reward - arena.TIME_PENALTY
        self.buffer.add(
            d.obs[None], stored[None], logp, np.array([reward]), np.array([d.cost]),
            np.array([d.value_r]), np.array([d.value_c]), np.zeros(1), np.zeros(1),
        )  # fmt: skip
        self._rollout_cost += d.cost
        if self.buffer.full:
            p = self.learner.config
            batch = self.buffer.finish(
                np.array([nxt.value_r]), np.array([nxt.value_c]),
                gamma=p.gamma, lam=p.lam, cost_gamma=p.cost_gamma, cost_lam=p.cost_lam,
            )  # fmt: skip
            # the multiplier sees the rollout's cost rate scaled to the episode its limit refers to
            ep_cost = self._rollout_cost / len(batch) * self.io.episode_length
            self._rollout_cost = 0.0
            self.submitted += 1
            self._futures.append(self._exec.submit(self._update, batch, ep_cost, self.submitted))

    def _update(self, batch: Any, ep_cost: float, n: int) -> None:
        self.update_threads.add(threading.get_ident())
        if self.background:
            torch.set_num_threads(1)
        c0 = time.thread_time_ns()
        stats = self.learner.update(batch, ep_cost)
        snap = copy.deepcopy(self.learner) if self.background else self.learner
        self.update_cpu_ns.append(time.thread_time_ns() - c0)
        with self._lock:
            self._ready = (snap, stats, n)

    # -- between steps ------------------------------------------------------------------------
    def poll(self) -> list[LearningEvent]:
        """Swap in the newest finished update (call between control steps); returns what happened."""
        self._futures = [f for f in self._futures if not self._reap(f)]
        with self._lock:
            ready, self._ready = self._ready, None
        if ready is None:
            return []
        snap, stats, n = ready
        self.actor = snap
        self.updates = n
        self.multiplier = float(stats["multiplier"])
        self.last_stats = stats
        return [
            LearningEvent(
                "policy_update",
                {
                    "updates": n,
                    "submitted": self.submitted,
                    "multiplier": self.multiplier,
                    "policy_loss": float(stats["policy_loss"]),
                    "value_loss_r": float(stats["value_loss_r"]),
                    "value_loss_c": float(stats["value_loss_c"]),
                    "approx_kl": float(stats["approx_kl"]),
                },
            )
        ]

    def _reap(self, fut: Future[Any]) -> bool:
        if not fut.done():
            return False
        if fut.cancelled():
            return True
        err = fut.exception()
        if err is not None and self.error is None:
            self.error = err
        return True

    def close(self, wait: bool = True) -> None:
        """Finish (``wait``) the update in flight, drop queued ones, stop the worker; swap in a finished update."""
        self._exec.shutdown(wait=wait, cancel_futures=True)
        self.poll()

    def summary(self) -> dict[str, Any]:
        """Training figures for the run summary."""
        return {
            "decisions": self.decisions,
            "decimation": self.decimation,
            "updates": self.updates,
            "submitted": self.submitted,
            "multiplier": self.multiplier,
            "interrupts": self.interrupts,
            "worker": self.worker,
            "error": None if self.error is None else f"{type(self.error).__name__}: {self.error}",
        }


class BackgroundResidual:
    """Online residual updates in a background thread, swapped into the live model between steps.

    A learner copy of the residual takes the updates in order (so the sequence of
    updates is that of an inline run); after each, a snapshot is published, and
    :meth:`poll` rebinds the live model's weights to the newest one — an atomic
    swap between control steps, so observer and filter always see one set of weights.
    """

    def __init__(self, residual: MLPResidual) -> None:
        self.live = residual
        self.learner = copy.deepcopy(residual)
        self._exec = ThreadPoolExecutor(max_workers=1, thread_name_prefix="resdob-residual")
        self._lock = threading.Lock()
        self._ready: tuple[MLPResidual, int, float] | None = None
        self._futures: list[Future[Any]] = []
        self.submitted = 0
        self.applied = 0
        self.losses: list[float] = []
        self.error: BaseException | None = None

    def submit(self, batch: TransitionBatch) -> int:
        """Queue one update; returns its number."""
        self.submitted += 1
        self._futures.append(self._exec.submit(self._run, batch, self.submitted))
        return self.submitted

    def _run(self, batch: TransitionBatch, n: int) -> None:
        torch.set_num_threads(1)
        loss = float(self.learner.update(batch))
        snap = copy.deepcopy(self.learner)
        with self._lock:
            self._ready = (snap, n, loss)

    def poll(self) -> tuple[int, float] | None:
        """Swap in the newest finished update; returns ``(update number, loss)`` when one was swapped in."""
        for f in [f for f in self._futures if f.done()]:
            self._futures.remove(f)
            if not f.cancelled() and f.exception() is not None and self.error is None:
                self.error = f.exception()
        with self._lock:
            ready, self._ready = self._ready, None
        if ready is None:
            return None
        snap, n, loss = ready
        self.live.adopt(snap)
        self.applied = n
        self.losses.append(loss)
        return n, loss

    def close(self, wait: bool = True) -> None:
        """Finish (``wait``) the update in flight, drop queued ones, stop the worker."""
        self._exec.shutdown(wait=wait, cancel_futures=True)


__all__ = [
    "BackgroundResidual",
    "LearningEvent",
    "OnCarAgent",
    "PolicyConfig",
    "PolicyIO",
    "load_policy_checkpoint",
]
