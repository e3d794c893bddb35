"""The disturbance observer (DOB) of the paper, on integer-nanosecond samples.

Continuous-time law (the paper's (dob1)/(dob2), from Cheng et al. 2022):

    x̂' = f̂(x) + ĝ(x)u + Δf(x) + Δg(x)u + d̂ − a·x̃,       x̃ = x̂ − x,
    d̂(t) = d̂(iT) = −a/(e^{aT} − 1)·x̃(iT)   on [iT, (i+1)T).

Subtracting ``ẋ = F(x, u) + d`` (``F`` the nominal model plus residual) gives the
error dynamics ``x̃' = −a·x̃ + d̂ − d``, which do not involve ``F`` at all. The
observer therefore only keeps ``x̃`` (never ``x̂``, so yaw wrap-around cannot
bite) and advances it in closed form between samples: with ``x`` linear between
two samples ``t₀ < t₁`` and ``F`` averaged over the ends (trapezoid),

    x̃(t₀ + s) = e^{−as}·x̃(t₀) + Φ(s)·(d̂ − d̄),    Φ(s) = (1 − e^{−as})/a,
    d̄ = (x(t₁) − x(t₀))/(t₁ − t₀) − ½·(F(x(t₀), u) + F(x(t₁), u)),

exact for that interpolation, for any ``s`` — so the estimation instants
``iT`` run on their own fixed grid, ``T`` may be shorter than (or not a
multiple of) the update period, and irregular timestamps need no special case.
When a whole period lies inside one sample interval the law is dead-beat:
``x̃(iT) = −Φ(T)·d̄`` and ``d̂ = e^{−aT}·d̄``, so any number of instants inside
one interval costs one step. See docs/ESTIMATION.md for the bound, the fault
behaviour and the timestamp policy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from resdob.core import (
    ControlAffineModel,
    DisturbanceEstimate,
    FloatArray,
    InvalidInputError,
    ResidualModel,
    TimeNs,
    ZeroResidual,
    seconds_to_ns,
)
from resdob.estimation.bound import (
    BoundCoefficients,
    DisturbanceAssumptions,
    bound_coefficients,
    channel_gains,
    channel_mask,
)
from resdob.estimation.config import BackwardsPolicy, ObserverConfig, RepeatPolicy
from resdob.estimation.kernels import SingleKernel, batch_interval, new_estimate
from resdob.estimation.stats import ObserverStats

_F64 = np.dtype(np.float64)
_COEF_CACHE_MAX = 256
_MAX_LISTED = 16  # environments named in a fault message (all of them are in DisturbanceEstimate.faulted)
_MAX_AT = 50.0  # beyond this e^{−aT} underflows to nothing useful (and K = a/(e^{aT} − 1) to 0)


def _as_time(t_ns: Any) -> int:
    if type(t_ns) is int:
        return t_ns
    if isinstance(t_ns, (int, np.integer)) and not isinstance(t_ns, (bool, np.bool_)):
        return int(t_ns)
    raise InvalidInputError(f"DisturbanceObserver: timestamps must be integer nanoseconds, got {t_ns!r}")


class DisturbanceObserver:
    """The paper's DOB with a residual prior, for one robot ``(n,)`` or a batch ``(N, n)``.

    One :meth:`update` runs both shapes: only the kernel that forms the
    interval's ``d̄`` is shape-specific (:class:`~resdob.estimation.kernels.SingleKernel`,
    one matvec over a slot buffer, for one robot;
    :func:`~resdob.estimation.kernels.batch_interval` for a batch), plus a
    shortcut for one robot at a steady fixed rate; the instant logic, fault handling and bound are shared
    (see docs/ESTIMATION.md §1). All environments of a batch share one clock.
    :meth:`reset` decides single vs batch from the shape of ``x``.

    Args:
        model: The nominal model ``f̂, ĝ``.
        a: Predictor gain (1/s), one value or one per channel.
        T: Estimation period (s).
        residual: Learnt ``Δf, Δg`` (``None`` or :class:`ZeroResidual` → none).
            Read at every update, so online learning is picked up at once.
        assumptions: Declared disturbance constants; without them the bound is
            ``inf``.
        mask: ``(n,)`` booleans, True where the channel may carry a disturbance;
            ``d̂`` is held at 0 in the others (e.g. exact kinematic rows).
        on_backwards: ``"reset"`` (restart at the new time, report a fault) or
            ``"raise"`` (:class:`InvalidInputError`, state untouched).
        on_repeat: ``"hold"`` (drop the sample, return the held estimate,
            counted in :attr:`stats`) or ``"raise"``.
        max_gap_s: A longer gap between updates restarts the observer (with a
            fault): the linear interpolation behind the step no longer
            describes what happened in between.
    """

    # Slots: the hot path reads ~40 attributes per update; slot access is cheaper than a dict.
    __slots__ = (
        "_F0",
        "_G0",
        "_N",
        "_T_ns",
        "_T_s",
        "_a",
        "_all_valid",
        "_ang",
        "_any_pending",
        "_any_valid",
        "_assumptions",
        "_bcoef",
        "_coef",
        "_coef_max",
        "_consts_base",
        "_dhat",
        "_eK",
        "_est",
        "_est_lag",
        "_gamma_cache",
        "_hK",
        "_half",
        "_kernel",
        "_m",
        "_mask",
        "_max_gap_ns",
        "_model",
        "_n",
        "_n_backwards",
        "_n_faults",
        "_n_gaps",
        "_n_instants",
        "_n_repeated",
        "_n_resets",
        "_n_updates",
        "_neg_K",
        "_neg_hK",
        "_neg_phi_T",
        "_next",
        "_on_backwards",
        "_on_repeat",
        "_pending",
        "_r",
        "_reset_t",
        "_residual",
        "_right",
        "_single",
        "_steady_bound",
        "_t",
        "_ushape",
        "_valid",
        "_w0",
        "_x",
        "_xshape",
        "_xt",
        "_xt_of_dhat",
    )

    def __init__(
        self,
        model: ControlAffineModel,
        *,
        a: float | Sequence[float] | FloatArray,
        T: float,
        residual: ResidualModel | None = None,
        assumptions: DisturbanceAssumptions | None = None,
        mask: Sequence[bool] | FloatArray | None = None,
        on_backwards: BackwardsPolicy = "reset",
        on_repeat: RepeatPolicy = "hold",
        max_gap_s: float = 1.0,
    ) -> None:
        n, m = int(model.state_dim), int(model.control_dim)
        owner = "DisturbanceObserver"
        if isinstance(T, bool) or not isinstance(T, (int, float)) or not (math.isfinite(T) and T > 0):
            raise InvalidInputError(f"{owner}: T must be a finite number of seconds > 0, got {T!r}")
        T_ns = seconds_to_ns(T)
        if T_ns < 1:
            raise InvalidInputError(f"{owner}: T={T} s is below 1 ns")
        if on_backwards not in ("reset", "raise") or on_repeat not in ("hold", "raise"):
            raise InvalidInputError(f"{owner}: bad policy on_backwards={on_backwards!r} on_repeat={on_repeat!r}")
        if isinstance(max_gap_s, bool) or not isinstance(max_gap_s, (int, float)) or not max_gap_s > 0:
            raise InvalidInputError(f"{owner}: max_gap_s must be a number > 0, got {max_gap_s!r}")
        if assumptions is not None and not isinstance(assumptions, DisturbanceAssumptions):
            raise InvalidInputError(f"{owner}: assumptions must be DisturbanceAssumptions, got {assumptions!r}")
        self._model = model
        self._residual = None if (residual is None or isinstance(residual, ZeroResidual)) else residual
        self._assumptions = assumptions
        self._n, self._m = n, m
        self._T_ns = T_ns
        self._T_s = T_ns * 1e-9
        self._a = channel_gains(a, n, owner=owner)
        self._mask = channel_mask(mask, n, owner=owner)
        self._a.flags.writeable = False
        self._mask.flags.writeable = False
        aT = self._a * self._T_s
        if np.any(aT > _MAX_AT):
            raise InvalidInputError(
                f"{owner}: a·T = {aT.max():.3g} > {_MAX_AT}: the estimate would settle at e^(-aT)·d ≈ 0; lower a or T"
            )
        # d̂ = −K·x̃ with K = a/(e^{aT} − 1); zero in exact channels.
        self._neg_K = np.where(self._mask, -self._a / np.expm1(aT), 0.0)
        # Dead-beat: x̃(iT) = −Φ(T)·d̄ when a whole period lies in one interval.
        self._neg_phi_T = np.expm1(-aT) / self._a
        self._half = np.full(n, 0.5)
        # d̂ = −K·x̃(iT) = e^{−aT}·d̄ after a dead-beat instant (0 in exact channels).
        self._eK = self._neg_K * self._neg_phi_T
        # Fixed-rate fast path: d̂ straight from Δx and F, x̃ recovered from d̂ only when needed.
        self._hK = self._neg_K * (0.5 * self._neg_phi_T)
        # Single robot: d̂ = −hK·r with r = −2Δx/h + F₀ + F₁ + (G₀ + G₁)u, one matvec (see SingleKernel).
        self._neg_hK = -self._hK
        self._xt_of_dhat = np.where(self._mask, 1.0 / np.where(self._mask, self._neg_K, 1.0), 0.0)
        # Per-channel constants as (n,); a batch gets them tiled to (N, n) (see _shape_constants).
        self._consts_base = (self._neg_K, self._neg_phi_T, self._half, self._eK, self._hK, self._xt_of_dhat)
        self._coef_max = _COEF_CACHE_MAX
        self._on_backwards = on_backwards
        self._on_repeat = on_repeat
        self._max_gap_ns = seconds_to_ns(max_gap_s) if math.isfinite(max_gap_s) else 1 << 62
        self._bcoef: BoundCoefficients | None = (
            None if assumptions is None else bound_coefficients(assumptions, a=self._a, T=self._T_s, mask=self._mask)
        )
        self._ang = tuple(sorted({int(i) for i in model.angle_indices}))
        for i in self._ang:
            if not 0 <= i < n:
                raise InvalidInputError(f"{owner}: angle index {i} out of range for n={n}")
        self._coef: dict[int, tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]] = {}
        self._gamma_cache: dict[int, float] = {}
        self._steady_bound = self.bound_for_lag(2 * T_ns)  # γ at the fixed-rate lag 2T (inf without assumptions)
        # Counters (plain ints: cheaper than a dict on the hot path).
        self._n_updates = self._n_instants = self._n_repeated = self._n_backwards = 0
        self._n_gaps = self._n_faults = self._n_resets = 0
        self._t: int | None = None
        self._single = True
        self._N = 1
        self._xshape: tuple[int, ...] = (n,)
        self._ushape: tuple[int, ...] = (m,)
        # One robot's interval ends (rebuilt by _restart from the first state).
        self._kernel = SingleKernel(np.zeros(n), np.zeros(n), np.zeros((n, m)), self._ang)
        self._r: FloatArray = np.zeros(n)
        # x̃ and d̂; None = implicit (x̃ from d̂ after a fused step, d̂ from r after a fused single step).
        self._xt: FloatArray | None = np.zeros(n)
        self._dhat: FloatArray | None = np.zeros(n)
        self._est = DisturbanceEstimate(t_ns=0, d_hat=np.zeros(n), bound=math.inf)
        self._est_lag = 0

    @classmethod
    def from_config(
        cls,
        model: ControlAffineModel,
        config: ObserverConfig,
        *,
        residual: ResidualModel | None = None,
        assumptions: DisturbanceAssumptions | None = None,
    ) -> DisturbanceObserver:
        """Build an observer from an :class:`ObserverConfig`."""
        n = int(model.state_dim)
        return cls(
            model,
            a=config.gains_for(n),
            T=config.T,
            residual=residual,
            assumptions=assumptions,
            mask=config.mask_for(n),
            on_backwards=config.on_backwards,
            on_repeat=config.on_repeat,
            max_gap_s=config.max_gap_s,
        )

    # ------------------------------------------------------------------ properties

    @property
    def estimate(self) -> DisturbanceEstimate:
        """The latest estimate (``d̂ = 0``, ``bound = inf`` before any update)."""
        return self._est

    @property
    def period_ns(self) -> int:
        """``T`` in integer nanoseconds."""
        return self._T_ns

    @property
    def gains(self) -> FloatArray:
        """Per-channel predictor gains ``a_j`` (read-only)."""
        return self._a

    @property
    def mask(self) -> np.ndarray:
        """Estimated channels (read-only booleans)."""
        return self._mask

    @property
    def assumptions(self) -> DisturbanceAssumptions | None:
        """The declared disturbance constants, if any."""
        return self._assumptions

    @property
    def residual(self) -> ResidualModel | None:
        """The residual model read at every update (``None`` when there is none)."""
        return self._residual

    @property
    def x_tilde(self) -> FloatArray:
        """A copy of the prediction error ``x̃ = x̂ − x`` at the last update (0 in exact channels)."""
        if self._t is None:
            return np.zeros(self._n)
        return np.array(self._x_tilde())

    @property
    def stats(self) -> ObserverStats:
        """Counters of updates, instants, dropped/backwards samples, faults."""
        return ObserverStats(
            updates=self._n_updates,
            instants=self._n_instants,
            repeated=self._n_repeated,
            backwards=self._n_backwards,
            gaps=self._n_gaps,
            faults=self._n_faults,
            resets=self._n_resets,
        )

    @property
    def nominal_bound(self) -> float:
        """``γ(T)`` with the continuous-time lag ``2T`` (``inf`` without assumptions)."""
        return math.inf if self._bcoef is None else self._bcoef.gamma(2.0 * self._T_s)

    def bound_for_lag(self, lag_ns: int) -> float:
        """``γ`` for an estimate whose oldest data is ``lag_ns`` old when it is last used."""
        if self._bcoef is None:
            return math.inf
        g = self._gamma_cache.get(lag_ns)
        if g is None:
            g = self._bcoef.gamma(lag_ns * 1e-9)
            if len(self._gamma_cache) >= _COEF_CACHE_MAX:
                self._gamma_cache.clear()
            self._gamma_cache[lag_ns] = g
        return g

    # ------------------------------------------------------------------ reset

    def reset(self, t_ns: TimeNs, x: FloatArray, *, envs: Sequence[bool] | np.ndarray | None = None) -> None:
        """Restart at ``t_ns`` from the measured state ``x`` with ``d̂ = 0``.

        The estimation grid restarts at ``t_ns``; the bound is ``inf`` until a
        full period ``T`` of data has been seen.

        Args:
            t_ns: Integer nanoseconds.
            x: ``(n,)`` for one robot or ``(N, n)`` for a batch (this choice
                holds until the next full reset).
            envs: Optional ``(N,)`` booleans: restart only these environments of
                a running batch (e.g. after a vector env's auto-reset). ``t_ns``
                must then be the time of the last update and ``x`` the full
                batch (only the selected rows are read).

        Raises:
            InvalidInputError: Non-integer time, wrong shape or non-finite ``x``
                (in the selected rows).
        """
        t = _as_time(t_ns)
        if envs is not None:
            self._reset_envs(t, x, envs)
            return
        arr = self._as_state_array(x)
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError("DisturbanceObserver.reset: x holds non-finite values")
        self._restart(t, arr, pending=None)

    def _as_state_array(self, x: Any) -> FloatArray:
        try:
            arr = np.array(x, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InvalidInputError(f"DisturbanceObserver: x is not numeric: {x!r}") from err
        if arr.ndim not in (1, 2) or arr.shape[-1] != self._n or arr.shape[0] < 1:
            raise InvalidInputError(f"DisturbanceObserver: x must be ({self._n},) or (N, {self._n}), got {arr.shape}")
        return arr

    def _restart(self, t: int, arr: FloatArray, pending: np.ndarray | None) -> None:
        """Full restart from ``arr`` (owned copy); ``pending`` rows (non-finite) restart on their next finite sample."""
        m = self._m
        self._single = arr.ndim == 1
        N = 1 if self._single else arr.shape[0]
        self._N = N
        self._xshape = arr.shape
        self._ushape = (m,) if self._single else (N, m)
        self._shape_constants((self._n,) if self._single else (N, self._n))
        if pending is not None:
            self._rows(arr)[pending] = 0.0
        F, G = self._terms(arr)
        if np.shape(F) != arr.shape or np.shape(G) != (*arr.shape, m):
            raise InvalidInputError(
                f"DisturbanceObserver: model/residual returned f {np.shape(F)}, g {np.shape(G)} for x {arr.shape}"
            )
        if self._single:
            # One robot's ends live in the kernel's buffer; it keeps arr as its state.
            self._kernel = SingleKernel(arr, F, G, self._ang)
        # (For one robot _F0/_G0 are only the first end: later ends live in the kernel.)
        self._x, self._F0, self._G0 = arr, F, G
        self._xt = np.zeros(arr.shape)
        self._dhat = np.zeros(arr.shape)
        self._t = t
        self._next = t + self._T_ns
        self._right = t
        self._w0 = t
        self._reset_t = np.full(N, t, dtype=np.int64)
        self._valid = np.zeros(N, dtype=bool)
        self._any_valid = self._all_valid = False
        self._pending = np.zeros(N, dtype=bool) if pending is None else pending.copy()
        self._any_pending = bool(self._pending.any())
        self._est_lag = 0
        self._n_resets += 1
        self._est = DisturbanceEstimate(t_ns=t, d_hat=np.zeros(arr.shape), bound=self._bound_out(0))

    def _shape_constants(self, shape: tuple[int, ...]) -> None:
        """Tile the per-channel constants to ``shape``: a same-shape product is faster than a
        broadcast one for ``(N, n)`` arrays with small ``n``."""
        if self._neg_K.shape == shape:
            return
        tiled = [v if v.shape == shape else np.ascontiguousarray(np.broadcast_to(v, shape)) for v in self._consts_base]
        self._neg_K, self._neg_phi_T, self._half, self._eK, self._hK, self._xt_of_dhat = tiled
        self._coef.clear()
        # Tiled coefficients are N·n floats each: keep fewer step lengths for a batch.
        self._coef_max = _COEF_CACHE_MAX if len(shape) == 1 else 16

    def _reset_envs(self, t: int, x: Any, envs: Any) -> None:
        if self._t is None or self._single:
            raise InvalidInputError("DisturbanceObserver.reset(envs=...): needs a running batch observer")
        if t != self._t:
            raise InvalidInputError(
                f"DisturbanceObserver.reset(envs=...): t_ns={t} must equal the last update time {self._t}"
            )
        sel = np.asarray(envs)
        if sel.shape != (self._N,) or sel.dtype != bool:
            raise InvalidInputError(f"DisturbanceObserver.reset: envs must be {self._N} booleans, got {envs!r}")
        arr = self._as_state_array(x)
        if arr.shape != self._xshape:
            raise InvalidInputError(f"DisturbanceObserver.reset: x must be {self._xshape}, got {arr.shape}")
        if not np.all(np.isfinite(arr[sel])):
            raise InvalidInputError("DisturbanceObserver.reset: x holds non-finite values in the selected envs")
        if not sel.any():
            return
        x2 = self._x.copy()
        x2[sel] = arr[sel]
        self._x = x2
        self._F0, self._G0 = self._terms(x2)
        self._clear_rows(sel, t)
        self._pending = self._pending & ~sel
        self._any_pending = bool(self._pending.any())
        self._n_resets += 1
        self._est = DisturbanceEstimate(t_ns=t, d_hat=self._d_hat().copy(), bound=self._bound_out(self._est_lag))

    def _rows(self, a: FloatArray) -> FloatArray:
        """``a`` viewed with a leading environment axis (a view: writes go through)."""
        return a[None] if self._single else a

    def _clear_rows(self, rows: np.ndarray, t: int) -> None:
        xt, dhat = self._x_tilde().copy(), self._d_hat().copy()
        self._rows(xt)[rows] = 0.0
        self._rows(dhat)[rows] = 0.0
        self._xt, self._dhat = xt, dhat
        self._reset_t = np.where(rows, t, self._reset_t)
        self._valid = self._valid & ~rows
        self._any_valid = bool(self._valid.any())
        self._all_valid = False

    # ------------------------------------------------------------------ update

    def update(self, t_ns: TimeNs, x: FloatArray, u: FloatArray) -> DisturbanceEstimate:
        """Take the state ``x`` measured at ``t_ns`` and the control ``u`` held since the last update.

        Returns the estimate valid from ``t_ns`` until the next update. The
        first call without a prior :meth:`reset` resets at ``(t_ns, x)``.
        Non-finite ``x``/``u`` (or model output) never propagate: the affected
        environments restart from their next finite sample and the estimate
        carries ``fault`` with ``d̂ = 0``, ``bound = inf`` for them; a batch
        estimate also carries ``faulted``, the ``(N,)`` mask of those
        environments (the others are untouched).

        Raises:
            InvalidInputError: Non-integer time, wrong shapes, or a timestamp
                policy set to ``"raise"``.
        """
        t = t_ns if type(t_ns) is int else _as_time(t_ns)
        tp = self._t
        if tp is None:
            return self._first(t, x)
        dt = t - tp
        if dt <= 0:
            return self._bad_time(t, dt, x)
        # Fast path for float64 arrays of the right shape: no conversion, no copy.
        if type(x) is not np.ndarray or x.dtype is not _F64 or x.shape != self._xshape:
            x = self._as_input(x, self._xshape, "x")
        if type(u) is not np.ndarray or u.dtype is not _F64 or u.shape != self._ushape:
            u = self._as_input(u, self._ushape, "u")
        if dt > self._max_gap_ns:
            return self._gap(t, dt, x)
        single = self._single
        bad_in = None
        model = self._model
        try:
            F1 = model.f(x)
            G1 = model.g(x)
            res = self._residual
            if res is not None:
                F1 = F1 + res.delta_f(x)
                G1 = G1 + res.delta_g(x)
        except InvalidInputError:
            bad_in = self._nonfinite_rows(x, u)
            if not bad_in.any():
                raise
            x = np.where(bad_in[0] if single else bad_in[:, None], self._x, x)
            F1, G1 = self._terms(x)
        # The interval's disturbance seen through the model, d̄ = Δx/h − ½(F(x₀,u) + F(x₁,u)), via a
        # shape-specific kernel; everything after it is shared.
        if single:
            # r = −2Δx/h + F₀ + F₁ + (G₀ + G₁)u = −2·d̄ (the kernel copies x, F₁, G₁ into its buffer).
            kernel = self._kernel
            r = kernel.step(x, F1, G1, u, dt)
            T = self._T_ns
            if dt == T and t == self._next and bad_in is None and self._all_valid and not self._any_pending:
                # Steady fixed rate (T = update period, on the grid, converged, no fault pending): one
                # dead-beat instant at t, so k = 0, τ = t, w₀ = tp and the lag is 2T — the general
                # branch below with its constants folded in (same arithmetic, same result).
                steady = r * self._neg_hK
                if math.isfinite(sum(steady.tolist())):
                    self._r = r
                    self._dhat = self._xt = None
                    self._t = self._right = t
                    self._next = t + T
                    self._w0 = tp
                    self._est_lag = dt + dt
                    self._n_updates += 1
                    self._n_instants += 1
                    est = self._est = new_estimate(t, steady, self._steady_bound)
                    return est
        else:
            coef = self._coef.get(dt) or self._ep(dt)
            dx, Fs = batch_interval(self._x, x, self._F0, F1, self._G0, G1, u, self._ang)
        # Advance x̃ through the estimation instants iT in (tp, t].
        nxt = self._next
        T = self._T_ns
        k = 0
        fused = False
        if t >= nxt:
            k = (t - nxt) // T
            tau = nxt + k * T  # last instant in (tp, t]; k + 1 instants in all
            s = t - tau
            # The fixed-rate case (T = update period, a whole period in this interval): dead-beat,
            # d̂ = e^{−aT}·d̄ in fused form; x̃ is left implicit (None) and recovered from d̂ if needed.
            fused = not s and tau - T >= tp
        lazy = False
        dhat: FloatArray | None
        if fused:
            if single:
                dhat = r * self._neg_hK
                lazy = True
            else:  # dx·(K·Φ(T)/h) − Fs·hK, in place on the two temporaries
                dx *= coef[4]
                Fs *= self._hK
                dx -= Fs
                dhat = dx
            xt = None
            w0 = tp
            right = t
        else:
            if single:
                dbar = r * -0.5
            else:  # dx/h − Fs/2, in place
                dx *= coef[2]
                Fs *= self._half
                dx -= Fs
                dbar = dx
            if t < nxt:
                c = self._coef.get(dt) or self._ep(dt)
                xt = c[0] * self._x_tilde() + c[1] * (self._d_hat() - dbar)
                dhat = None
            else:
                if tau - T >= tp:
                    # A whole period inside this interval: dead-beat, x̃(τ) = −Φ(T)·d̄, d̂ = e^{−aT}·d̄, and
                    # (s > 0 here: s = 0 is the fused case) on to t: x̃(t) = q(s)·d̄ (see _ep).
                    dhat = self._eK * dbar
                    xt = self._ep(s)[3] * dbar
                    w0 = right = tp
                else:
                    c = self._ep(tau - tp)
                    xt = c[0] * self._x_tilde() + c[1] * (self._d_hat() - dbar)
                    w0 = self._right
                    dhat = self._neg_K * xt
                    if s:
                        c = self._ep(s)
                        xt = c[0] * xt + c[1] * (dhat - dbar)
                        right = tp
                    else:
                        right = t
        bad = None
        # A NaN anywhere reaches x̃ and d̂ alike (0·NaN is NaN in exact channels): one check suffices.
        # (Python's sum over a list for one robot; np.add.reduce for a batch, not a BLAS dot: a
        # multi-threaded BLAS stalls on a busy machine. A finite sum that overflows is re-checked below.)
        chk = xt if xt is not None else dhat
        assert chk is not None  # every branch above sets x̃ or d̂
        if bad_in is not None or not math.isfinite(sum(chk.tolist()) if single else np.add.reduce(chk, None)):
            bad = self._fault_rows(xt, dhat, bad_in)
        if bad is not None:
            # x̃ and d̂ are this update's own fresh arrays: zeroed in place. (x, F₁, G₁ belong to the
            # caller and the model, so a batch zeroes copies of them below.)
            if xt is None:
                xt = dhat * self._xt_of_dhat
            self._rows(xt)[bad] = 0.0
            if dhat is not None:
                self._rows(dhat)[bad] = 0.0
            else:
                self._dhat = self._zeroed(self._d_hat(), bad)
            lazy = False
            if single:
                kernel.clear_latest()
            else:
                x, F1, G1 = (self._zeroed(v, bad) for v in (x, F1, G1))
        elif not single:
            x = x.copy()
        # Commit.
        self._n_updates += 1
        if not single:  # (one robot's ends are already in its kernel)
            self._x, self._F0, self._G0 = x, F1, G1
        self._xt, self._t = xt, t
        if dhat is not None:
            self._n_instants += k + 1
            if lazy:
                # Publish this d̂ itself (a fresh array) and keep r: the observer's own d̂ = −hK·r is
                # recomputed on demand (_d_hat), so a caller writing into est.d_hat cannot reach it.
                self._r = r
                self._dhat = None
            else:
                self._dhat = dhat
            self._next = tau + T
            self._right = right
            self._w0 = w0
            if not self._all_valid:
                self._revalidate(tau)
        if self._any_pending:
            self._reinit_pending(t, bad)
        if bad is not None:
            self._pending = self._pending | bad
            self._any_pending = True
            self._valid = self._valid & ~bad
            self._any_valid = bool(self._valid.any())
            self._all_valid = False
        lag = t - self._w0 + dt
        self._est_lag = lag
        bound: float | FloatArray
        if single and self._any_valid and self._bcoef is not None:
            cached = self._gamma_cache.get(lag)
            bound = self.bound_for_lag(lag) if cached is None else cached
        else:
            bound = self._bound_out(lag)
        pub = dhat if self._dhat is None else self._dhat.copy()
        assert pub is not None  # d̂ is implicit (None) only after a step that published its own
        est = new_estimate(t, pub, bound)
        self._est = est
        if bad is not None:
            return self._report_fault(bad)
        return est

    # ------------------------------------------------------------------ helpers

    def _terms(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``F = f̂ + Δf`` and ``G = ĝ + Δg`` at ``x``."""
        model, res = self._model, self._residual
        f = model.f(x)
        g = model.g(x)
        if res is not None:
            f = f + res.delta_f(x)
            g = g + res.delta_g(x)
        return f, g

    def _ep(self, s_ns: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """``(e^{−a s}, Φ(s), 1/s, q(s), K·Φ(T)/s)`` per channel for a step of ``s_ns``, cached.

        ``q(s) = e^{−as}·(−Φ(T)) + Φ(s)·(e^{−aT} − 1)`` (``e^{−aT}`` → 0 in exact channels) carries a
        dead-beat ``x̃(τ) = −Φ(T)·d̄`` on by ``s``: ``x̃(τ + s) = q(s)·d̄``.
        """
        c = self._coef.get(s_ns)
        if c is None:
            e = -self._a * (s_ns * 1e-9)
            inv = np.full(self._n, 1e9 / s_ns)
            neg_K, neg_phi_T, eK = self._consts_base[0], self._consts_base[1], self._consts_base[3]
            ex, phi = np.exp(e), -np.expm1(e) / self._a
            c = (ex, phi, inv, ex * neg_phi_T + phi * (eK - 1.0), neg_K * neg_phi_T * inv)
            shape = self._neg_K.shape
            if shape != c[0].shape:
                c = tuple(np.ascontiguousarray(np.broadcast_to(v, shape)) for v in c)  # type: ignore[assignment]
            if len(self._coef) >= self._coef_max:
                self._coef.clear()
            self._coef[s_ns] = c
        return c

    def _d_hat(self) -> FloatArray:
        """``d̂``, recomputed from ``r`` after a fused single-robot step published its own copy."""
        d = self._dhat
        if d is None:
            d = self._dhat = self._r * self._neg_hK
        return d

    def _x_tilde(self) -> FloatArray:
        """``x̃``, materialised from ``d̂`` after a fused fixed-rate step (exact channels: 0, never observed)."""
        xt = self._xt
        if xt is None:
            xt = self._xt = self._d_hat() * self._xt_of_dhat
        return xt

    def _as_input(self, v: Any, shape: tuple[int, ...], what: str) -> FloatArray:
        try:
            arr = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise InvalidInputError(f"DisturbanceObserver: {what} is not numeric: {v!r}") from err
        if arr.shape != shape:
            raise InvalidInputError(f"DisturbanceObserver: {what} must have shape {shape}, got {arr.shape}")
        return arr

    def _fault_rows(
        self, xt: FloatArray | None, dhat: FloatArray | None, bad_in: np.ndarray | None
    ) -> np.ndarray | None:
        """Environments whose ``x̃`` or ``d̂`` is non-finite, or whose input was; ``None`` when there are none
        (a finite sum that merely overflowed in the quick check)."""
        bad = np.zeros(self._N, dtype=bool) if bad_in is None else bad_in.copy()
        for v in (xt, dhat):
            if v is not None:
                bad |= ~np.isfinite(self._rows(v)).all(axis=1)
        return bad if bad.any() else None

    def _nonfinite_rows(self, x: FloatArray, u: FloatArray) -> np.ndarray:
        return np.logical_not(np.isfinite(self._rows(x)).all(axis=1) & np.isfinite(self._rows(u)).all(axis=1))

    def _zeroed(self, a: FloatArray, rows: np.ndarray) -> FloatArray:
        out = np.array(a, dtype=np.float64)
        self._rows(out)[rows] = 0.0
        return out

    def _bound_out(self, lag_ns: int) -> float | FloatArray:
        if self._bcoef is None or not self._any_valid:
            return math.inf if self._single else np.full(self._N, math.inf)
        g = self._gamma_cache.get(lag_ns)
        if g is None:
            g = self.bound_for_lag(lag_ns)
        if self._single:
            return g
        return np.full(self._N, g) if self._all_valid else np.where(self._valid, g, math.inf)

    def _revalidate(self, tau: int) -> None:
        valid = (tau - self._T_ns >= self._reset_t) & ~self._pending
        self._valid = valid
        self._any_valid = bool(valid.any())
        self._all_valid = bool(valid.all())

    def _reinit_pending(self, t: int, bad: np.ndarray | None) -> None:
        """Rows that faulted earlier and now got a finite sample restart at ``t`` from it."""
        rows = self._pending if bad is None else self._pending & ~bad
        if not rows.any():
            return
        self._clear_rows(rows, t)
        self._pending = self._pending & ~rows
        self._any_pending = bool(self._pending.any())

    def _report_fault(self, bad: np.ndarray) -> DisturbanceEstimate:
        """Re-issue the latest estimate with the fault; a batch names the faulted environments in ``faulted``."""
        self._n_faults += 1
        if self._single:
            reason = "non-finite input; observer restarts from the next finite sample"
            faulted = None
        else:
            envs = np.flatnonzero(bad).tolist()
            listed = str(envs) if len(envs) <= _MAX_LISTED else f"{str(envs[:_MAX_LISTED])[:-1]}, …] ({len(envs)} envs)"
            reason = f"non-finite input in env(s) {listed}; they restart from their next finite sample (see faulted)"
            faulted = bad.copy()
        est = DisturbanceEstimate(self._est.t_ns, self._est.d_hat, self._est.bound, fault=reason, faulted=faulted)
        self._est = est
        return est

    def _first(self, t: int, x: Any) -> DisturbanceEstimate:
        arr = self._as_state_array(x)
        bad = np.logical_not(np.isfinite(arr.reshape(-1, self._n)).all(axis=1))
        self._restart(t, arr, pending=bad if bad.any() else None)
        return self._report_fault(bad) if bad.any() else self._est

    def _bad_time(self, t: int, dt: int, x: Any) -> DisturbanceEstimate:
        if dt == 0:
            self._n_repeated += 1
            if self._on_repeat == "raise":
                raise InvalidInputError(f"DisturbanceObserver: repeated timestamp {t} ns")
            return self._est
        self._n_backwards += 1
        if self._on_backwards == "raise":
            raise InvalidInputError(f"DisturbanceObserver: timestamp went backwards from {self._t} to {t} ns")
        return self._restart_with_fault(t, x, f"timestamp went backwards by {-dt} ns; observer restarted")

    def _gap(self, t: int, dt: int, x: FloatArray) -> DisturbanceEstimate:
        self._n_gaps += 1
        return self._restart_with_fault(t, x, f"gap of {dt * 1e-9:.6g} s exceeds max_gap_s; observer restarted")

    def _restart_with_fault(self, t: int, x: Any, reason: str) -> DisturbanceEstimate:
        arr = self._as_state_array(x)
        if arr.shape != self._xshape:
            raise InvalidInputError(f"DisturbanceObserver: x must have shape {self._xshape}, got {arr.shape}")
        bad = np.logical_not(np.isfinite(arr.reshape(-1, self._n)).all(axis=1))
        self._restart(t, arr, pending=bad if bad.any() else None)
        self._n_faults += 1
        # The whole batch restarted: every environment is faulted (an explicit mask, not None).
        faulted = None if self._single else np.ones(self._N, dtype=bool)
        est = DisturbanceEstimate(t, self._est.d_hat, self._est.bound, fault=reason, faulted=faulted)
        self._est = est
        return est
