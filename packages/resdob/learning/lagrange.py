"""The Lagrange multiplier of PPO-Lagrangian, as a small injectable object.

Three update rules, each a pure function here:

- ``gradient``: projected gradient ascent on the raw cost excess (the original rule).
  Its step grows with the excess, so one bad epoch can throw ``λ`` far up.
- ``adam``: OmniSafe's rule: ``λ`` is a parameter minimising ``−λ·(J_c − d)`` with Adam,
  then projected to ``[0, upper]``. Adam's step is about ``lr`` whatever the size of the
  excess, so ``λ`` moves steadily and can start small (OmniSafe's ``λ₀ = 0.001``).
- ``pid``: the PID Lagrangian of Stooke, Achiam & Abbeel (2020), as OmniSafe implements
  it: an integral of the excess plus a proportional term (on an EMA of the excess) and a
  derivative term (on the rise of an EMA of the cost over ``pid_d_delay`` updates), which
  damps the overshoot and oscillation of the integral alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from resdob.core import InvalidInputError, option

ADAM_BETAS = (0.9, 0.999)
ADAM_EPS = 1e-8
"""``torch.optim.Adam``'s defaults, which OmniSafe's multiplier uses."""


def _finite(name: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise InvalidInputError(f"{name}: non-finite input {values}")


def lagrange_step(multiplier: float, episode_cost: float, cost_limit: float, lr: float, upper: float) -> float:
    """One projected gradient-ascent step on ``λ``: ``clip(λ + lr·(J_c − d), 0, upper)``.

    The multiplier grows while the episode cost ``J_c`` exceeds the limit ``d``
    and shrinks (never below 0) once it is under.
    """
    if not (math.isfinite(episode_cost) and math.isfinite(multiplier)):
        raise InvalidInputError(f"lagrange_step: non-finite input (λ={multiplier}, J_c={episode_cost})")
    return min(max(multiplier + lr * (episode_cost - cost_limit), 0.0), upper)


@dataclass(frozen=True)
class AdamState:
    """Adam's moments of the multiplier: first ``m``, second ``v``, steps taken ``t``."""

    m: float = 0.0
    v: float = 0.0
    t: int = 0


def adam_lagrange_step(
    multiplier: float, state: AdamState, episode_cost: float, cost_limit: float, lr: float, upper: float
) -> tuple[float, AdamState]:
    """One Adam step on the loss ``−λ·(J_c − d)``, then ``λ`` projected to ``[0, upper]`` (OmniSafe).

    The loss's gradient is ``g = −(J_c − d)``; with ``torch.optim.Adam``'s defaults
    (β = 0.9, 0.999, ε = 1e-8) the step is ``λ − lr·m̂/(√v̂ + ε)``.
    """
    _finite("adam_lagrange_step", multiplier, episode_cost, state.m, state.v)
    g = -(episode_cost - cost_limit)
    b1, b2 = ADAM_BETAS
    t = state.t + 1
    m = b1 * state.m + (1.0 - b1) * g
    v = b2 * state.v + (1.0 - b2) * g * g
    m_hat, v_hat = m / (1.0 - b1**t), v / (1.0 - b2**t)
    lam = multiplier - lr * m_hat / (math.sqrt(v_hat) + ADAM_EPS)
    return min(max(lam, 0.0), upper), AdamState(m, v, t)


@dataclass(frozen=True)
class PIDState:
    """The PID Lagrangian's memory.

    Attributes:
        integral: ``I``, the clipped running sum of ``ki·(J_c − d)``.
        delta_p: EMA of the excess ``J_c − d`` (the proportional term's input).
        cost_d: EMA of the cost (the derivative term's input).
        history: ``cost_d`` of the last ``pid_d_delay`` updates, oldest first.
    """

    integral: float = 0.0
    delta_p: float = 0.0
    cost_d: float = 0.0
    history: tuple[float, ...] = (0.0,)


def pid_lagrange_step(state: PIDState, episode_cost: float, config: LagrangeConfig) -> tuple[float, PIDState]:
    """One PID-Lagrangian update (Stooke et al. 2020; OmniSafe's ``PIDLagrangian.pid_update``).

    ``λ = max(0, kp·EMA(J_c − d) + I + kd·max(0, EMA(J_c) − EMA(J_c) delay updates ago))``
    with ``I ← max(0, I + ki·(J_c − d))``, capped at ``upper``.
    """
    _finite("pid_lagrange_step", episode_cost, state.integral, state.delta_p, state.cost_d)
    c = config
    delta = episode_cost - c.cost_limit
    integral = max(0.0, state.integral + delta * c.pid_ki)
    a = c.pid_ema
    delta_p = a * state.delta_p + (1.0 - a) * delta
    cost_d = a * state.cost_d + (1.0 - a) * episode_cost
    d_term = max(0.0, cost_d - state.history[0])
    lam = min(max(0.0, c.pid_kp * delta_p + integral + c.pid_kd * d_term), c.upper)
    history = (*state.history, cost_d)[-c.pid_d_delay :]
    return lam, PIDState(integral, delta_p, cost_d, history)


