"""Pure pieces of PPO-Lagrangian: GAE, the clipped surrogate, the penalised advantage.

Every function here is stateless and side-effect free so it can be checked
against hand-computed values; the agent in :mod:`resdob.learning.agent` only
wires them together.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from resdob.core import FloatArray, InvalidInputError


def gae(
    rewards: FloatArray,
    values: FloatArray,
    next_values: FloatArray,
    terminated: FloatArray,
    episode_end: FloatArray,
    *,
    gamma: float,
    lam: float,
) -> tuple[FloatArray, FloatArray]:
    """Generalised advantage estimation over a ``(T, N)`` rollout (time first).

    ``next_values[t]`` is the value of the state reached after step ``t``: the
    next row of ``values`` inside an episode, ``V(final obs)`` where an episode
    was truncated (time limit, end of the rollout), anything where it
    terminated (masked out). The recursion is cut wherever ``episode_end``.

    Args:
        rewards: Per-step reward (or cost), ``(T, N)``.
        values: ``V(s_t)``, ``(T, N)``.
        next_values: ``V(s_{t+1})`` as above, ``(T, N)``.
        terminated: 1 where the episode ended in a terminal state (no bootstrap).
        episode_end: 1 where an episode ended at ``t`` (terminated or truncated).
        gamma: Discount.
        lam: GAE λ.

    Returns:
        ``(advantages, returns)``, both ``(T, N)``; ``returns = advantages + values``.
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    nv = np.asarray(next_values, dtype=np.float64)
    term = np.asarray(terminated, dtype=np.float64)
    end = np.asarray(episode_end, dtype=np.float64)
    if r.ndim == 1:
        r, v, nv, term, end = (a[:, None] for a in (r, v, nv, term, end))
    if not (r.shape == v.shape == nv.shape == term.shape == end.shape) or r.ndim != 2:
        raise InvalidInputError(f"gae: all inputs must share shape (T, N), got {[a.shape for a in (r, v, nv)]}")
    if not (0.0 <= gamma <= 1.0 and 0.0 <= lam <= 1.0):
        raise InvalidInputError(f"gae: gamma and lam must lie in [0, 1], got {gamma}, {lam}")
    delta = r + gamma * (1.0 - term) * nv - v
    adv = np.zeros_like(r)
    running = np.zeros(r.shape[1])
    for t in range(r.shape[0] - 1, -1, -1):
        running = delta[t] + gamma * lam * (1.0 - end[t]) * running
        adv[t] = running
    out_adv, out_ret = adv, adv + v
    if np.ndim(rewards) == 1:
        return out_adv[:, 0], out_ret[:, 0]
    return out_adv, out_ret


def penalised_advantage(adv_r: FloatArray, adv_c: FloatArray, multiplier: float) -> FloatArray:
    """``(A_r − λ·A_c) / (1 + λ)``: the Lagrangian advantage, rescaled to keep step sizes stable."""
    if multiplier < 0 or not np.isfinite(multiplier):
        raise InvalidInputError(f"penalised_advantage: multiplier must be finite and ≥ 0, got {multiplier}")
    return (np.asarray(adv_r) - multiplier * np.asarray(adv_c)) / (1.0 + multiplier)


def lagrangian_advantage(
    adv_r: FloatArray, adv_c: FloatArray, multiplier: float, *, separate: bool, standardise_cost: bool = False
) -> FloatArray:
    """The advantage the policy is trained on.

    ``separate`` (OmniSafe's PPOLag): ``A_r`` standardised and ``A_c`` centred first, so
    the reward and cost terms enter on their own scales whatever the reward's units, then
    ``(Â_r − λ·Â_c)/(1 + λ)``, not normalised again (that would undo ``λ``'s weighting).
    ``standardise_cost`` also divides ``A_c`` by its std: the cost term's weight is then
    ``λ/(1 + λ)`` whatever the cost critic's scale, instead of needing a λ of tens to
    outweigh a standardised ``A_r`` when ``A_c`` is small. Otherwise the original rule:
    ``(A_r − λ·A_c)/(1 + λ)``, standardised once.
    """
    if not separate:
        return normalise(penalised_advantage(adv_r, adv_c, multiplier))
    a_c = np.asarray(adv_c, dtype=np.float64)
    a_c = normalise(a_c) if standardise_cost else a_c - a_c.mean()
    return penalised_advantage(normalise(adv_r), a_c, multiplier)


def normalise(x: FloatArray, eps: float = 1e-8) -> FloatArray:
    """Zero-mean, unit-std copy of ``x`` (a constant array maps to zeros)."""
    x = np.asarray(x, dtype=np.float64)
    return (x - x.mean()) / (x.std() + eps)


def clipped_surrogate_loss(
    logp: torch.Tensor, logp_old: torch.Tensor, advantages: torch.Tensor, clip: float
) -> torch.Tensor:
    """PPO's clipped objective, negated as a loss: ``−mean(min(ρA, clip(ρ, 1±ε)A))``."""
    ratio = torch.exp(logp - logp_old)
    unclipped = ratio * advantages
    clipped = torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * advantages
    return -torch.minimum(unclipped, clipped).mean()


def value_loss(values: torch.Tensor, returns: torch.Tensor) -> torch.Tensor:
    """Mean squared error of a critic against its GAE returns."""
    return ((values - returns) ** 2).mean()


def gaussian_log_prob(action: FloatArray, mean: FloatArray, log_std: FloatArray) -> FloatArray:
    """Log-density of a diagonal Gaussian, summed over the last axis (numpy).

    Used at collection time to score the *filtered* action under the policy
    that produced the nominal one.
    """
    a, mu, ls = (np.asarray(z, dtype=np.float64) for z in (action, mean, log_std))
    z = (a - mu) / np.exp(ls)
    return np.asarray(np.sum(-0.5 * z**2 - ls - 0.5 * np.log(2.0 * np.pi), axis=-1), dtype=np.float64)


def gaussian_log_prob_t(action: torch.Tensor, mean: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """:func:`gaussian_log_prob` in torch (differentiable), without a ``torch.distributions`` object."""
    z = (action - mean) * torch.exp(-log_std)
    return (-0.5 * z**2 - log_std - 0.5 * math.log(2.0 * math.pi)).sum(-1)


def gaussian_entropy_t(log_std: torch.Tensor) -> torch.Tensor:
    """Entropy of a diagonal Gaussian, ``Σ (log σ + ½ log 2πe)``."""
    return (log_std + 0.5 * math.log(2.0 * math.pi * math.e)).sum()


def approx_kl(logp: torch.Tensor, logp_old: torch.Tensor) -> float:
    """The low-variance KL estimator ``mean((ρ − 1) − log ρ)`` used for early stopping."""
    log_ratio = logp - logp_old
    return float(((torch.exp(log_ratio) - 1.0) - log_ratio).mean())
