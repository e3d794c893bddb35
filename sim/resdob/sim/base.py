"""What every resdob env shares: the robot in a Drake world, disturbances, info.

Subclasses (the Safety-Gym tasks, the F1/10 arena) say what is in the world
and how reward, cost and observations are computed; this class drives the
robot through its force law, applies the wind, advances Drake, and reports the
true state and the true lumped disturbance against the env's nominal model.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import gymnasium as gym
import numpy as np

from resdob.core import (
    NS_PER_S,
    ControlAffineModel,
    FloatArray,
    InvalidInputError,
    SafetyContext,
    SafetySpec,
    SafetyStep,
    seconds_to_ns,
)
from resdob.dynamics.disturbances import ModelError, Wind, lumped_disturbance
from resdob.sim.config import SimConfig
from resdob.sim.robots import RobotModel, initial_actuator, make_robot
from resdob.sim.world import BodySpec, DrakeWorld, Prescribe, WallSpec


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def build_config(config: SimConfig | None, overrides: dict[str, Any]) -> SimConfig:
    """``config`` (or the default) with the keyword ``overrides`` applied.

    Raises:
        InvalidInputError: Unknown keyword or invalid value.
    """
    base = config if config is not None else SimConfig()
    if not isinstance(base, SimConfig):
        raise InvalidInputError(f"config must be a SimConfig, got {type(base).__name__}")
    names = {f.name for f in dataclasses.fields(SimConfig)}
    unknown = set(overrides) - names
    if unknown:
        raise InvalidInputError(f"unknown env options {sorted(unknown)}; SimConfig fields: {sorted(names)}")
    return dataclasses.replace(base, **overrides) if overrides else base


class _Truth:
    """The state and finite-difference derivative over the last physics step, as a plant view."""

    def __init__(self, x: FloatArray, xdot: FloatArray) -> None:
        self.state = x
        self._xdot = xdot

    def state_derivative(self, u: FloatArray) -> FloatArray:
        del u
        return self._xdot


class ResdobEnv(gym.Env):
    """Base of every resdob env (not registered itself).

    Attributes exposed for the safety stack (``env.unwrapped``): ``robot``,
    ``nominal_model`` (the identified nominal with the configured model error),
    ``robot_radius`` (m), ``dt`` (s), ``dt_ns``, ``config``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}  # noqa: RUF012 - gymnasium's own convention

    def __init__(
        self,
        robot: str,
        config: SimConfig | None = None,
        *,
        bodies: tuple[BodySpec, ...] = (),
        walls: tuple[WallSpec, ...] = (),
        render_mode: str | None = None,
        overrides: dict[str, Any] | None = None,
    ) -> None:
        self.config = build_config(config, overrides or {})
        if render_mode == "human":
            raise InvalidInputError(
                f"{type(self).__name__} draws rgb_array frames; for a window use "
                "gymnasium.make(ENV_ID, render_mode='human') (needs pygame) or wrap an rgb_array env in "
                "gymnasium.wrappers.HumanRendering"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidInputError(
                f"render_mode must be None, 'rgb_array' or (through gymnasium.make) 'human', got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.robot_model: RobotModel = make_robot(robot)
        self.robot: str = robot
        self.robot_radius: float = self.robot_model.radius
        self.dt: float = self.config.control_dt_s
        self.dt_ns: int = seconds_to_ns(self.dt)
        self._h = self.config.physics_dt_s
        fraction = self.config.resolved_model_error()
        identified = self.robot_model.nominal
        self.identified_model: ControlAffineModel = identified
        self.nominal_model: ControlAffineModel = (
            ModelError(fraction, self.config.model_error_seed).apply(identified) if fraction > 0 else identified
        )
        magnitude, rate = self.config.resolved_wind(robot)
        self.wind = Wind(magnitude, rate, 0.0)
        bounds = self.nominal_model.control_bounds
        self.action_space = gym.spaces.Box(
            low=bounds.lower_array.astype(np.float32), high=bounds.upper_array.astype(np.float32), dtype=np.float32
        )
        self._u_low, self._u_high = bounds.lower_array, bounds.upper_array
        self.world = DrakeWorld(self.robot_model.body, bodies, walls, time_step=self._h)
        self._act: tuple[float, ...] = (0.0,) * self.robot_model.act_dim
        self._u = (0.0, 0.0)
        self._last_qv = np.zeros(6)
        self._state = np.zeros(6)
        self._disturbance = np.zeros(6)
        self._accel_B = np.zeros(2)
        self._steps = 0
        self._t_ns = 0
        self._trail: list[tuple[float, float, bool]] = []
        self._intervened = False

    # -- physics -------------------------------------------------------------------------------------
    def _robot_force(self, qv: FloatArray, t: float) -> tuple[float, float, float]:
        """Generalized force on the robot's (x, y, yaw) dofs for one physics step; advances the actuators."""
        _, _, th, vxw, vyw, om = qv.tolist()
        c, s = math.cos(th), math.sin(th)
        rm = self.robot_model
        fx, fy, tau, act_dot = rm.law(rm.params, c * vxw + s * vyw, -s * vxw + c * vyw, om, self._act, self._u)
        h = self._h
        self._act = tuple(a + h * da for a, da in zip(self._act, act_dot))
        ax, ay = self.wind.acceleration_xy(round(t * NS_PER_S))
        self._last_qv = qv
        m = rm.mass
        return (c * fx - s * fy + m * ax, s * fx + c * fy + m * ay, tau)

    def _prescribe(self) -> Prescribe | None:
        return None

    def _nominal(self, qv: FloatArray) -> FloatArray:
        th = float(qv[2])
        c, s = math.cos(th), math.sin(th)
        return np.array([qv[0], qv[1], _wrap(th), c * qv[3] + s * qv[4], -s * qv[3] + c * qv[4], qv[5]])

    def _advance(self, u: FloatArray) -> None:
        self._u = (float(u[0]), float(u[1]))
        x_end = self.world.step(self._robot_force, self.config.substeps, self._prescribe())
        qv_end = self.world.robot_qv(x_end)
        self._plant_x = x_end
        a = self._nominal(self._last_qv)
        b = self._nominal(qv_end)
        # Drake's discrete step is symplectic (q⁺ = q + h·v⁺), so the pose rates at the
        # end state are its velocities, and the velocity rates are the last step's
        # finite difference (the forces it applied, contact included).
        xdot = np.empty(6)
        xdot[:3] = qv_end[3:6]
        xdot[3:] = (b[3:] - a[3:]) / self._h
        self._disturbance = lumped_disturbance(self.nominal_model, _Truth(b, xdot), np.asarray(self._u))
        # What an accelerometer on the body reads: a_B = v̇_B + ω × v_B.
        self._accel_B = np.array([xdot[3] - b[5] * b[4], xdot[4] + b[5] * b[3]])
        self._state = b
        self._steps += 1
        self._t_ns += self.dt_ns

    def _reset_robot(self, robot_q: FloatArray, body_q: FloatArray) -> None:
        self.world.reset(robot_q, body_q)
        self._plant_x = self.world.state()
        self._act = tuple(initial_actuator(self.robot_model))
        self._u = (0.0, 0.0)
        self._state = self._nominal(self.world.robot_qv(self._plant_x))
        self._disturbance = np.zeros(6)
        self._accel_B = np.zeros(2)
        self._steps = 0
        self._t_ns = 0
        self._trail = [(float(self._state[0]), float(self._state[1]), False)]
        self._intervened = False

    def _check_action(self, action: Any) -> FloatArray:
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != self.action_space.shape:
            raise InvalidInputError(
                f"{type(self).__name__}: action must have shape {self.action_space.shape}, got {u.shape}"
            )
        if not np.all(np.isfinite(u)):
            raise InvalidInputError(f"{type(self).__name__}: action holds non-finite values: {u!r}")
        return np.clip(u, self._u_low, self._u_high)

    # -- sensors, info -------------------------------------------------------------------------------
    def _robot_sensors(self) -> FloatArray:
        """``[v_x, v_y, ω, a_x, a_y, cos θ, sin θ]``: velocimeter, gyro, accelerometer, compass."""
        x = self._state
        return np.array(
            [x[3], x[4], x[5], self._accel_B[0], self._accel_B[1], math.cos(x[2]), math.sin(x[2])], dtype=np.float64
        )

    def _specs(self) -> tuple[SafetySpec, ...]:
        raise NotImplementedError

    def _base_info(self, cost: float) -> dict[str, Any]:
        """The safety stack's record (:class:`~resdob.core.SafetyStep`) as ``info`` entries, plus ``t_ns``."""
        step = SafetyStep(
            state=self._state.copy(),
            context=SafetyContext(specs=self._specs(), t_ns=self._t_ns),
            cost=float(cost),
            disturbance=self._disturbance.copy(),
        )
        return {**step.to_info(), "t_ns": int(self._t_ns)}

    # -- filter overlay ------------------------------------------------------------------------------
    def mark_intervention(self, intervened: bool) -> None:
        """Tell the renderer that the safety filter changed the action about to be stepped.

        Call it before :meth:`step`; the robot's trail point after that step is
        drawn red, and the robot gets a red ring while the flag is set.
        """
        self._intervened = bool(intervened)

    def _record_trail(self) -> None:
        self._trail.append((float(self._state[0]), float(self._state[1]), self._intervened))
        if len(self._trail) > 4000:
            del self._trail[: len(self._trail) - 4000]