@dataclass(frozen=True)
class LagrangeConfig:
    """How the cost constraint ``J_c ≤ d`` is enforced."""

    cost_limit: float = option(25.0, help="allowed cost per episode d (the paper: 25 per episode)")
    method: Literal["gradient", "adam", "pid"] = option(
        "pid",
        help="multiplier update: 'pid' (PID Lagrangian; chosen by the ablation in docs/LEARNING.md), "
        "'adam' (OmniSafe's PPOLag), 'gradient' (plain ascent)",
    )
    init: float = option(0.001, help="initial multiplier λ₀ (≥ 0; OmniSafe: 0.001); 'pid' sets λ from its terms")
    lr: float = option(0.035, help="multiplier learning rate per update ('gradient': per unit of cost excess)")
    upper: float = option(100.0, help="largest multiplier allowed (keeps the penalty bounded)")
    pid_kp: float = option(0.1, help="PID Lagrangian: proportional gain")
    pid_ki: float = option(0.01, help="PID Lagrangian: integral gain")
    pid_kd: float = option(0.01, help="PID Lagrangian: derivative gain")
    pid_ema: float = option(0.95, help="PID Lagrangian: EMA factor of the excess and of the cost")
    pid_d_delay: int = option(10, help="PID Lagrangian: updates between the costs the derivative compares")
    fixed: bool = option(
        False,
        help="hold λ at init (with init 0: cost is ignored, as in the paper's simulator pre-training of the car)",
    )

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cost_limit) and self.cost_limit >= 0):
            raise InvalidInputError(f"LagrangeConfig: cost_limit must be finite and ≥ 0, got {self.cost_limit}")
        if self.method not in ("gradient", "adam", "pid"):
            raise InvalidInputError(f"LagrangeConfig: method must be gradient, adam or pid, got {self.method!r}")
        if not (0 <= self.init <= self.upper and math.isfinite(self.upper)):
            raise InvalidInputError(f"LagrangeConfig: need 0 ≤ init ≤ upper < inf, got {self.init}, {self.upper}")
        if not (math.isfinite(self.lr) and self.lr > 0):
            raise InvalidInputError(f"LagrangeConfig: lr must be finite and > 0, got {self.lr}")
        gains = (self.pid_kp, self.pid_ki, self.pid_kd)
        if not all(math.isfinite(k) and k >= 0 for k in gains) or not 0 <= self.pid_ema < 1 or self.pid_d_delay < 1:
            raise InvalidInputError("LagrangeConfig: PID gains must be ≥ 0, pid_ema in [0, 1), pid_d_delay ≥ 1")


@dataclass
class _Memory:
    adam: AdamState = field(default_factory=AdamState)
    pid: PIDState = field(default_factory=PIDState)


class LagrangeMultiplier:
    """Holds ``λ`` and updates it from the measured episode cost with the configured rule.

    ``config`` may be replaced between updates (the car turns the multiplier on after
    pre-training held it fixed); the rule's memory carries over.
    """

    def __init__(self, config: LagrangeConfig | None = None) -> None:
        self.config = config or LagrangeConfig()
        self.value = float(self.config.init)
        self._mem = _Memory()

    def update(self, episode_cost: float) -> float:
        """Step ``λ`` with the latest mean episode cost; returns the new value."""
        c = self.config
        cost = float(episode_cost)
        if c.fixed:
            if not math.isfinite(cost):
                raise InvalidInputError(f"LagrangeMultiplier: non-finite episode cost {episode_cost}")
            return self.value
        if c.method == "adam":
            self.value, self._mem.adam = adam_lagrange_step(
                self.value, self._mem.adam, cost, c.cost_limit, c.lr, c.upper
            )
        elif c.method == "pid":
            self.value, self._mem.pid = pid_lagrange_step(self._mem.pid, cost, c)
        else:
            self.value = lagrange_step(self.value, cost, c.cost_limit, c.lr, c.upper)
        return self.value

    def state_dict(self) -> dict[str, Any]:
        """Checkpointable state (plain floats)."""
        a, p = self._mem.adam, self._mem.pid
        return {
            "value": self.value,
            "adam": {"m": a.m, "v": a.v, "t": a.t},
            "pid": {"integral": p.integral, "delta_p": p.delta_p, "cost_d": p.cost_d, "history": list(p.history)},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore from :meth:`state_dict` (a checkpoint from before the Adam and PID rules has only ``value``)."""
        self.value = float(state["value"])
        a, p = state.get("adam"), state.get("pid")
        self._mem = _Memory(
            adam=AdamState() if a is None else AdamState(float(a["m"]), float(a["v"]), int(a["t"])),
            pid=PIDState()
            if p is None
            else PIDState(
                float(p["integral"]), float(p["delta_p"]), float(p["cost_d"]), tuple(float(h) for h in p["history"])
            ),
        )
