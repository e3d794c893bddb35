"""Settings of :class:`resdob.safety.CBFFilter`, one frozen config dataclass."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from resdob.core import InvalidInputError, option
from resdob.safety.circulation import CirculationConfig

__all__ = ["FilterConfig", "SolverName"]

SolverName = Literal["auto", "osqp", "exact"]


@dataclass(frozen=True)
class FilterConfig:
    """Settings of :class:`CBFFilter`; :func:`method_preset` builds the paper's five."""

    use_cbf: bool = option(True, help="Filter at all; False passes the clipped nominal action (PPO-Lag).")
    use_dob: bool = option(True, help="Add the observer's d̂ to the drift and its bound γ to the margin.")
    use_residual: bool = option(True, help="Use f̂+Δf and ĝ+Δg from the residual model.")
    alphas: tuple[float, ...] = option((3.0, 3.0), help="Linear class-K gains α_1…α_m (1/s); the last repeats.")
    weights: tuple[float, ...] = option((), help="Diagonal of P in ½(u−u_RL)ᵀP(u−u_RL); empty = identity.")
    slack_weight: float = option(100.0, help="Linear weight ρ of the shared slack (rows are unit-normalised).")
    position_indices: tuple[int, int] = option((0, 1), help="State indices of the world position (x, y).")
    heading_index: int = option(2, help="State index of the yaw θ (used by the look-ahead point).")
    lookahead: float = option(0.0, help="Barrier at p + l·(cos θ, sin θ), l in m; > 0 gives relative degree 1.")
    relative_degree: int = option(0, help="HOCBF order m; 0 = detect from the model's structure.")
    disturbance_in_chain: bool = option(True, help="d̂ in the drift of every ψ_i (False: only at the last level).")
    gamma_cap: float = option(math.inf, help="γ used when the bound is infinite/faulted; inf = backup action.")
    backup_action: tuple[float, ...] = option((), help="Backup action (clipped to bounds); empty = zero command.")
    exact_tol: float = option(1e-9, help="Feasibility tolerance of the exact solver (weighted control units).")
    active_tol: float = option(1e-6, help="A row is reported active when within this of its bound.")
    osqp_eps: float = option(1e-8, help="OSQP eps_abs = eps_rel.")
    osqp_max_iter: int = option(4000, help="OSQP iteration limit per solve.")
    osqp_polish: bool = option(True, help="OSQP solution polishing.")
    circulation: CirculationConfig | None = option(
        None, help="Deadlock escape of car-like robots: turn or back out the QP's reference (None: off)."
    )
    fast_path: bool = option(
        True, help="Single-env filter() takes the fused float path when exact (False: always the reference path)."
    )

    def __post_init__(self) -> None:
        if not self.alphas or not all(math.isfinite(a) and a > 0 for a in self.alphas):
            raise InvalidInputError(f"FilterConfig: alphas must be finite and > 0, got {self.alphas}")
        if not all(math.isfinite(w) and w > 0 for w in self.weights):
            raise InvalidInputError(f"FilterConfig: weights must be finite and > 0, got {self.weights}")
        if not (math.isfinite(self.slack_weight) and self.slack_weight > 0):
            raise InvalidInputError("FilterConfig: slack_weight must be finite and > 0")
        if len(self.position_indices) != 2 or len(set(self.position_indices)) != 2:
            raise InvalidInputError("FilterConfig: position_indices must be two different indices")
        if not math.isfinite(self.lookahead) or self.lookahead < 0:
            raise InvalidInputError("FilterConfig: lookahead must be finite and ≥ 0")
        if self.relative_degree < 0:
            raise InvalidInputError("FilterConfig: relative_degree must be ≥ 0 (0 = detect)")
        if math.isnan(self.gamma_cap) or self.gamma_cap < 0:
            raise InvalidInputError("FilterConfig: gamma_cap must be ≥ 0 (inf = backup action)")
        if not all(math.isfinite(v) for v in self.backup_action):
            raise InvalidInputError("FilterConfig: backup_action must be finite")
        for name in ("exact_tol", "active_tol", "osqp_eps"):
            if not (getattr(self, name) > 0):
                raise InvalidInputError(f"FilterConfig: {name} must be > 0")
        if self.osqp_max_iter < 1:
            raise InvalidInputError("FilterConfig: osqp_max_iter must be ≥ 1")
