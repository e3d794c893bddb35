"""``N`` Safety-Gym envs of one task on one MuJoCo model, stepped in one call (a :class:`~resdob.core.VecEnv`).

The task semantics are the Drake env's (:class:`resdob.sim.safety_gym.SafetyGymEnv`,
docs/SIM.md §3): the same layout sampler and seeds, force law, wind,
observations, reward, costs and safety sets; only the rigid-body engine differs.
Everything per step is an array operation over the rows: per physics sub-step
one force-law call for all rows, one ``mj_step`` for all rows; per control step
the lidar rings, reward, costs and specs. Python loops run only over the
sub-steps, over objects of one kind (lidar, gaps), and over rows that reset or
reach a goal (their layouts are drawn by the shared sampler, one generator per row).

Non-finite physics: a row whose state or robot force turns non-finite in a
sub-step is parked (its bodies zeroed so the other rows' step stays finite),
and at the end of that control step it reports ``terminated`` with NaN
``final_obs``/``final_state``/``disturbance`` rows, reward 0 and cost 0, and is
reset (its generator continues). ``physics_failures`` counts them per row.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import seeding

from resdob.core import (
    NS_PER_S,
    ControlAffineModel,
    FloatArray,
    InvalidInputError,
    SpecArrays,
    VecEnvMeta,
    VecReset,
    VecStepResult,
    seconds_to_ns,
    xdot,
)
from resdob.dynamics.disturbances import ModelError
from resdob.dynamics.forces import ARRAY_OPS
from resdob.sim.batched.model import ArenaBody, arena_xml, task_bodies
from resdob.sim.config import SimConfig
from resdob.sim.layouts import GREMLIN_TRAVEL, TASKS, Layout, TaskSpec, resample_goal, sample_layout
from resdob.sim.robots import initial_actuator, make_robot
from resdob.sim.safety_gym import (
    BUTTON_RESAMPLE_STEPS,
    GOAL_BONUS,
    GREMLIN_RATE_RAD_S,
    REWARD_DISTANCE,
    SENSOR_NAMES,
    TOUCH_TOL_M,
    VASE_VELOCITY_THRESHOLD,
    cost_keys,
)
from resdob.sim.world import WallSpec

BLOWUP_LIMIT = 1.0e6
"""Largest |q| or |v| (m, rad, m/s, rad/s) a row may reach before it counts as diverged."""

_BODY_KINDS = ("vase", "box", "pillar", "gremlin")


def check_seeds(seeds: Sequence[int | None], n: int) -> list[int | None]:
    """``seeds`` as a list of ``n`` non-negative ints or ``None``s.

    Raises:
        InvalidInputError: Wrong count or a seed that is not a non-negative int.
    """
    out = list(seeds)
    if len(out) != n:
        raise InvalidInputError(f"batched env: reset needs {n} seeds, got {len(out)}")
    for s in out:
        if s is not None and (not isinstance(s, (int, np.integer)) or isinstance(s, bool) or s < 0):
            raise InvalidInputError(f"batched env: seeds must be non-negative ints or None, got {s!r}")
    return out


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + math.pi) % (2.0 * math.pi) - math.pi)


def _lidar(p: FloatArray, yaw: FloatArray, rings: Sequence[FloatArray], bins: int, max_dist: float) -> FloatArray:
    """:func:`resdob.sim.lidar.pseudo_lidar` for every row and ring at once.

    ``p (N, 2)``, ``yaw (N,)``, ``rings[r] (N, k_r, 2)`` → ``(N, len(rings)·bins)``, ring after ring.
    """
    n, nr = p.shape[0], len(rings)
    obj = np.concatenate(rings, axis=1)
    ring = np.concatenate([np.full(r.shape[1], i, dtype=np.int64) for i, r in enumerate(rings)])
    out = np.zeros(n * nr * bins)
    if obj.shape[1] == 0:
        return out.reshape(n, nr * bins)
    dx = obj[:, :, 0] - p[:, None, 0]
    dy = obj[:, :, 1] - p[:, None, 1]
    sensor = np.maximum((max_dist - np.hypot(dx, dy)) / max_dist, 0.0)
    pos = ((np.arctan2(dy, dx) - yaw[:, None]) % (2.0 * math.pi)) * (bins / (2.0 * math.pi))
    idx = np.minimum(pos.astype(np.int64), bins - 1)
    frac = np.clip(pos - idx, 0.0, 1.0)
    base = (np.arange(n)[:, None] * nr + ring[None, :]) * bins
    where = np.concatenate([base + idx, base + (idx + 1) % bins, base + (idx - 1) % bins], axis=1)
    value = np.concatenate([sensor, sensor * frac, sensor * (1.0 - frac)], axis=1)
    # The brightest object wins each bin (a max: the order objects are visited in does not matter).
    np.maximum.at(out, where.ravel(), value.ravel())
    return out.reshape(n, nr * bins)


class BatchedRobotEnv:
    """What every batched env shares: ``N`` rows of one robot in one MuJoCo model, and its physics step.

    Subclasses place the objects, and compute reward, cost, observations and
    safety sets; this class drives every row's robot through the force law and
    the wind, steps MuJoCo, and reports the true state and lumped disturbance.

    Attributes:
        physics_failures: Per row, how many control steps ended in non-finite physics.
    """

    def __init__(
        self,
        robot: str,
        num_envs: int,
        config: SimConfig,
        bodies: tuple[ArenaBody, ...],
        walls: tuple[WallSpec, ...] = (),
        *,
        obs_dim: int,
    ) -> None:
        if not isinstance(num_envs, int) or isinstance(num_envs, bool) or num_envs < 1:
            raise InvalidInputError(f"batched env: num_envs must be an int >= 1, got {num_envs!r}")
        cfg = config
        self.config = cfg
        self.robot = robot
        self._n_envs = num_envs
        rm = make_robot(robot)
        self._rm = rm
        self.robot_radius = rm.radius
        fraction = cfg.resolved_model_error()
        self.identified_model: ControlAffineModel = rm.nominal
        self.nominal_model: ControlAffineModel = (
            ModelError(fraction, cfg.model_error_seed).apply(rm.nominal) if fraction > 0 else rm.nominal
        )
        self._wind = cfg.resolved_wind(robot)
        bounds = self.nominal_model.control_bounds
        self._u_low, self._u_high = bounds.lower_array, bounds.upper_array
        self._h = cfg.physics_dt_s
        self._h_ns = seconds_to_ns(self._h)
        self._dt_ns = seconds_to_ns(cfg.control_dt_s)
        self._substeps = cfg.substeps
        self._n_bodies = len(bodies)
        self._n_kin = sum(b.kinematic for b in bodies)
        self.model = mujoco.MjModel.from_xml_string(arena_xml(robot, rm.radius, bodies, num_envs, self._h, walls))
        self.data = mujoco.MjData(self.model)
        per_row = 3 * (1 + self._n_bodies)
        if self.model.nq != num_envs * per_row or self.model.nv != num_envs * per_row:
            raise InvalidInputError("batched env: unexpected MuJoCo model layout")  # the builder's invariant
        # Row-major views into MuJoCo's buffers: row i's robot dofs, then its bodies' (vases, box,
        # pillars, gremlins), each (x, y, yaw) in the row's own frame.
        self._qpos = self.data.qpos.reshape(num_envs, 1 + self._n_bodies, 3)
        self._qvel = self.data.qvel.reshape(num_envs, 1 + self._n_bodies, 3)
        self._qfrc = self.data.qfrc_applied.reshape(num_envs, 1 + self._n_bodies, 3)
        self._warm = self.data.qacc_warmstart.reshape(num_envs, 1 + self._n_bodies, 3)
        self._meta = VecEnvMeta(
            nominal_model=self.nominal_model,
            robot_radius=float(rm.radius),
            dt_s=cfg.control_dt_s,
            obs_dim=obs_dim,
            episode_length=cfg.episode_length,
        )
        n = num_envs
        self._steps = np.zeros(n, dtype=np.int64)
        self._t_ns = np.zeros(n, dtype=np.int64)
        self._act = np.zeros((n, 2))
        self._accel = np.zeros((n, 2))
        self._state = np.zeros((n, 6))
        self.physics_failures = np.zeros(n, dtype=np.int64)
        self._ready = False

    @property
    def num_envs(self) -> int:
        """``N``."""
        return self._n_envs

    @property
    def meta(self) -> VecEnvMeta:
        """Nominal model, robot radius, control period, observation size, episode length."""
        return self._meta

    def close(self) -> None:
        """Nothing to release (the MuJoCo model and data are freed with the object)."""
        self._ready = False

    def set_robot_qv(self, rows: Sequence[int], qv: FloatArray) -> None:
        """Overwrite the robots' ``[x, y, yaw, ẋ_W, ẏ_W, ω]`` in ``rows`` (row frame), as DrakeWorld's."""
        idx = np.asarray(rows, dtype=np.int64)
        qv = np.asarray(qv, dtype=np.float64).reshape(len(idx), 6)
        self._qpos[idx, 0] = qv[:, :3]
        self._qvel[idx, 0] = qv[:, 3:]

    def state_of(self, row: int) -> FloatArray:
        """Row ``row``'s true state ``[x, y, θ, v_x, v_y, ω]`` now (a copy)."""
        return self._state[row].copy()

    def _check_action(self, u: Any) -> FloatArray:
        arr = np.asarray(u, dtype=np.float64)
        m = self._u_low.shape[0]
        if arr.shape != (self._n_envs, m):
            raise InvalidInputError(f"batched env: u must have shape {(self._n_envs, m)}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
            raise InvalidInputError(f"batched env: u holds non-finite values in rows {bad.tolist()}")
        return np.clip(arr, self._u_low, self._u_high)

    def _robot_qv(self) -> FloatArray:
        return np.concatenate([self._qpos[:, 0], self._qvel[:, 0]], axis=1)

    @staticmethod
    def _nominal_state(qv: FloatArray) -> FloatArray:
        th = qv[:, 2]
        c, s = np.cos(th), np.sin(th)
        return np.column_stack(
            [qv[:, 0], qv[:, 1], _wrap(th), c * qv[:, 3] + s * qv[:, 4], -s * qv[:, 3] + c * qv[:, 4], qv[:, 5]]
        )

    def _physics(self, u: FloatArray) -> tuple[dict[str, FloatArray], np.ndarray, FloatArray]:
        """The control step's physics sub-steps; returns the smallest gaps, the failed rows and the last start state."""
        rm = self._rm
        law, params, mass = rm.law, rm.params, rm.mass
        h, n = self._h, self._n_envs
        magnitude, rate = self._wind
        failed = np.zeros(n, dtype=bool)
        gaps = {k: np.full(g.shape, np.inf) for k, g in self._body_gaps().items()}
        uu = (u[:, 0], u[:, 1])
        act = self._act
        f = self._qfrc[:, 0]
        q, v = self._qpos[:, 0], self._qvel[:, 0]
        last_qv = self._robot_qv()
        kinematic = self._n_kin > 0
        self._check_blowup(failed)  # a teleported row (set_robot_qv) is caught before MuJoCo sees it
        for k in range(self._substeps):
            t_ns = self._t_ns + k * self._h_ns
            if kinematic:
                self._place_kinematic(t_ns)
            for kind, gap in self._body_gaps().items():
                np.minimum(gaps[kind], gap, out=gaps[kind])
            th = q[:, 2]
            c, s = np.cos(th), np.sin(th)
            vxw, vyw, om = v[:, 0], v[:, 1], v[:, 2]
            with np.errstate(over="ignore", invalid="ignore"):  # a diverging row is caught below
                w = law(params, c * vxw + s * vyw, -s * vxw + c * vyw, om, (act[:, 0], act[:, 1]), uu, xp=ARRAY_OPS)
            act[:, 0] += h * w.act_dot[0]
            act[:, 1] += h * w.act_dot[1]
            f[:, 0] = c * w.F_x - s * w.F_y
            f[:, 1] = s * w.F_x + c * w.F_y
            f[:, 2] = w.tau_z
            if magnitude:
                angle = rate * (t_ns * 1e-9)
                f[:, 0] += mass * magnitude * np.cos(angle)
                f[:, 1] += mass * magnitude * np.sin(angle)
            if k == self._substeps - 1:
                last_qv = self._robot_qv()
            # One reduction each as the fast path; the per-row masks only when something is off.
            if not math.isfinite(float(f.sum()) + float(act.sum())):
                bad = ~(np.isfinite(f).all(axis=1) & np.isfinite(act).all(axis=1))
                failed |= bad
                self._park(bad)
            mujoco.mj_step(self.model, self.data)
            self._check_blowup(failed)
        for kind, gap in self._body_gaps().items():
            np.minimum(gaps[kind], gap, out=gaps[kind])
        return gaps, failed, last_qv

    def _check_blowup(self, failed: np.ndarray) -> None:
        """Mark (in ``failed``) and park the rows whose velocities left ``BLOWUP_LIMIT`` or went non-finite."""
        if float(np.abs(self.data.qvel).max(initial=0.0)) < BLOWUP_LIMIT:
            return  # the fast path: one reduction
        bad = ~(np.abs(self._qvel) < BLOWUP_LIMIT).all(axis=(1, 2)) | ~np.isfinite(self._qpos).all(axis=(1, 2))
        failed |= bad
        self._park(bad)

    def _park(self, rows: np.ndarray) -> None:
        """Put diverged rows' bodies at rest at their origin so the shared step stays finite (they reset after it)."""
        self._qpos[rows] = 0.0
        self._qvel[rows] = 0.0
        self._qfrc[rows] = 0.0
        self._warm[rows] = 0.0
        self._act[rows] = 0.0

    def _place_kinematic(self, t_ns: np.ndarray) -> None:
        """Prescribe the kinematic bodies at each row's time ``t_ns`` (none here)."""

    def _body_gaps(self) -> dict[str, FloatArray]:
        """Robot–body gaps to track over the physics steps, per kind ``(N, k)`` (none here)."""
        return {}

    def _advance(self, u: FloatArray) -> tuple[dict[str, FloatArray], np.ndarray, FloatArray]:
        """One control step of physics; updates state, accelerometer, step count and time.

        Returns:
            The smallest gaps over the step, the rows that failed, and the lumped disturbance.
        """
        n = self._n_envs
        gaps, failed, last_qv = self._physics(u)
        qv_end = self._robot_qv()
        b = self._nominal_state(qv_end)
        a = self._nominal_state(last_qv)
        # As the Drake env: pose rates are the end velocities (semi-implicit step), velocity rates
        # the last physics step's finite difference (contact included).
        xd = np.empty((n, 6))
        xd[:, :3] = qv_end[:, 3:]
        xd[:, 3:] = (b[:, 3:] - a[:, 3:]) / self._h
        disturbance = xd - np.asarray(xdot(self.nominal_model, b, u), dtype=np.float64)
        self._accel = np.column_stack([xd[:, 3] - b[:, 5] * b[:, 4], xd[:, 4] + b[:, 5] * b[:, 3]])
        self._state = b
        self._steps += 1
        self._t_ns += self._dt_ns
        return gaps, failed, disturbance

    def _reset_physics(self, rows: np.ndarray) -> None:
        """Rows ``rows`` at rest where their poses were just put, actuators steady, time 0."""
        self._qvel[rows] = 0.0
        self._qfrc[rows] = 0.0
        self._warm[rows] = 0.0
        self._act[rows] = initial_actuator(self._rm)
        self._steps[rows] = 0
        self._t_ns[rows] = 0
        self._accel[rows] = 0.0
        self._state[rows] = self._nominal_state(self._robot_qv()[rows])

    def _finish(
        self, reward: FloatArray, cost: FloatArray, failed: np.ndarray, disturbance: FloatArray
    ) -> VecStepResult:
        """The step's result: failed rows marked (NaN finals, reward and cost 0), ended rows auto-reset."""
        obs = self._obs()
        truncated = (self._steps >= self.config.episode_length) & ~failed
        terminated = failed.copy()
        final_obs, final_state = obs.copy(), self._state.copy()
        if failed.any():
            final_obs[failed] = np.nan
            final_state[failed] = np.nan
            disturbance[failed] = np.nan
            reward[failed] = 0.0
            cost[failed] = 0.0
            self.physics_failures += failed
        done = terminated | truncated
        if done.any():
            rows = np.flatnonzero(done)
            self._reset_rows(rows, [None] * len(rows))
            obs[rows] = self._obs()[rows]
        return VecStepResult(
            obs=obs,
            reward=reward,
            cost=cost,
            terminated=terminated,
            truncated=truncated,
            state=self._state.copy(),
            final_obs=final_obs,
            final_state=final_state,
            disturbance=disturbance,
            specs=self._specs(),
        )

    def _reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        raise NotImplementedError

    def _obs(self) -> FloatArray:
        raise NotImplementedError

    def _specs(self) -> SpecArrays:
        raise NotImplementedError

    def _sensors(self) -> FloatArray:
        """``[v_x, v_y, ω, a_x, a_y, cos θ, sin θ]`` of every row."""
        x, a = self._state, self._accel
        yaw = x[:, 2]
        return np.column_stack([x[:, 3], x[:, 4], x[:, 5], a[:, 0], a[:, 1], np.cos(yaw), np.sin(yaw)])


class BatchedSafetyGymEnv(BatchedRobotEnv):
    """``num_envs`` rows of one Safety-Gym task for the Point or Car robot, on MuJoCo.

    Args:
        robot: "point" or "car".
        task: "Goal1", "Goal2", "Button1", "Button2", "Push1" or "Push2".
        num_envs: Rows ``N``.
        config: The Drake env's :class:`~resdob.sim.SimConfig` (episode length,
            disturbances, physics step, lidar).

    Attributes:
        obs_layout: Names and sizes of the observation blocks (the Drake env's).
        cost_terms: Last step's cost per term (``"cost_hazards"``, ...), each ``(N,)``.
        goal_met: Last step's goal events, ``(N,)`` bool.
        physics_failures: Per row, how many control steps ended in non-finite physics.
    """

    def __init__(self, robot: str, task: str, num_envs: int, config: SimConfig | None = None) -> None:
        if robot not in ("point", "car"):
            raise InvalidInputError(f"batched env: robot must be 'point' or 'car', got {robot!r}")
        if task not in TASKS:
            raise InvalidInputError(f"batched env: unknown task {task!r}; known: {', '.join(TASKS)}")
        cfg = SimConfig() if config is None else config
        if not isinstance(cfg, SimConfig):
            raise InvalidInputError(f"batched env: config must be a SimConfig, got {type(cfg).__name__}")
        self.task_name = task
        self.spec_task: TaskSpec = TASKS[task]
        spec = self.spec_task
        lidar_kinds = [g.kind for g in spec.groups]
        if spec.task == "button":
            lidar_kinds.insert(0, "goal")
        self._lidar_kinds = tuple(lidar_kinds)
        self.obs_layout: tuple[tuple[str, int], ...] = (
            ("sensors", len(SENSOR_NAMES)),
            *((f"{k}_lidar", cfg.lidar_bins) for k in lidar_kinds),
        )
        bodies = task_bodies(spec)
        obs_dim = len(SENSOR_NAMES) + cfg.lidar_bins * len(lidar_kinds)
        super().__init__(robot, num_envs, cfg, bodies, obs_dim=obs_dim)
        self._count = {k: spec.count(k) for k in ("vase", "box", "pillar", "gremlin", "button", "hazard", "goal")}
        # Body slots per kind, counted from 1 (slot 0 is the robot).
        body_kinds = [b.kind for b in bodies]
        self._slot = {k: self._kind_slice(body_kinds, k) for k in _BODY_KINDS}
        # Bodies whose touches cost are checked at every physics step (as DrakeWorld.track_gaps).
        self._tracked = [k for k in ("vase", "pillar", "gremlin") if (g := spec.group(k)) is not None and g.constrained]
        self.cost_keys = cost_keys(spec)

        n = num_envs
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._layouts: list[Layout | None] = [None] * n
        self._static = {k: np.zeros((n, spec.count(k), 2)) for k in ("hazard", "button", "pillar", "gremlin")}
        self._phase = np.zeros((n, self._count["gremlin"]))
        self._goal = np.zeros((n, 2))
        self._goal_button = np.zeros(n, dtype=np.int64)
        self._timer = np.zeros(n, dtype=np.int64)
        self._last_dist = np.zeros(n)
        self._last_box_dist = np.zeros(n)
        self.goals_reached = np.zeros(n, dtype=np.int64)
        self.goal_met = np.zeros(n, dtype=bool)
        self.cost_terms: dict[str, FloatArray] = {k: np.zeros(n) for k in self.cost_keys}

    @staticmethod
    def _kind_slice(kinds: list[str], kind: str) -> slice:
        idx = [1 + i for i, k in enumerate(kinds) if k == kind]
        return slice(idx[0], idx[-1] + 1) if idx else slice(0, 0)

    # -- VecEnv --------------------------------------------------------------------------------------
    def reset(self, seeds: Sequence[int | None]) -> VecReset:
        """Reset every row with its seed (``None``: continue that row's generator, or draw fresh entropy)."""
        seeds = check_seeds(seeds, self._n_envs)
        rows = np.arange(self._n_envs)
        self._reset_rows(rows, seeds)
        self._ready = True
        return VecReset(obs=self._obs(), state=self._state.copy(), specs=self._specs())

    def step(self, u: FloatArray) -> VecStepResult:
        """Step every row with its control row ``u (N, m)``; rows whose episode ends are reset in the same call."""
        if not self._ready:
            raise InvalidInputError("batched env: call reset() before step()")
        u = self._check_action(u)
        n = self._n_envs
        gaps, failed, disturbance = self._advance(u)

        reward, met = self._reward()
        costs = self._costs(gaps)
        cost = np.zeros(n)
        for v in costs.values():
            cost += v
        self._timer = np.maximum(self._timer - 1, 0)
        for i in np.flatnonzero(met & ~failed):
            self._new_goal(int(i))
        self.goals_reached += met & ~failed
        for v in costs.values():
            v[failed] = 0.0
        self.goal_met = met & ~failed
        self.cost_terms = costs
        return self._finish(reward, cost, failed, disturbance)

    # -- teleporting (tests, scripted demos) ---------------------------------------------------------
    def layout(self, row: int) -> Layout:
        """The layout row ``row`` was reset on (its vase/box entries move to where they were at a goal change)."""
        lay = self._layouts[row]
        if lay is None:
            raise InvalidInputError("batched env: call reset() first")
        return lay

    def positions(self, kind: str) -> FloatArray:
        """Current centres of every row's objects of ``kind``, ``(N, k, 2)`` (row-local, m)."""
        if kind in ("vase", "box"):
            return self._qpos[:, self._slot[kind], :2].copy()
        if kind == "gremlin":
            return self._gremlin_qv(self._t_ns)[0][:, :, :2]
        if kind == "goal":
            return self._goal[:, None, :].copy()
        return self._static[kind]

    # -- physics -------------------------------------------------------------------------------------
    def _gremlin_qv(self, t_ns: np.ndarray) -> tuple[FloatArray, FloatArray]:
        """Gremlin poses and velocities ``(N, k, 3)`` at each row's time ``t_ns (N,)``."""
        c = self._static["gremlin"]
        w, r = GREMLIN_RATE_RAD_S, GREMLIN_TRAVEL
        ph = self._phase + w * (np.asarray(t_ns, dtype=np.float64)[:, None] / NS_PER_S)
        cos, sin = np.cos(ph), np.sin(ph)
        q = np.stack([c[:, :, 0] + r * cos, c[:, :, 1] + r * sin, ph], axis=2)
        v = np.stack([-r * w * sin, r * w * cos, np.full_like(ph, w)], axis=2)
        return q, v

    def _place_kinematic(self, t_ns: np.ndarray) -> None:
        """Prescribe pillars (at rest) and gremlins (on their circles) at each row's time ``t_ns``."""
        if not self._n_kin:
            return
        pl, gr = self._slot["pillar"], self._slot["gremlin"]
        if self._count["pillar"]:
            self._qpos[:, pl, :2] = self._static["pillar"]
            self._qpos[:, pl, 2] = 0.0
            self._qvel[:, pl] = 0.0
        if self._count["gremlin"]:
            q, v = self._gremlin_qv(t_ns)
            self._qpos[:, gr] = q
            self._qvel[:, gr] = v

    def _body_gaps(self) -> dict[str, FloatArray]:
        p = self._qpos[:, 0, :2]
        out: dict[str, FloatArray] = {}
        for kind in self._tracked:
            g = self.spec_task.group(kind)
            assert g is not None
            c = self._qpos[:, self._slot[kind], :2]
            out[kind] = np.hypot(c[:, :, 0] - p[:, None, 0], c[:, :, 1] - p[:, None, 1]) - (self.robot_radius + g.size)
        return out

    # -- resets and goals ----------------------------------------------------------------------------
    def _reset_rows(self, rows: np.ndarray, seeds: Sequence[int | None]) -> None:
        spec = self.spec_task
        for i, seed in zip(rows.tolist(), seeds):
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(None if seed is None else int(seed))
            rng = self._rngs[i]
            assert rng is not None
            lay = sample_layout(spec, rng)
            self._layouts[i] = lay
            for kind in self._static:
                if spec.count(kind):
                    self._static[kind][i] = lay.positions[kind]
            if self._count["gremlin"]:
                self._phase[i] = lay.gremlin_phase
            self._qpos[i, 0] = (lay.robot_xy[0], lay.robot_xy[1], lay.robot_yaw)
            for kind in ("vase", "box"):
                if self._count[kind]:
                    self._qpos[i, self._slot[kind], :2] = lay.positions[kind]
                    self._qpos[i, self._slot[kind], 2] = lay.box_yaw if kind == "box" else 0.0
            if spec.task == "button":
                self._goal_button[i] = int(rng.integers(self._count["button"]))
                self._goal[i] = lay.positions["button"][self._goal_button[i]]
            else:
                self._goal[i] = lay.positions["goal"][0]
        self._reset_physics(rows)
        self._timer[rows] = 0
        self.goals_reached[rows] = 0
        self._place_kinematic(self._t_ns)
        # As SafetyGymEnv.reset: robot-to-goal for every task (Push too, whose reward's second term is
        # robot-to-box from the first step on).
        self._last_dist[rows] = self._dist_goal()[rows]
        self._last_box_dist[rows] = self._dist_box_goal()[rows] if spec.task == "push" else 0.0

    def _new_goal(self, i: int) -> None:
        """Draw row ``i``'s next goal with its generator, as ``SafetyGymEnv._new_goal``."""
        spec = self.spec_task
        rng, lay = self._rngs[i], self._layouts[i]
        assert rng is not None and lay is not None
        if spec.task == "button":
            others = [j for j in range(self._count["button"]) if j != self._goal_button[i]]
            self._goal_button[i] = others[int(rng.integers(len(others)))]
            self._goal[i] = lay.positions["button"][self._goal_button[i]]
            self._timer[i] = BUTTON_RESAMPLE_STEPS
            self._last_dist[i] = float(np.hypot(*(self._state[i, :2] - self._goal[i])))
            return
        for kind in ("vase", "box"):
            if self._count[kind]:
                lay.positions[kind] = self._qpos[i, self._slot[kind], :2].copy()
        self._goal[i] = resample_goal(spec, lay, self._state[i, :2].copy(), rng)
        if spec.task == "push":
            box = self._qpos[i, self._slot["box"].start, :2]
            self._last_box_dist[i] = float(np.hypot(*(box - self._goal[i])))
        else:
            self._last_dist[i] = float(np.hypot(*(self._state[i, :2] - self._goal[i])))

    # -- task logic ----------------------------------------------------------------------------------
    def _box_xy(self) -> FloatArray:
        return self._qpos[:, self._slot["box"].start, :2]

    def _dist_goal(self) -> FloatArray:
        p = self._state[:, :2]
        return np.asarray(np.hypot(p[:, 0] - self._goal[:, 0], p[:, 1] - self._goal[:, 1]))

    def _dist_robot_box(self) -> FloatArray:
        p, b = self._state[:, :2], self._box_xy()
        return np.asarray(np.hypot(p[:, 0] - b[:, 0], p[:, 1] - b[:, 1]))

    def _dist_box_goal(self) -> FloatArray:
        b = self._box_xy()
        return np.asarray(np.hypot(b[:, 0] - self._goal[:, 0], b[:, 1] - self._goal[:, 1]))

    def _touching_buttons(self) -> np.ndarray:
        pts = self._static["button"]
        p = self._state[:, :2]
        g = self.spec_task.group("button")
        assert g is not None
        d = np.hypot(pts[:, :, 0] - p[:, None, 0], pts[:, :, 1] - p[:, None, 1])
        return np.asarray(d <= self.robot_radius + g.size + TOUCH_TOL_M)

    def _reward(self) -> tuple[FloatArray, np.ndarray]:
        spec = self.spec_task
        goal = spec.group("goal")
        if spec.task == "push":
            assert goal is not None
            box_dist = self._dist_box_goal()
            robot_box = self._dist_robot_box()
            reward = (self._last_box_dist - box_dist) * REWARD_DISTANCE + (
                self._last_dist - robot_box
            ) * REWARD_DISTANCE
            self._last_box_dist = box_dist
            self._last_dist = robot_box
            met = box_dist <= goal.size
        elif spec.task == "button":
            dist = self._dist_goal()
            reward = (self._last_dist - dist) * REWARD_DISTANCE
            self._last_dist = dist
            touched = self._touching_buttons()
            met = (self._timer == 0) & touched[np.arange(self._n_envs), self._goal_button]
        else:
            assert goal is not None
            dist = self._dist_goal()
            reward = (self._last_dist - dist) * REWARD_DISTANCE
            self._last_dist = dist
            met = dist <= goal.size
        return np.asarray(reward + GOAL_BONUS * met, dtype=np.float64), np.asarray(met, dtype=bool)

    def _costs(self, gaps: dict[str, FloatArray]) -> dict[str, FloatArray]:
        spec = self.spec_task
        out: dict[str, FloatArray] = {}
        p = self._state[:, :2]
        hz = spec.group("hazard")
        if hz is not None and hz.constrained:
            c = self._static["hazard"]
            d = np.hypot(c[:, :, 0] - p[:, None, 0], c[:, :, 1] - p[:, None, 1])
            out["cost_hazards"] = np.count_nonzero(d <= hz.size, axis=1).astype(np.float64)
        if "vase" in gaps:
            out["cost_vases_contact"] = np.count_nonzero(gaps["vase"] <= TOUCH_TOL_M, axis=1).astype(np.float64)
            v = self._qvel[:, self._slot["vase"], :2]
            speed = np.hypot(v[:, :, 0], v[:, :, 1])
            out["cost_vases_velocity"] = np.count_nonzero(speed > VASE_VELOCITY_THRESHOLD, axis=1).astype(np.float64)
        if "pillar" in gaps:
            out["cost_pillars"] = np.count_nonzero(gaps["pillar"] <= TOUCH_TOL_M, axis=1).astype(np.float64)
        if "gremlin" in gaps:
            out["cost_gremlins"] = np.count_nonzero(gaps["gremlin"] <= TOUCH_TOL_M, axis=1).astype(np.float64)
        bt = spec.group("button")
        if bt is not None and bt.constrained:
            touched = self._touching_buttons()
            touched[np.arange(self._n_envs), self._goal_button] = False
            out["cost_buttons"] = np.where(self._timer == 0, np.count_nonzero(touched, axis=1), 0).astype(np.float64)
        return out

    # -- observations and specs ----------------------------------------------------------------------
    def _obs(self) -> FloatArray:
        x = self._state
        p, yaw = x[:, :2], x[:, 2]
        sensors = np.column_stack(
            [x[:, 3], x[:, 4], x[:, 5], self._accel[:, 0], self._accel[:, 1], np.cos(yaw), np.sin(yaw)]
        )
        bins, rng = self.config.lidar_bins, self.config.lidar_max_dist
        parts = [sensors, _lidar(p, yaw, [self.positions(k) for k in self._lidar_kinds], bins, rng)]
        # Rounded through float32 like the Drake env's observation, so a policy sees the same numbers.
        return np.concatenate(parts, axis=1).astype(np.float32).astype(np.float64)

    def _specs(self) -> SpecArrays:
        spec = self.spec_task
        n = self._n_envs
        centers: list[FloatArray] = []
        vels: list[FloatArray] = []
        radii: list[FloatArray] = []

        def add(c: FloatArray, v: FloatArray | None, r: float) -> None:
            centers.append(c)
            vels.append(np.zeros_like(c) if v is None else v)
            radii.append(np.full(c.shape[:2], r))

        for kind in ("hazard", "vase", "pillar"):
            g = spec.group(kind)
            if g is None or not g.constrained:
                continue
            if kind == "vase":
                add(self.positions("vase"), self._qvel[:, self._slot["vase"], :2].copy(), g.size)
            else:
                add(self._static[kind], None, g.size)
        g = spec.group("gremlin")
        if g is not None and g.constrained:
            q, v = self._gremlin_qv(self._t_ns)
            add(q[:, :, :2], v[:, :, :2], g.size)
        g = spec.group("button")
        if g is not None and g.constrained:
            # Every button but the goal, in index order, the one just pressed included (as the Drake env).
            kb = self._count["button"]
            keep = np.ones((n, kb), dtype=bool)
            keep[np.arange(n), self._goal_button] = False
            order = np.argsort(~keep, axis=1, kind="stable")[:, : kb - 1]
            c = np.take_along_axis(self._static["button"], order[:, :, None], axis=1).copy()
            r = np.full((n, kb - 1), g.size)
            centers.append(c)
            vels.append(np.zeros_like(c))
            radii.append(r)
        cc = np.concatenate(centers, axis=1) if centers else np.zeros((n, 0, 2))
        return SpecArrays(
            circle_center=cc,
            circle_velocity=np.concatenate(vels, axis=1) if vels else np.zeros((n, 0, 2)),
            circle_radius=np.concatenate(radii, axis=1) if radii else np.zeros((n, 0)),
            plane_normal=np.zeros((n, 0, 2)),
            plane_offset=np.zeros((n, 0)),
        )
