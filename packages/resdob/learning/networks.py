"""Small networks and the running observation normaliser used by PPO-Lagrangian."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from resdob.core import FloatArray, InvalidInputError


def mlp(in_dim: int, hidden: tuple[int, ...], out_dim: int, *, out_gain: float = 1.0) -> nn.Sequential:
    """A tanh MLP with orthogonal initialisation (the PPO convention)."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        lin = nn.Linear(last, width)
        nn.init.orthogonal_(lin.weight, gain=float(np.sqrt(2.0)))
        nn.init.zeros_(lin.bias)
        layers += [lin, nn.Tanh()]
        last = width
    head = nn.Linear(last, out_dim)
    nn.init.orthogonal_(head.weight, gain=out_gain)
    nn.init.zeros_(head.bias)
    layers.append(head)
    return nn.Sequential(*layers)


class GaussianPolicy(nn.Module):
    """``π(a|s) = N(μ_θ(s), diag(σ²))`` with a state-independent learnt ``log σ``."""

    def __init__(self, obs_dim: int, act_dim: int, hidden: tuple[int, ...], init_log_std: float) -> None:
        super().__init__()
        self.mean = mlp(obs_dim, hidden, act_dim, out_gain=0.01)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def distribution(self, obs: torch.Tensor) -> torch.distributions.Normal:
        """The action distribution at ``obs`` (batch first)."""
        return torch.distributions.Normal(self.mean(obs), torch.exp(self.log_std))

    def log_prob(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """``log π(act|obs)``, summed over action dimensions."""
        return self.distribution(obs).log_prob(act).sum(-1)


class Critic(nn.Module):
    """A state-value function ``V(s)`` (one for reward, one for cost)."""

    def __init__(self, obs_dim: int, hidden: tuple[int, ...]) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Values, shape ``(B,)``."""
        return self.net(obs).squeeze(-1)


class RunningMeanStd:
    """Running mean/variance of observations (parallel merge), for normalisation.

    Statistics are frozen during an update; they change only when
    :meth:`update` is called with freshly observed observations.
    """

    def __init__(self, dim: int, *, clip: float = 10.0, eps: float = 1e-8) -> None:
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)
        self.count = eps
        self.clip = clip
        self.eps = eps

    def update(self, batch: FloatArray) -> None:
        """Merge a batch ``(B, dim)`` into the statistics."""
        b = np.asarray(batch, dtype=np.float64)
        if b.ndim != 2 or b.shape[1] != self.mean.shape[0]:
            raise InvalidInputError(f"RunningMeanStd: batch must be (B, {self.mean.shape[0]}), got {b.shape}")
        if not np.all(np.isfinite(b)):
            raise InvalidInputError("RunningMeanStd: non-finite observation")
        b_mean, b_var, n = b.mean(axis=0), b.var(axis=0), b.shape[0]
        delta = b_mean - self.mean
        total = self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        self.var = m2 / total
        self.count = total

    def normalise(self, obs: FloatArray) -> FloatArray:
        """``clip((obs − μ)/σ, ±clip)``."""
        z = (np.asarray(obs, dtype=np.float64) - self.mean) / np.sqrt(self.var + self.eps)
        return np.clip(z, -self.clip, self.clip)

    def state_dict(self) -> dict[str, Any]:
        """Checkpointable state."""
        return {"mean": self.mean.copy(), "var": self.var.copy(), "count": self.count}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.mean = np.asarray(state["mean"], dtype=np.float64).copy()
        self.var = np.asarray(state["var"], dtype=np.float64).copy()
        self.count = float(state["count"])
