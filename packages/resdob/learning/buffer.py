"""On-policy rollout storage for vectorised environments, laid out ``(T, N)``."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from resdob.core import FloatArray, InvalidInputError
from resdob.learning.ppo import gae


@dataclass(frozen=True)
class RolloutBatch:
    """A finished rollout, flattened to ``B = T·N`` rows, ready for an update.

    Attributes:
        obs: Normalised observations the policy saw, ``(B, obs_dim)``.
        act: Stored actions (the *filtered* ones, in policy space), ``(B, act_dim)``.
        logp: ``log π_old(act|obs)`` scored at collection time, ``(B,)``.
        adv_r: Reward advantages, ``(B,)``.
        adv_c: Cost advantages, ``(B,)``.
        ret_r: Reward-critic targets, ``(B,)``.
        ret_c: Cost-critic targets, ``(B,)``.
    """

    obs: FloatArray
    act: FloatArray
    logp: FloatArray
    adv_r: FloatArray
    adv_c: FloatArray
    ret_r: FloatArray
    ret_c: FloatArray

    def __len__(self) -> int:
        return int(self.obs.shape[0])


class RolloutBuffer:
    """Collects ``T`` vector steps of ``N`` environments and computes GAE for reward and cost."""

    def __init__(self, horizon: int, num_envs: int, obs_dim: int, act_dim: int) -> None:
        if horizon < 1 or num_envs < 1:
            raise InvalidInputError(f"RolloutBuffer: horizon and num_envs must be ≥ 1, got {horizon}, {num_envs}")
        t, n = horizon, num_envs
        self.horizon, self.num_envs = t, n
        self.obs = np.zeros((t, n, obs_dim))
        self.act = np.zeros((t, n, act_dim))
        self.logp = np.zeros((t, n))
        self.rew = np.zeros((t, n))
        self.cost = np.zeros((t, n))
        self.v_r = np.zeros((t, n))
        self.v_c = np.zeros((t, n))
        self.terminated = np.zeros((t, n))
        self.end = np.zeros((t, n))
        self.boot_r = np.zeros((t, n))
        self.boot_c = np.zeros((t, n))
        self.ptr = 0

    @property
    def full(self) -> bool:
        """True once ``horizon`` steps are stored."""
        return self.ptr == self.horizon

    def add(
        self,
        obs: FloatArray,
        act: FloatArray,
        logp: FloatArray,
        reward: FloatArray,
        cost: FloatArray,
        value_r: FloatArray,
        value_c: FloatArray,
        terminated: FloatArray,
        truncated: FloatArray,
        boot_r: FloatArray | None = None,
        boot_c: FloatArray | None = None,
    ) -> None:
        """Store one vector step; ``boot_*`` are ``V(final obs)`` for envs truncated at this step."""
        if self.full:
            raise InvalidInputError("RolloutBuffer: full; call finish() first")
        t = self.ptr
        self.obs[t], self.act[t], self.logp[t] = obs, act, logp
        self.rew[t], self.cost[t], self.v_r[t], self.v_c[t] = reward, cost, value_r, value_c
        term = np.asarray(terminated, dtype=np.float64)
        trunc = np.asarray(truncated, dtype=np.float64)
        self.terminated[t] = term
        self.end[t] = np.maximum(term, trunc)
        self.boot_r[t] = 0.0 if boot_r is None else boot_r
        self.boot_c[t] = 0.0 if boot_c is None else boot_c
        self.ptr += 1

    def mark_truncated(self, boot_r: FloatArray | float, boot_c: FloatArray | float) -> None:
        """End every env's episode at the last stored step (cut short, bootstrapped with ``V(next obs)``).

        For a continuing task that was interrupted (the car's e-stop): the stored
        trajectory ends there and the next step starts a new one.
        """
        if self.ptr == 0:
            raise InvalidInputError("RolloutBuffer: nothing stored to truncate")
        t = self.ptr - 1
        self.end[t] = 1.0
        self.boot_r[t] = boot_r
        self.boot_c[t] = boot_c

    def finish(
        self,
        last_v_r: FloatArray,
        last_v_c: FloatArray,
        *,
        gamma: float,
        lam: float,
        cost_gamma: float,
        cost_lam: float,
    ) -> RolloutBatch:
        """Bootstrap the unfinished episodes with ``V(last obs)``, run GAE, flatten, and reset."""
        t = self.ptr
        if t == 0:
            raise InvalidInputError("RolloutBuffer: nothing stored")
        sl = slice(0, t)
        end = self.end[sl].copy()
        nv_r = np.empty((t, self.num_envs))
        nv_c = np.empty((t, self.num_envs))
        nv_r[:-1], nv_c[:-1] = self.v_r[1:t], self.v_c[1:t]
        nv_r[-1], nv_c[-1] = last_v_r, last_v_c
        ended = end > 0
        nv_r[ended], nv_c[ended] = self.boot_r[sl][ended], self.boot_c[sl][ended]
        last_open = end[-1] == 0
        end[-1] = 1.0  # the rollout's end cuts every recursion (values were bootstrapped above)
        nv_r[-1, last_open], nv_c[-1, last_open] = np.asarray(last_v_r)[last_open], np.asarray(last_v_c)[last_open]
        term = self.terminated[sl]
        adv_r, ret_r = gae(self.rew[sl], self.v_r[sl], nv_r, term, end, gamma=gamma, lam=lam)
        adv_c, ret_c = gae(self.cost[sl], self.v_c[sl], nv_c, term, end, gamma=cost_gamma, lam=cost_lam)
        b = t * self.num_envs
        batch = RolloutBatch(
            obs=self.obs[sl].reshape(b, -1).copy(),
            act=self.act[sl].reshape(b, -1).copy(),
            logp=self.logp[sl].reshape(b).copy(),
            adv_r=adv_r.reshape(b),
            adv_c=adv_c.reshape(b),
            ret_r=ret_r.reshape(b),
            ret_c=ret_c.reshape(b),
        )
        self.ptr = 0
        return batch
