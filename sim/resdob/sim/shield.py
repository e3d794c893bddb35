"""A safety shield for any gymnasium env: one of the paper's five safety layers around ``step``.

:class:`SafetyShield` runs Algorithm 1's lines 4–7 inside ``env.step``: the
disturbance observer is updated with the measured state and the control held
since the last step, the CBF-QP filter replaces the agent's action by the safe
one, the env is stepped with it, and the residual model learns from the
transition. Any agent (stable-baselines3, CleanRL, OmniSafe, a hand-written
loop) then trains through the shield without knowing it is there.

The layer is the one training, the car and log replay use,
:func:`resdob.methods.build_safety_layer`; this module only feeds it. It lives
in :mod:`resdob.sim` because it wraps gymnasium envs and reads resdob's envs'
``info``; ``resdob.sim`` sits above ``resdob.methods`` in the layer contract.

Each sub-env of a vector env gets its own shield (``gymnasium.make_vec(...,
wrappers=[SafetyShield])`` or ``SyncVectorEnv([lambda: SafetyShield(...)])``):
the filter's per-env cost is the same as the training loop's batched call at
these sizes, and autoreset then restarts the right observer.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from resdob.core import (
    ControlAffineModel,
    DisturbanceEstimate,
    FloatArray,
    InvalidInputError,
    MethodName,
    SafetyContext,
    SafetySpec,
    SafetyStep,
    TransitionBatch,
    option,
    seconds_to_ns,
)
from resdob.learning import ResidualConfig
from resdob.methods import SafetyLayer, SafetyOptions, build_safety_layer, default_residual_config, method_spec

StateFn = Callable[[Any, dict[str, Any]], Any]
"""``(obs, info) -> x``: the model's state ``(n,)`` after a reset or step."""
SpecsFn = Callable[[Any, dict[str, Any]], Sequence[SafetySpec]]
"""``(obs, info) -> specs``: the safety sets (world frame) to respect at that state."""
DisturbanceFn = Callable[[Any, dict[str, Any]], Any]
"""``(obs, info) -> d`` or ``None``: the true lumped disturbance, where the env knows it (DOB-error metric)."""

INFO_KEYS = (
    "shield_u_nominal",
    "shield_u",
    "shield_intervened",
    "shield_intervention",
    "shield_feasible",
    "shield_fallback",
    "shield_d_hat",
    "shield_gamma",
    "shield_dob_error",
)
"""What :meth:`SafetyShield.step` adds to ``info`` (see the class docstring)."""


@dataclass(frozen=True)
class ShieldConfig:
    """What the shield runs: the method, its safety-layer options and the residual's schedule."""

    method: MethodName = option("res-dob-cbf", help="one of the paper's five methods")
    safety: SafetyOptions = option(factory=SafetyOptions, help="safety-layer gains and declared disturbance")
    residual: ResidualConfig = option(factory=default_residual_config, help="residual model settings")
    residual_every: int = option(4, help="steps between residual updates (each on the transitions since the last)")
    learn_residual: bool = option(True, help="update the residual model online (False: keep its weights)")

    def __post_init__(self) -> None:
        method_spec(self.method)
        if self.residual_every < 1:
            raise InvalidInputError(f"ShieldConfig: residual_every must be ≥ 1, got {self.residual_every}")


def _resdob_env(env: gym.Env[Any, Any]) -> Any | None:
    """The resdob env under ``env``'s wrappers, or ``None`` for any other env."""
    from resdob.sim.base import ResdobEnv

    base = env.unwrapped
    return base if isinstance(base, ResdobEnv) else None


