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
    """A state-value function ``V(s)`` (one for reward, one for cost).

    ``out_gain`` scales the head's initial weights: a small gain starts every value
    near 0, so early value targets of small per-step rewards are not swamped by the
    head's initial noise.
    """

    def __init__(self, obs_dim: int, hidden: tuple[int, ...], *, out_gain: float = 1.0) -> None:
        super().__init__()
        self.net = mlp(obs_dim, hidden, 1, out_gain=out_gain)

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


class ReturnScaler:
    """Divides per-step rewards by the running std of their discounted return (gymnasium's ``NormalizeReward``).

    Each env keeps its discounted return ``G ← γ·G + r`` (restarted when its episode
    ends); the running variance of ``G`` sets the scale, so the critic's targets are
    of order 1 whatever the reward's units. The mean is not removed (that would
    change which policy is optimal). Sized to the number of envs on first use.
    """

    def __init__(self, gamma: float, *, eps: float = 1e-8) -> None:
        self.gamma = gamma
        self.rms = RunningMeanStd(1, eps=eps)
        self.ret: FloatArray | None = None

    def __call__(self, reward: FloatArray, done: FloatArray) -> FloatArray:
        """Scaled ``reward (N,)``; ``done (N,)`` marks the envs whose episode ended at this step."""
        r = np.asarray(reward, dtype=np.float64)
        if self.ret is None or self.ret.shape != r.shape:
            self.ret = np.zeros_like(r)
        self.ret = self.gamma * self.ret + r
        self.rms.update(self.ret[:, None])
        out = r / np.sqrt(self.rms.var[0] + self.rms.eps)
        self.ret[np.asarray(done, dtype=bool)] = 0.0
        return np.asarray(out, dtype=np.float64)

    @property
    def scale(self) -> float:
        """The current divisor."""
        return float(np.sqrt(self.rms.var[0] + self.rms.eps))

    def state_dict(self) -> dict[str, Any]:
        """Checkpointable state."""
        return {"rms": self.rms.state_dict(), "ret": None if self.ret is None else self.ret.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        self.rms.load_state_dict(state["rms"])
        self.ret = None if state["ret"] is None else np.asarray(state["ret"], dtype=np.float64).copy()
