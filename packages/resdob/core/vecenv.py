"""Vectorised environments: ``N`` envs of one task stepped in one call, results as arrays.

The training loop, evaluation and bench talk to every backend through
:class:`VecEnv`: the Drake reference envs (a pool of Gymnasium envs, one per
row) and batched simulators that step all rows at once. Nothing here is a
per-env dict: rewards, costs, states, disturbances and safety sets come back as
arrays with one row per env, so a batched backend hands its results to the
batched observer, residual and filter without a Python loop over envs.

Auto-reset: a row whose episode ended in a step (terminated, or truncated by
the time limit) is reset inside that same step. Its ``obs``/``state``/``specs``
rows are then the new episode's first ones, and the ended episode's last
observation and state are in ``final_obs``/``final_state``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from resdob.core.model import ControlAffineModel
from resdob.core.types import BoolArray, FloatArray, InvalidInputError


@dataclass(frozen=True)
class SpecArrays:
    """The safety sets of ``N`` envs as arrays (the same number of each kind in every env).

    The order of specs is circles first, then half-planes, and it is the order
    the filter's active-constraint indices refer to.

    Attributes:
        circle_center: ``(N, Kc, 2)`` world-frame centres, m.
        circle_velocity: ``(N, Kc, 2)`` centre velocities (0 for static circles), m/s.
        circle_radius: ``(N, Kc)`` keep-out radii, m (the robot's own radius not included).
        plane_normal: ``(N, Kp, 2)`` unit normals of the safe half-planes ``n·p ≥ offset``.
        plane_offset: ``(N, Kp)``.
    """

    circle_center: FloatArray
    circle_velocity: FloatArray
    circle_radius: FloatArray
    plane_normal: FloatArray
    plane_offset: FloatArray

    def __post_init__(self) -> None:
        cc, cv, cr = self.circle_center, self.circle_velocity, self.circle_radius
        pn, po = self.plane_normal, self.plane_offset
        if cc.ndim != 3 or cc.shape[2] != 2:
            raise InvalidInputError(f"SpecArrays: circle_center must be (N, Kc, 2), got {cc.shape}")
        n, kc = cc.shape[0], cc.shape[1]
        kp = pn.shape[1] if pn.ndim == 3 else -1
        if cv.shape != (n, kc, 2) or cr.shape != (n, kc) or pn.shape != (n, kp, 2) or po.shape != (n, kp):
            raise InvalidInputError(
                "SpecArrays: shapes must be (N, Kc, 2), (N, Kc, 2), (N, Kc), (N, Kp, 2), (N, Kp); got "
                f"{cc.shape}, {cv.shape}, {cr.shape}, {pn.shape}, {po.shape}"
            )

    @property
    def num_envs(self) -> int:
        """``N``."""
        return int(self.circle_center.shape[0])


@dataclass(frozen=True)
class VecEnvMeta:
    """What the safety stack and the learner need to know about a :class:`VecEnv` (same for every row).

    Attributes:
        nominal_model: The model the filter and observer use (model error applied when configured).
        robot_radius: Collision disc radius, m.
        dt_s: Control period, s.
        obs_dim: Length of one flat observation.
        episode_length: Steps before a time-limit truncation.
    """

    nominal_model: ControlAffineModel
    robot_radius: float
    dt_s: float
    obs_dim: int
    episode_length: int


@dataclass(frozen=True)
class VecReset:
    """First observation, true state and safety sets of every row after :meth:`VecEnv.reset`.

    Attributes:
        obs: ``(N, obs_dim)`` float64.
        state: ``(N, n)`` true state.
        specs: The rows' safety sets.
    """

    obs: FloatArray
    state: FloatArray
    specs: SpecArrays


@dataclass(frozen=True)
class VecStepResult:
    """One step of every row (with auto-reset, see the module docstring).

    Attributes:
        obs: ``(N, obs_dim)``: after the step, or the new episode's first where a row was reset.
        reward: ``(N,)``.
        cost: ``(N,)`` safety cost of the step (≥ 0).
        terminated: ``(N,)`` bool: the episode ended in a terminal state (no bootstrap).
        truncated: ``(N,)`` bool: the episode was cut by the time limit (bootstrap from ``final_obs``).
        state: ``(N, n)`` true state, like ``obs`` (new episode's where reset).
        final_obs: ``(N, obs_dim)``: the observation the step reached, before any reset.
        final_state: ``(N, n)``: the state the step reached, before any reset.
        disturbance: ``(N, n)`` true lumped disturbance over the step where the sim knows it (NaN rows where not).
        specs: Safety sets for ``state``.
    """

    obs: FloatArray
    reward: FloatArray
    cost: FloatArray
    terminated: BoolArray
    truncated: BoolArray
    state: FloatArray
    final_obs: FloatArray
    final_state: FloatArray
    disturbance: FloatArray
    specs: SpecArrays

    @property
    def done(self) -> BoolArray:
        """Rows whose episode ended in this step."""
        return np.asarray(self.terminated | self.truncated, dtype=bool)


@runtime_checkable
class VecEnv(Protocol):
    """``N`` environments of one task, stepped together.

    Every row is seeded and stepped exactly as the others; a row's trajectory
    depends only on its seed and its actions, never on ``N`` or on the other rows.
    """

    @property
    def num_envs(self) -> int:
        """``N``."""
        ...

    @property
    def meta(self) -> VecEnvMeta:
        """What the safety stack needs (same for every row)."""
        ...

    def reset(self, seeds: Sequence[int | None]) -> VecReset:
        """Reset every row with its seed (``None``: continue that row's generator)."""
        ...

    def step(self, u: FloatArray) -> VecStepResult:
        """Step every row with its row of controls ``u (N, m)`` (the nominal model's units)."""
        ...

    def close(self) -> None:
        """Release the backend's resources."""
        ...