class SafetyShield(gym.Wrapper[Any, Any, Any, Any]):
    """Puts one of the five methods' safety layers between an agent and ``env``.

    For resdob's envs nothing but the env (and optionally the method) is needed:
    the nominal model, robot radius, control period, state, safety sets and true
    disturbance come from the env. Any other env needs ``model``, ``robot_radius``,
    ``period_s``, ``state_fn`` and ``specs_fn``; its action must be the model's
    control ``u`` (a Box of ``model.control_dim``).

    ``step`` adds to ``info``: ``shield_u_nominal`` (the agent's action),
    ``shield_u`` (the one stepped), ``shield_intervened`` (bool),
    ``shield_intervention`` (``‖u − u_nominal‖``), ``shield_feasible`` (every
    barrier held without slack), ``shield_fallback`` (the backup action was
    used), ``shield_d_hat`` and ``shield_gamma`` (the DOB estimate and its bound;
    zeros and ``nan`` for methods without an observer) and ``shield_dob_error``
    (``‖d̂ − d‖`` over the observer's rows where the env reports ``d``, else ``nan``).
    ``ppo-lag`` passes actions through unchanged and reports no interventions.

    Args:
        env: The env to shield.
        method: Shorthand for ``config=ShieldConfig(method=...)``.
        config: Method, options and residual schedule (default :class:`ShieldConfig`).
        model: Nominal model the filter believes (resdob envs: ``env.unwrapped.nominal_model``).
        robot_radius: Robot disc radius added to every safety set, m.
        period_s: Control period (one ``step``), s.
        state_fn: ``(obs, info) -> x``; resdob envs: ``info["state"]``.
        specs_fn: ``(obs, info) -> specs``; resdob envs: ``info["safety_context"]``.
        disturbance_fn: ``(obs, info) -> d`` or ``None`` (resdob envs: ``info["disturbance"]``).

    Raises:
        InvalidInputError: A non-resdob env without the model and callables, or an
            action space that is not the model's control.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        method: MethodName | None = None,
        *,
        config: ShieldConfig | None = None,
        model: ControlAffineModel | None = None,
        robot_radius: float | None = None,
        period_s: float | None = None,
        state_fn: StateFn | None = None,
        specs_fn: SpecsFn | None = None,
        disturbance_fn: DisturbanceFn | None = None,
    ) -> None:
        super().__init__(env)
        cfg = config or ShieldConfig()
        if method is not None:
            cfg = ShieldConfig(method, cfg.safety, cfg.residual, cfg.residual_every, cfg.learn_residual)
        self.config = cfg
        base = _resdob_env(env)
        self._base = base
        if base is not None:
            model = model or base.nominal_model
            robot_radius = base.robot_radius if robot_radius is None else robot_radius
            period_s = base.dt if period_s is None else period_s
        missing = [
            name for name, v in (("model", model), ("robot_radius", robot_radius), ("period_s", period_s)) if v is None
        ]
        if base is None and (state_fn is None or specs_fn is None):
            missing += [n for n, f in (("state_fn", state_fn), ("specs_fn", specs_fn)) if f is None]
        if missing or model is None or robot_radius is None or period_s is None:
            raise InvalidInputError(
                f"SafetyShield: {type(env.unwrapped).__name__} is not a resdob env; pass {', '.join(missing)}"
            )
        space = env.action_space
        if not isinstance(space, gym.spaces.Box) or space.shape != (model.control_dim,):
            raise InvalidInputError(
                f"SafetyShield: the action must be the model's control, a Box of shape ({model.control_dim},); "
                f"got {space}"
            )
        self.model = model
        self.period_s = float(period_s)
        self._dt_ns = seconds_to_ns(self.period_s)
        self._state_fn = state_fn
        self._specs_fn = specs_fn
        self._disturbance_fn = disturbance_fn
        self.layer: SafetyLayer = build_safety_layer(
            cfg.method,
            model=model,
            robot_radius=float(robot_radius),
            period_s=self.period_s,
            options=cfg.safety,
            residual=cfg.residual,
        )
        n, m = model.state_dim, model.control_dim
        self._x = np.zeros(n)
        self._specs: tuple[SafetySpec, ...] = ()
        self._d_true: FloatArray | None = None
        self._u_prev = np.zeros(m)
        self._k = 0
        self._pending: list[tuple[FloatArray, FloatArray, FloatArray]] = []
        self.residual_losses: list[float] = []

    # -- reading the env ------------------------------------------------------------------------
    def _read(self, obs: Any, info: dict[str, Any]) -> None:
        """Take the state, safety sets and true disturbance of the step just taken."""
        if self._state_fn is not None:
            x = np.asarray(self._state_fn(obs, info), dtype=np.float64).reshape(-1)
        else:
            x = SafetyStep.from_info(info).state
        if x.shape != (self.model.state_dim,):
            raise InvalidInputError(f"SafetyShield: the state must have shape ({self.model.state_dim},), got {x.shape}")
        if self._specs_fn is not None:
            self._specs = tuple(self._specs_fn(obs, info))
        else:
            self._specs = SafetyStep.from_info(info).context.specs
        d: Any = None
        if self._disturbance_fn is not None:
            d = self._disturbance_fn(obs, info)
        elif self._base is not None:
            d = SafetyStep.from_info(info).disturbance
        d_arr = None if d is None else np.asarray(d, dtype=np.float64).reshape(-1)
        self._d_true = d_arr if d_arr is not None and d_arr.shape == x.shape else None
        self._x = x

    # -- gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        """Reset the env and restart the observer from the new state (``d̂ = 0``, ``γ`` capped)."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._read(obs, info)
        self._u_prev = np.zeros(self.model.control_dim)
        self._k = 0
        self._pending.clear()
        if self.layer.observer is not None:
            self.layer.observer.reset(0, self._x.copy())
        return obs, info

    def _estimate(self) -> DisturbanceEstimate | None:
        dob = self.layer.observer
        if dob is None:
            return None
        if self._k == 0:
            return dob.estimate
        return dob.update(self._k * self._dt_ns, self._x.copy(), self._u_prev.copy())

    def _dob_error(self, est: DisturbanceEstimate | None) -> float:
        ch = list(self.layer.dob_channels)
        if est is None or not ch or self._d_true is None or self._k == 0 or not est.healthy:
            return math.nan
        left = self._d_true
        residual = self.layer.residual
        if residual is not None:  # the observer estimates what the residual leaves over
            pf, pg = residual.predict(self._x)
            left = left - (pf + pg @ self._u_prev)
        d_hat = np.asarray(est.d_hat, dtype=np.float64).reshape(-1)
        return float(np.linalg.norm(d_hat[ch] - left[ch]))

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        """Filter ``action``, step the env with the safe one, learn the residual; see the class docstring."""
        u_rl = np.asarray(action, dtype=np.float64).reshape(-1)
        est = self._estimate()
        n = self.model.state_dim
        d_hat, gamma = np.zeros(n), math.nan
        if est is not None:
            d_hat = np.asarray(est.d_hat, dtype=np.float64).reshape(-1).copy()
            gamma = float(np.asarray(est.bound, dtype=np.float64).reshape(-1)[0])
        dob_error = self._dob_error(est)
        flt = self.layer.filter
        if flt is None:
            u, feasible, fallback = u_rl, True, False
        else:
            ctx = SafetyContext(specs=self._specs, t_ns=self._k * self._dt_ns, disturbance=est)
            res = flt.filter_batch(self._x[None, :], u_rl[None, :], [ctx], disturbance=est)
            u = np.asarray(res.u, dtype=np.float64)[0]
            feasible, fallback = bool(res.feasible[0]), bool(res.fallback[0])
        intervention = float(np.linalg.norm(u - u_rl))
        intervened = intervention > 1e-9
        if self._base is not None:
            self._base.mark_intervention(intervened)
        space = self.env.action_space
        x0 = self._x.copy()
        obs, reward, terminated, truncated, info = self.env.step(np.asarray(u, dtype=space.dtype))
        self._read(obs, info)
        self._learn(x0, u, self._x.copy())
        self._u_prev = u.copy()
        self._k += 1
        info = dict(info)
        info.update(
            shield_u_nominal=u_rl,
            shield_u=u,
            shield_intervened=intervened,
            shield_intervention=intervention,
            shield_feasible=feasible,
            shield_fallback=fallback,
            shield_d_hat=d_hat,
            shield_gamma=gamma,
            shield_dob_error=dob_error,
        )
        return obs, reward, terminated, truncated, info

    def _learn(self, x0: FloatArray, u: FloatArray, x1: FloatArray) -> None:
        """One residual update every ``residual_every`` steps; non-finite transitions are never learnt from."""
        residual = self.layer.residual
        if residual is None or not self.config.learn_residual:
            return
        if np.isfinite(x0).all() and np.isfinite(u).all() and np.isfinite(x1).all():
            self._pending.append((x0, u.copy(), x1))
        if self._pending and (self._k + 1) % self.config.residual_every == 0:
            xs, us, xns = (np.stack(z) for z in zip(*self._pending))
            self._pending.clear()
            batch = TransitionBatch(x=xs, u=us, x_next=xns, dt_s=np.full(len(xs), self.period_s))
            self.residual_losses.append(residual.update(batch))


__all__ = ["INFO_KEYS", "DisturbanceFn", "SafetyShield", "ShieldConfig", "SpecsFn", "StateFn"]
