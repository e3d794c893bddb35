"""Online residual model learning (the paper's residual-learning equations).

A feed-forward network maps the state to ``Δf(x)`` (n) and ``Δg(x)`` (n×m) so
that ``ẋ ≈ f̂(x) + ĝ(x)u + Δf(x) + Δg(x)u``. Its target is the observed state
derivative from consecutive states (angles differenced on the circle) minus
the nominal model, and it is fitted by one gradient step per
:meth:`MLPResidual.update` — the paper's rule ``θ ← θ − γ ∂L/∂θ`` — on the new
transitions plus a sample of a small replay window.

Training runs in torch; inference (what the safety filter calls every step)
runs on a numpy copy of the weights, refreshed after each update, so a filter
call costs a few small matrix products and no autograd machinery.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from resdob.core import (
    ControlAffineModel,
    FloatArray,
    InvalidInputError,
    TransitionBatch,
    as_state,
    option,
)


def wrap_angle(a: FloatArray) -> FloatArray:
    """Wrap angles to ``(−π, π]``."""
    w = np.mod(np.asarray(a, dtype=np.float64) + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def observed_derivative(
    x: FloatArray, x_next: FloatArray, dt_s: FloatArray, angle_indices: tuple[int, ...]
) -> FloatArray:
    """``(x_next − x)/dt`` with angle entries differenced on the circle (batch ``(B, n)``)."""
    dx = np.asarray(x_next, dtype=np.float64) - np.asarray(x, dtype=np.float64)
    if angle_indices:
        idx = list(angle_indices)
        dx[:, idx] = wrap_angle(dx[:, idx])
    return np.asarray(dx / np.asarray(dt_s, dtype=np.float64)[:, None], dtype=np.float64)


def residual_target(model: ControlAffineModel, batch: TransitionBatch) -> FloatArray:
    """The label of residual learning: observed ``ẋ`` minus the nominal ``f̂(x) + ĝ(x)u``, ``(B, n)``."""
    x, u = np.asarray(batch.x, dtype=np.float64), np.asarray(batch.u, dtype=np.float64)
    nominal = model.f(x) + np.einsum("bij,bj->bi", model.g(x), u)
    xdot = observed_derivative(x, np.asarray(batch.x_next), np.asarray(batch.dt_s), tuple(model.angle_indices))
    return np.asarray(xdot - nominal, dtype=np.float64)


@dataclass(frozen=True)
class ResidualConfig:
    """Settings of the online residual model."""

    hidden: tuple[int, ...] = option((32, 32), help="hidden layer widths of the residual network")
    lr: float = option(1e-3, help="learning rate γ of the update rule")
    optimizer: Literal["adam", "sgd"] = option("adam", help="gradient rule: plain SGD (the paper's) or Adam")
    backend: Literal["numpy", "torch"] = option(
        "numpy", help="who computes each update: hand-written numpy backprop (fast) or torch autograd (reference)"
    )
    window: int = option(4096, help="replay window: most recent transitions kept for resampling")
    batch_size: int = option(128, help="rows per update: the new transitions plus a sample of the window")
    rows: tuple[int, ...] = option((), help="state rows that carry model error and are learnt (empty: all)")
    inputs: tuple[int, ...] = option((), help="state entries fed to the network (empty: all)")
    learn_g: bool = option(True, help="learn Δg as well as Δf")
    max_target: float = option(100.0, help="drop transitions whose target exceeds this (resets, teleports)")
    grad_clip: float = option(10.0, help="gradient-norm clip per update")
    seed: int = option(0, help="seed of the initial weights and of window sampling")

    def __post_init__(self) -> None:
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise InvalidInputError(f"ResidualConfig: hidden widths must be ≥ 1, got {self.hidden}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise InvalidInputError(f"ResidualConfig: lr must be finite and > 0, got {self.lr}")
        if self.window < 1 or self.batch_size < 1:
            raise InvalidInputError("ResidualConfig: window and batch_size must be ≥ 1")
        if any(r < 0 for r in self.rows) or len(set(self.rows)) != len(self.rows):
            raise InvalidInputError(f"ResidualConfig: rows must be distinct indices ≥ 0, got {self.rows}")
        if any(i < 0 for i in self.inputs) or len(set(self.inputs)) != len(self.inputs):
            raise InvalidInputError(f"ResidualConfig: inputs must be distinct indices ≥ 0, got {self.inputs}")
        if not (self.max_target > 0 and self.grad_clip > 0):
            raise InvalidInputError("ResidualConfig: max_target and grad_clip must be > 0")


class _Net(nn.Module):
    def __init__(self, in_dim: int, hidden: tuple[int, ...], out_dim: int) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        last = in_dim
        for w in hidden:
            layers += [nn.Linear(last, w), nn.Tanh()]
            last = w
        head = nn.Linear(last, out_dim)
        nn.init.zeros_(head.weight)  # start from "no residual": the nominal model
        nn.init.zeros_(head.bias)
        layers.append(head)
        self.seq = nn.Sequential(*layers)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        return self.seq(z)


class MLPResidual:
    """A :class:`resdob.core.ResidualModel` learnt online with an MLP.

    Inputs are the chosen state entries, with angles replaced by ``(sin, cos)``.
    Outputs are ``Δf`` and ``Δg`` on the learnt rows; the other rows are zero.

    Args:
        model: The nominal model ``f̂, ĝ`` (also gives dimensions and angle indices).
        config: Settings.
    """

    def __init__(self, model: ControlAffineModel, config: ResidualConfig | None = None) -> None:
        self.model = model
        self.config = cfg = config or ResidualConfig()
        n, m = model.state_dim, model.control_dim
        self.n, self.m = n, m
        if any(r >= n for r in cfg.rows) or any(i >= n for i in cfg.inputs):
            raise InvalidInputError(f"MLPResidual: rows/inputs must be < state_dim {n}")
        self.rows = np.asarray(cfg.rows or tuple(range(n)), dtype=np.int64)
        self.inputs = np.asarray(cfg.inputs or tuple(range(n)), dtype=np.int64)
        angles = set(model.angle_indices)
        self._lin = np.asarray([i for i in self.inputs if i not in angles], dtype=np.int64)
        self._ang = np.asarray([i for i in self.inputs if i in angles], dtype=np.int64)
        self.in_dim = len(self._lin) + 2 * len(self._ang)
        k = len(self.rows)
        self.out_dim = k + (k * m if cfg.learn_g else 0)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.net = _Net(self.in_dim, cfg.hidden, self.out_dim).double()
        self.opt: torch.optim.Optimizer | None = None
        if cfg.backend == "torch":
            opt_cls = torch.optim.Adam if cfg.optimizer == "adam" else torch.optim.SGD
            self.opt = opt_cls(self.net.parameters(), lr=cfg.lr)
        lins = [mod for mod in self.net.seq if isinstance(mod, nn.Linear)]
        self._W: list[FloatArray] = [lin.weight.detach().numpy().T.copy() for lin in lins]
        self._b: list[FloatArray] = [lin.bias.detach().numpy().copy() for lin in lins]
        self._adam_m = [np.zeros_like(p) for p in self._params()]
        self._adam_v = [np.zeros_like(p) for p in self._params()]
        self._adam_t = 0
        self.rng = np.random.default_rng(cfg.seed)
        w = cfg.window
        self._wx = np.zeros((w, n))
        self._wu = np.zeros((w, m))
        self._wy = np.zeros((w, n))
        self._count = 0  # transitions ever stored
        self.updates = 0
        self.dropped = 0
        self._refresh()

    # -- features and numpy inference -----------------------------------------------------------
    def _features(self, x: FloatArray) -> FloatArray:
        xa = np.atleast_2d(x)
        th = xa[:, self._ang]
        return np.concatenate([xa[:, self._lin], np.sin(th), np.cos(th)], axis=1)

    def _params(self) -> list[FloatArray]:
        return [p for pair in zip(self._W, self._b) for p in pair]

    def _refresh(self) -> None:
        """Mirror the torch weights into the numpy inference path (torch backend) and drop the cache."""
        if self.config.backend == "torch":
            lins = [mod for mod in self.net.seq if isinstance(mod, nn.Linear)]
            self._W = [lin.weight.detach().numpy().T.copy() for lin in lins]
            self._b = [lin.bias.detach().numpy().copy() for lin in lins]
        self._cache_key: bytes | None = None
        self._cache_val: tuple[FloatArray, FloatArray] = (np.zeros(0), np.zeros(0))

    def _forward_np(self, z: FloatArray) -> FloatArray:
        h = z
        last = len(self._W) - 1
        for i, (w, b) in enumerate(zip(self._W, self._b)):
            h = h @ w + b
            if i < last:
                h = np.tanh(h)
        return h

    def _split(self, out: FloatArray) -> tuple[FloatArray, FloatArray]:
        b, k = out.shape[0], len(self.rows)
        df = np.zeros((b, self.n))
        dg = np.zeros((b, self.n, self.m))
        df[:, self.rows] = out[:, :k]
        if self.config.learn_g:
            dg[:, self.rows, :] = out[:, k:].reshape(b, k, self.m)
        return df, dg

    def predict(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(Δf(x), Δg(x))`` in one forward pass; shapes ``(n,), (n, m)`` or batched."""
        xa = as_state(x, self.n, owner="MLPResidual")
        key = xa.tobytes()
        if key == self._cache_key:
            return self._cache_val
        df, dg = self._split(self._forward_np(self._features(xa)))
        val = (df[0], dg[0]) if xa.ndim == 1 else (df, dg)
        self._cache_key, self._cache_val = key, val
        return val

    def delta_f(self, x: FloatArray) -> FloatArray:
        """Drift residual ``Δf(x)``, ``(n,)`` or ``(N, n)``."""
        return self.predict(x)[0]

    def delta_g(self, x: FloatArray) -> FloatArray:
        """Input-matrix residual ``Δg(x)``, ``(n, m)`` or ``(N, n, m)``."""
        return self.predict(x)[1]

    def jacobians(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(∂Δf/∂x, ∂Δg/∂x)`` analytically: ``(n, n), (n, m, n)`` or batched ``(N, n, n), (N, n, m, n)``."""
        xa = as_state(x, self.n, owner="MLPResidual")
        xb = np.atleast_2d(xa)
        bsz = xb.shape[0]
        z = self._features(xb)
        nl, na = len(self._lin), len(self._ang)
        dz = np.zeros((bsz, self.in_dim, self.n))  # ∂features/∂x
        dz[:, np.arange(nl), self._lin] = 1.0
        th = xb[:, self._ang]
        dz[:, nl + np.arange(na), self._ang] = np.cos(th)
        dz[:, nl + na + np.arange(na), self._ang] = -np.sin(th)
        h, jac = z, dz
        last = len(self._W) - 1
        for i, (w, b) in enumerate(zip(self._W, self._b)):
            h = h @ w + b
            jac = w.T @ jac  # (out, in) @ (B, in, n)
            if i < last:
                h = np.tanh(h)
                jac = (1.0 - h**2)[:, :, None] * jac
        k = len(self.rows)
        jf = np.zeros((bsz, self.n, self.n))
        jg = np.zeros((bsz, self.n, self.m, self.n))
        jf[:, self.rows] = jac[:, :k]
        if self.config.learn_g:
            jg[:, self.rows] = jac[:, k:].reshape(bsz, k, self.m, self.n)
        return (jf[0], jg[0]) if xa.ndim == 1 else (jf, jg)

    def jac_delta_f(self, x: FloatArray) -> FloatArray:
        """``∂Δf/∂x``: ``(n, n)`` for one state, ``(N, n, n)`` for a batch (used by the HOCBF chain)."""
        return self.jacobians(x)[0]

    def jac_delta_g(self, x: FloatArray) -> FloatArray:
        """``∂Δg/∂x``: ``(n, m, n)`` for one state, ``(N, n, m, n)`` for a batch."""
        return self.jacobians(x)[1]

    # -- learning -----------------------------------------------------------------------------
    def _store(self, x: FloatArray, u: FloatArray, y: FloatArray) -> None:
        w = self.config.window
        for i in range(x.shape[0]):
            j = self._count % w
            self._wx[j], self._wu[j], self._wy[j] = x[i], u[i], y[i]
            self._count += 1

    def _loss(self, x: FloatArray, u: FloatArray, y: FloatArray) -> torch.Tensor:
        out = self.net(torch.from_numpy(self._features(x)))
        k = len(self.rows)
        pred = out[:, :k]
        if self.config.learn_g:
            dg = out[:, k:].reshape(-1, k, self.m)
            pred = pred + torch.einsum("bkj,bj->bk", dg, torch.from_numpy(u))
        target = torch.from_numpy(y[:, self.rows])
        return ((pred - target) ** 2).mean()

    def update(self, batch: TransitionBatch) -> float:
        """One gradient step on the new transitions plus a sample of the window; returns the loss.

        Transitions whose target is implausible (``|target| > max_target``, e.g. a
        reset between the two states) are dropped and counted in :attr:`dropped`.
        """
        x = np.asarray(batch.x, dtype=np.float64)
        u = np.asarray(batch.u, dtype=np.float64)
        if x.shape[1] != self.n or u.shape[1] != self.m:
            raise InvalidInputError(f"MLPResidual: batch must be (B, {self.n}) / (B, {self.m})")
        y = residual_target(self.model, batch)
        ok = np.all(np.abs(y) <= self.config.max_target, axis=1)
        self.dropped += int(np.count_nonzero(~ok))
        x, u, y = x[ok], u[ok], y[ok]
        if x.shape[0] == 0:
            return 0.0
        self._store(x, u, y)
        stored = min(self._count, self.config.window)
        extra = self.config.batch_size - x.shape[0]
        if extra > 0 and stored > x.shape[0]:
            idx = self.rng.integers(0, stored, size=min(extra, stored))
            x = np.concatenate([x, self._wx[idx]])
            u = np.concatenate([u, self._wu[idx]])
            y = np.concatenate([y, self._wy[idx]])
        loss = self._step_torch(x, u, y) if self.config.backend == "torch" else self._step_numpy(x, u, y)
        self.updates += 1
        self._refresh()
        return loss

    def _step_torch(self, x: FloatArray, u: FloatArray, y: FloatArray) -> float:
        assert self.opt is not None
        loss = self._loss(x, u, y)
        self.opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), self.config.grad_clip)
        self.opt.step()
        return float(loss.detach())

    def _step_numpy(self, x: FloatArray, u: FloatArray, y: FloatArray) -> float:
        """The same loss, gradient, clipping and optimiser step as the torch path, by hand."""
        cfg = self.config
        z = self._features(x)
        hs = [z]
        last = len(self._W) - 1
        h = z
        for i, (w, b) in enumerate(zip(self._W, self._b)):
            h = h @ w + b
            if i < last:
                h = np.tanh(h)
            hs.append(h)
        out = hs[-1]
        k = len(self.rows)
        pred = out[:, :k]
        if cfg.learn_g:
            dg = out[:, k:].reshape(-1, k, self.m)
            pred = pred + np.einsum("bkj,bj->bk", dg, u)
        err = pred - y[:, self.rows]
        loss = float(np.mean(err**2))
        d_pred = 2.0 * err / err.size
        d_out = (
            d_pred
            if not cfg.learn_g
            else np.concatenate([d_pred, (d_pred[:, :, None] * u[:, None, :]).reshape(len(u), -1)], axis=1)
        )
        grads: list[FloatArray] = []
        delta = d_out
        for i in range(last, -1, -1):
            grads.append(delta.sum(axis=0))  # b_i
            grads.append(hs[i].T @ delta)  # W_i
            if i > 0:
                delta = (delta @ self._W[i].T) * (1.0 - hs[i] ** 2)
        grads.reverse()  # [W_0, b_0, W_1, b_1, ...]
        total = math.sqrt(sum(float(np.sum(g * g)) for g in grads))
        coef = min(cfg.grad_clip / (total + 1e-6), 1.0)
        params = self._params()
        if cfg.optimizer == "sgd":
            for p, g in zip(params, grads):
                p -= cfg.lr * coef * g
            return loss
        beta1, beta2, eps = 0.9, 0.999, 1e-8  # torch.optim.Adam defaults
        self._adam_t += 1
        t = self._adam_t
        bc1, bc2 = 1.0 - beta1**t, 1.0 - beta2**t
        for p, g, mom, var in zip(params, grads, self._adam_m, self._adam_v):
            g = g * coef
            mom *= beta1
            mom += (1.0 - beta1) * g
            var *= beta2
            var += (1.0 - beta2) * g * g
            p -= (cfg.lr / bc1) * mom / (np.sqrt(var) / math.sqrt(bc2) + eps)
        return loss

    def error(self, batch: TransitionBatch) -> float:
        """Mean squared prediction error on ``batch`` (learnt rows), without learning."""
        y = residual_target(self.model, batch)
        df, dg = self._split(self._forward_np(self._features(np.asarray(batch.x))))
        pred = df + np.einsum("bij,bj->bi", dg, np.asarray(batch.u))
        return float(np.mean((pred[:, self.rows] - y[:, self.rows]) ** 2))

    # -- checkpoints --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Weights, optimiser, window and generator: enough to continue exactly."""
        return copy.deepcopy(
            {
                "backend": self.config.backend,
                "net": self.net.state_dict() if self.opt is not None else None,
                "opt": self.opt.state_dict() if self.opt is not None else None,
                "W": [w.copy() for w in self._W],
                "b": [b.copy() for b in self._b],
                "adam_m": [a.copy() for a in self._adam_m],
                "adam_v": [a.copy() for a in self._adam_v],
                "adam_t": self._adam_t,
                "wx": self._wx.copy(),
                "wu": self._wu.copy(),
                "wy": self._wy.copy(),
                "count": self._count,
                "updates": self.updates,
                "dropped": self.dropped,
                "rng": self.rng.bit_generator.state,
            }
        )

    def adopt(self, other: MLPResidual) -> None:
        """Take ``other``'s learnt state by reference (no copies): a cheap, atomic-enough swap.

        For background training: a learner copy is updated off the control thread and
        the live model adopts a snapshot of it between two control steps. ``other``
        must not be used afterwards.
        """
        if other.config != self.config or (other.model is not self.model and other.model != self.model):
            raise InvalidInputError("MLPResidual.adopt: the other residual has a different model or config")
        self.net, self.opt = other.net, other.opt
        self._W, self._b = other._W, other._b
        self._adam_m, self._adam_v, self._adam_t = other._adam_m, other._adam_v, other._adam_t
        self._wx, self._wu, self._wy = other._wx, other._wu, other._wy
        self._count, self.updates, self.dropped = other._count, other.updates, other.dropped
        self.rng = other.rng
        self._refresh()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict`."""
        if state.get("backend") != self.config.backend:
            raise InvalidInputError(
                f"MLPResidual: checkpoint backend {state.get('backend')!r} != {self.config.backend!r}"
            )
        if self.opt is not None:
            self.net.load_state_dict(state["net"])
            self.opt.load_state_dict(state["opt"])
        self._W = [np.asarray(w, dtype=np.float64).copy() for w in state["W"]]
        self._b = [np.asarray(b, dtype=np.float64).copy() for b in state["b"]]
        self._adam_m = [np.asarray(a, dtype=np.float64).copy() for a in state["adam_m"]]
        self._adam_v = [np.asarray(a, dtype=np.float64).copy() for a in state["adam_v"]]
        self._adam_t = int(state["adam_t"])
        self._wx, self._wu, self._wy = (np.asarray(state[k]).copy() for k in ("wx", "wu", "wy"))
        self._count = int(state["count"])
        self.updates = int(state["updates"])
        self.dropped = int(state["dropped"])
        self.rng.bit_generator.state = state["rng"]
        self._refresh()
