"""Online residual learning from consecutive measurements: the same object runs on the car and in replay."""

from __future__ import annotations

from collections import deque

import numpy as np

from resdob.core import FloatArray, InvalidInputError, ResidualModel, TimeNs, TransitionBatch
from resdob.estimation import InputLag


class ResidualTrainer:
    """Online residual learning from consecutive measurements (the paper's on-car training).

    Each new measurement ``x`` at ``t`` with the control applied since the
    previous one forms a transition; every ``every`` transitions the residual
    takes one update on the last ``batch`` of them. Replay runs the same object
    on the logged measurements, so it reproduces the updates.

    With ``input_lag`` (the method's observer and filter model the actuators' lag)
    the transition's input is the hold's mean of the lagged command ``ū``, the
    input the model saw, tracked here from 0 at the start and after :meth:`reset`.
    """

    def __init__(self, residual: ResidualModel, every: int, batch: int, input_lag: InputLag | None = None) -> None:
        if every < 1 or batch < 1:
            raise InvalidInputError("ResidualTrainer: every and batch must be ≥ 1")
        self.residual = residual
        self.every = every
        self.batch = batch
        self.updates = 0
        self.losses: list[float] = []
        self._buffer: deque[tuple[FloatArray, FloatArray, FloatArray, float]] = deque(maxlen=batch)
        self._prev: tuple[TimeNs, FloatArray] | None = None
        self._count = 0
        self.input_lag = input_lag
        self._u_bar: FloatArray | None = None

    def would_update(self, t_ns: TimeNs, u_prev: FloatArray | None) -> bool:
        """Whether :meth:`observe` at ``t_ns`` would change the residual (replay batches around it)."""
        ok = self._prev is not None and u_prev is not None and t_ns > self._prev[0]
        return bool(ok and (self._count + 1) % self.every == 0)

    def collect(self, t_ns: TimeNs, x: FloatArray, u_prev: FloatArray | None) -> TransitionBatch | None:
        """Add the measurement; returns the batch of the update that is due now, if one is."""
        prev, self._prev = self._prev, (t_ns, np.array(x, dtype=np.float64))
        if prev is None or u_prev is None or t_ns <= prev[0]:
            return None
        dt_s = (t_ns - prev[0]) / 1e9
        u = np.array(u_prev, dtype=np.float64)
        if self.input_lag is not None:
            start = self._u_bar if self._u_bar is not None and self._u_bar.shape == u.shape else np.zeros_like(u)
            u, end = self.input_lag.advance(start, u, dt_s)
            self._u_bar = end if np.all(np.isfinite(end)) else None
        self._buffer.append((prev[1], u, self._prev[1], dt_s))
        self._count += 1
        if self._count % self.every:
            return None
        rows = list(self._buffer)
        return TransitionBatch(
            x=np.stack([r[0] for r in rows]),
            u=np.stack([r[1] for r in rows]),
            x_next=np.stack([r[2] for r in rows]),
            dt_s=np.array([r[3] for r in rows]),
        )

    def observe(self, t_ns: TimeNs, x: FloatArray, u_prev: FloatArray | None) -> float | None:
        """Add the measurement and run the update that is due in place; returns its loss."""
        batch = self.collect(t_ns, x, u_prev)
        if batch is None:
            return None
        loss = float(self.residual.update(batch))
        self.updates += 1
        self.losses.append(loss)
        return loss

    def reset(self) -> None:
        """Forget the previous measurement (after a gap); a modelled ``ū`` restarts at 0."""
        self._prev = None
        self._u_bar = None
