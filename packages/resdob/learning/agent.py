"""PPO-Lagrangian: a Gaussian policy with separate reward and cost critics.

The agent is assembled from small parts: :class:`GaussianPolicy`, two
:class:`Critic`s, a :class:`RunningMeanStd` observation normaliser and a
:class:`LagrangeMultiplier`; the maths lives in :mod:`resdob.learning.ppo`.
Actions are sampled with the agent's own numpy generator, so a seeded run is
repeatable and its state round-trips through :meth:`PPOLagrangian.state_dict`.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from resdob.core import FloatArray, InvalidInputError, option
from resdob.learning.buffer import RolloutBatch
from resdob.learning.lagrange import LagrangeConfig, LagrangeMultiplier
from resdob.learning.networks import Critic, GaussianPolicy, ReturnScaler, RunningMeanStd
from resdob.learning.ppo import (
    approx_kl,
    clipped_surrogate_loss,
    gaussian_entropy_t,
    gaussian_log_prob,
    gaussian_log_prob_t,
    lagrangian_advantage,
    value_loss,
)


@dataclass(frozen=True)
class PPOLagConfig:
    """Hyper-parameters of PPO-Lagrangian (defaults follow common Safety-Gym settings)."""

    hidden: tuple[int, ...] = option((64, 64), help="hidden layer widths of the policy and both critics")
    gamma: float = option(0.99, help="reward discount")
    lam: float = option(0.95, help="reward GAE lambda")
    cost_gamma: float = option(0.99, help="cost discount")
    cost_lam: float = option(0.95, help="cost GAE lambda")
    clip: float = option(0.2, help="PPO ratio clip epsilon")
    policy_lr: float = option(3e-4, help="policy Adam learning rate")
    critic_lr: float = option(1e-3, help="critics' Adam learning rate")
    update_epochs: int = option(5, help="passes over each rollout per update")
    minibatch_size: int = option(1024, help="rows per gradient step")
    target_kl: float = option(0.02, help="stop an update's passes once the approximate KL exceeds this")
    max_grad_norm: float = option(0.5, help="gradient-norm clip for policy and critics")
    init_log_std: float = option(-0.5, help="initial log standard deviation of the Gaussian policy")
    entropy_coef: float = option(0.0, help="entropy bonus weight")
    normalise_obs: bool = option(True, help="normalise observations with running mean/std")
    separate_advantages: bool = option(
        True, help="standardise A_r and centre A_c before combining (OmniSafe); off: normalise A_r − λ·A_c once"
    )
    standardise_cost_advantage: bool = option(
        False,
        help="with separate_advantages, standardise A_c as well as A_r (λ = 1 then weighs them alike); "
        "off: centre A_c only (OmniSafe)",
    )
    scale_rewards: bool = option(
        True, help="divide reward and cost by the running std of their discounted returns (stored, not reported)"
    )
    float32: bool = option(True, help="float32 networks (off: float64)")
    critic_init_gain: float = option(0.01, help="initial weight gain of the critics' output layers")
    fused_update: bool = option(
        True, help="one backward of policy + value_coef·critic losses and one clipped step per minibatch"
    )
    value_coef: float = option(0.5, help="weight of the critics' loss in the fused update")
    lagrange: LagrangeConfig = option(factory=LagrangeConfig, help="Lagrange multiplier settings")

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise InvalidInputError(f"PPOLagConfig: hidden widths must be ≥ 1, got {self.hidden}")
        for name in ("gamma", "lam", "cost_gamma", "cost_lam"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise InvalidInputError(f"PPOLagConfig: {name} must lie in [0, 1]")
        positive = ("clip", "policy_lr", "critic_lr", "target_kl", "max_grad_norm", "critic_init_gain", "value_coef")
        if any(not (math.isfinite(getattr(self, k)) and getattr(self, k) > 0) for k in positive):
            raise InvalidInputError(f"PPOLagConfig: {', '.join(positive)} must be finite and > 0")
        if self.standardise_cost_advantage and not self.separate_advantages:
            raise InvalidInputError("PPOLagConfig: standardise_cost_advantage needs separate_advantages")
        if self.update_epochs < 1 or self.minibatch_size < 1:
            raise InvalidInputError("PPOLagConfig: update_epochs and minibatch_size must be ≥ 1")
        if self.entropy_coef < 0 or not math.isfinite(self.init_log_std):
            raise InvalidInputError("PPOLagConfig: entropy_coef must be ≥ 0 and init_log_std finite")


@dataclass(frozen=True)
class Action:
    """What :meth:`PPOLagrangian.act` returns for a batch of ``N`` observations.

    Attributes:
        obs: The normalised observations the policy saw, ``(N, obs_dim)`` (store these).
        action: Sampled (or mean) actions in policy space, ``(N, act_dim)``.
        mean: Policy means, ``(N, act_dim)``; with :attr:`log_std` scores other actions.
        log_std: ``(act_dim,)``.
        logp: ``log π(action|obs)``, ``(N,)``.
        value_r: Reward-critic values, ``(N,)``.
        value_c: Cost-critic values, ``(N,)``.
    """

    obs: FloatArray
    action: FloatArray
    mean: FloatArray
    log_std: FloatArray
    logp: FloatArray
    value_r: FloatArray
    value_c: FloatArray

    def log_prob(self, action: FloatArray) -> FloatArray:
        """``log π(action|obs)`` for other actions (the filtered ones), ``(N,)``."""
        return gaussian_log_prob(action, self.mean, self.log_std)


class PPOLagrangian:
    """PPO with a Lagrangian cost constraint ``J_c ≤ d``.

    Args:
        obs_dim: Observation size.
        act_dim: Action size (policy space; callers map it to control units).
        config: Hyper-parameters.
        seed: Seeds the network initialisation and the agent's sampling generator.
    """

    def __init__(self, obs_dim: int, act_dim: int, config: PPOLagConfig | None = None, *, seed: int = 0) -> None:
        if obs_dim < 1 or act_dim < 1:
            raise InvalidInputError(f"PPOLagrangian: obs_dim and act_dim must be ≥ 1, got {obs_dim}, {act_dim}")
        self.config = cfg = config or PPOLagConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.dtype = torch.float32 if cfg.float32 else torch.float64
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.policy = GaussianPolicy(obs_dim, act_dim, cfg.hidden, cfg.init_log_std).to(self.dtype)
            self.critic_r = Critic(obs_dim, cfg.hidden, out_gain=cfg.critic_init_gain).to(self.dtype)
            self.critic_c = Critic(obs_dim, cfg.hidden, out_gain=cfg.critic_init_gain).to(self.dtype)
        self.policy_opt = torch.optim.Adam(self.policy.parameters(), lr=cfg.policy_lr)
        self.critic_opt = torch.optim.Adam([*self.critic_r.parameters(), *self.critic_c.parameters()], lr=cfg.critic_lr)
        self.obs_rms = RunningMeanStd(obs_dim)
        self.reward_scaler = ReturnScaler(cfg.gamma)
        self.cost_scaler = ReturnScaler(cfg.cost_gamma)
        self.multiplier = LagrangeMultiplier(cfg.lagrange)
        self.rng = np.random.default_rng(seed)
        self.updates = 0
        self._params = [*self.policy.parameters(), *self.critic_r.parameters(), *self.critic_c.parameters()]

    # -- acting -------------------------------------------------------------------------------
    def normalise(self, obs: FloatArray, *, update: bool = False) -> FloatArray:
        """Normalise raw observations ``(N, obs_dim)``; ``update`` merges them into the statistics first."""
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != self.obs_dim:
            raise InvalidInputError(f"PPOLagrangian: obs must be (N, {self.obs_dim}), got {o.shape}")
        if not np.all(np.isfinite(o)):
            raise InvalidInputError("PPOLagrangian: non-finite observation")
        if not self.config.normalise_obs:
            return o
        if update:
            self.obs_rms.update(o)
        return self.obs_rms.normalise(o)

    @torch.no_grad()
    def act(self, obs: FloatArray, *, deterministic: bool = False, update_stats: bool = True) -> Action:
        """Sample actions for a batch of raw observations (``deterministic``: the mean)."""
        z = self.normalise(obs, update=update_stats and not deterministic)
        t = self._tensor(z)
        mean = self.policy.mean(t).numpy().astype(np.float64)
        log_std = self.policy.log_std.detach().numpy().astype(np.float64)
        if deterministic:
            a = mean.copy()
        else:
            a = mean + np.exp(log_std) * self.rng.standard_normal(mean.shape)
        return Action(
            obs=z,
            action=a,
            mean=mean,
            log_std=log_std,
            logp=gaussian_log_prob(a, mean, log_std),
            value_r=self.critic_r(t).numpy().astype(np.float64),
            value_c=self.critic_c(t).numpy().astype(np.float64),
        )

    def _tensor(self, x: FloatArray) -> torch.Tensor:
        return torch.from_numpy(np.asarray(x, dtype=np.float32 if self.config.float32 else np.float64))

    @torch.no_grad()
    def values(self, obs: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(V_r, V_c)`` of raw observations, without touching the statistics (for bootstrapping)."""
        t = self._tensor(self.normalise(obs))
        return self.critic_r(t).numpy().astype(np.float64), self.critic_c(t).numpy().astype(np.float64)

    def scale(self, reward: FloatArray, cost: FloatArray, done: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Reward and cost as the critics learn them (:class:`ReturnScaler`; unchanged with ``scale_rewards`` off).

        Call once per vector step, in order: the scalers track each env's discounted return.
        """
        if not self.config.scale_rewards:
            return np.asarray(reward, dtype=np.float64), np.asarray(cost, dtype=np.float64)
        return self.reward_scaler(reward, done), self.cost_scaler(cost, done)

    # -- learning -----------------------------------------------------------------------------
    def update(self, batch: RolloutBatch, episode_cost: float) -> dict[str, float]:
        """Step the multiplier with the epoch's mean episode cost, then run the PPO passes.

        Returns:
            Diagnostics: ``multiplier``, ``policy_loss``, ``value_loss_r``, ``value_loss_c``,
            ``approx_kl``, ``passes`` (completed passes before the KL stop), ``entropy``.
        """
        cfg = self.config
        lam = self.multiplier.update(episode_cost)
        adv = lagrangian_advantage(
            batch.adv_r,
            batch.adv_c,
            lam,
            separate=cfg.separate_advantages,
            standardise_cost=cfg.standardise_cost_advantage,
        )
        obs, act = self._tensor(batch.obs), self._tensor(batch.act)
        logp_old, adv_t = self._tensor(batch.logp), self._tensor(adv)
        ret_r, ret_c = self._tensor(batch.ret_r), self._tensor(batch.ret_c)
        n = len(batch)
        mb = min(cfg.minibatch_size, n)
        stats = {"policy_loss": 0.0, "value_loss_r": 0.0, "value_loss_c": 0.0, "approx_kl": 0.0}
        step = self._fused_step if cfg.fused_update else self._separate_steps
        passes = 0
        for _ in range(cfg.update_epochs):
            with torch.no_grad():
                kl = approx_kl(self._log_prob(obs, act), logp_old)
            if kl > cfg.target_kl:
                break
            order = self.rng.permutation(n)
            for start in range(0, n - mb + 1, mb):
                idx = torch.from_numpy(order[start : start + mb])
                losses = step(obs[idx], act[idx], logp_old[idx], adv_t[idx], ret_r[idx], ret_c[idx])
                stats["policy_loss"], stats["value_loss_r"], stats["value_loss_c"] = losses
            passes += 1
        with torch.no_grad():
            stats["approx_kl"] = approx_kl(self._log_prob(obs, act), logp_old)
            stats["entropy"] = float(gaussian_entropy_t(self.policy.log_std))
        self.updates += 1
        return {**stats, "multiplier": lam, "passes": float(passes)}

    def _log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        return gaussian_log_prob_t(act, self.policy.mean(obs), self.policy.log_std)

    def _fused_step(
        self, obs: torch.Tensor, act: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor,
        ret_r: torch.Tensor, ret_c: torch.Tensor,
    ) -> tuple[float, float, float]:  # fmt: skip
        """One minibatch: one backward of the combined loss, one clip over all parameters, both Adams step."""
        cfg = self.config
        loss_pi = clipped_surrogate_loss(self._log_prob(obs, act), logp_old, adv, cfg.clip)
        if cfg.entropy_coef > 0:
            loss_pi = loss_pi - cfg.entropy_coef * gaussian_entropy_t(self.policy.log_std)
        loss_vr = value_loss(self.critic_r(obs), ret_r)
        loss_vc = value_loss(self.critic_c(obs), ret_c)
        self.policy_opt.zero_grad()
        self.critic_opt.zero_grad()
        (loss_pi + cfg.value_coef * (loss_vr + loss_vc)).backward()
        torch.nn.utils.clip_grad_norm_(self._params, cfg.max_grad_norm)
        self.policy_opt.step()
        self.critic_opt.step()
        return float(loss_pi.detach()), float(loss_vr.detach()), float(loss_vc.detach())

    def _separate_steps(
        self, obs: torch.Tensor, act: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor,
        ret_r: torch.Tensor, ret_c: torch.Tensor,
    ) -> tuple[float, float, float]:  # fmt: skip
        """One minibatch the original way (kept for the ablation and the perf comparison).

        A ``torch.distributions`` object, a policy step, then a separate critic step.
        """
        cfg = self.config
        dist = self.policy.distribution(obs)
        loss_pi = clipped_surrogate_loss(dist.log_prob(act).sum(-1), logp_old, adv, cfg.clip)
        if cfg.entropy_coef > 0:
            loss_pi = loss_pi - cfg.entropy_coef * dist.entropy().sum(-1).mean()
        self.policy_opt.zero_grad()
        loss_pi.backward()
        torch.nn.utils.clip_grad_norm_(self.policy.parameters(), cfg.max_grad_norm)
        self.policy_opt.step()
        loss_vr = value_loss(self.critic_r(obs), ret_r)
        loss_vc = value_loss(self.critic_c(obs), ret_c)
        self.critic_opt.zero_grad()
        (loss_vr + loss_vc).backward()
        torch.nn.utils.clip_grad_norm_([*self.critic_r.parameters(), *self.critic_c.parameters()], cfg.max_grad_norm)
        self.critic_opt.step()
        return float(loss_pi.detach()), float(loss_vr.detach()), float(loss_vc.detach())

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly: weights, optimisers, statistics, λ, generator."""
        return copy.deepcopy(
            {
                "policy": self.policy.state_dict(),
                "critic_r": self.critic_r.state_dict(),
                "critic_c": self.critic_c.state_dict(),
                "policy_opt": self.policy_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(),
                "obs_rms": self.obs_rms.state_dict(),
                "reward_scaler": self.reward_scaler.state_dict(),
                "cost_scaler": self.cost_scaler.state_dict(),
                "multiplier": self.multiplier.state_dict(),
                "rng": self.rng.bit_generator.state,
                "updates": self.updates,
            }
        )

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.policy.load_state_dict(state["policy"])
        self.critic_r.load_state_dict(state["critic_r"])
        self.critic_c.load_state_dict(state["critic_c"])
        self.policy_opt.load_state_dict(state["policy_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.obs_rms.load_state_dict(state["obs_rms"])
        for name, scaler in (("reward_scaler", self.reward_scaler), ("cost_scaler", self.cost_scaler)):
            if name in state:  # checkpoints from before reward scaling have none (fresh statistics)
                scaler.load_state_dict(state[name])
        self.multiplier.load_state_dict(state["multiplier"])
        self.rng.bit_generator.state = state["rng"]
        self.updates = int(state["updates"])
