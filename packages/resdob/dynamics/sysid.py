"""System identification of the nominal models' parameters by least squares.

As the paper does offline: drive the plant with seeded random piecewise-
constant commands, record states at a fixed sample period, and fit the nominal
parameters to the recorded transitions. The fit is separable:

* speed row ``v̇_x = a·c − b·v_x`` (``c`` the speed command, or ``c_l + c_r``
  for the Car): with a zero-order-hold command this is exactly
  ``v_{k+1} = e^{−b·dt}·v_k + (1 − e^{−b·dt})·(a/b)·c_k``; ``(a, b)`` are
  fitted by nonlinear least squares on that one-step prediction (started
  from the linear regression of the discrete form), so samples with different
  ``dt`` are fine;
* yaw row, linear in ``k_omega``: ``Δθ = k_omega·c_ω·dt`` (Point),
  ``k_omega·(c_r − c_l)·dt`` (Car), ``k_omega·s·∫v_x`` (F1/10, trapezoid of
  the measured speeds), solved in closed form.

``python -m resdob.dynamics point`` prints the fit.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.core import InvalidInputError, TransitionBatch, seconds_to_ns
from resdob.dynamics.disturbances import Wind
from resdob.dynamics.nominal import CarNominal, F110Nominal, PointNominal
from resdob.dynamics.plants import PLANTS, ROBOTS

NOMINALS: dict[str, type] = {"point": PointNominal, "car": CarNominal, "f110": F110Nominal}


@dataclass(frozen=True)
class SysIdResult:
    """Fitted nominal parameters and how well they explain the data.

    Attributes:
        robot: Robot name.
        params: ``{"k_v1": …, "k_v2": …, "k_omega": …}`` in the nominal model's convention.
        nominal: The nominal model built from ``params`` (other fields default).
        rmse_v: RMS one-step error of the speed prediction (m/s).
        rmse_theta: RMS one-step error of the yaw prediction (rad).
        samples: Number of transitions used.
    """

    robot: str
    params: dict[str, float]
    nominal: Any
    rmse_v: float
    rmse_theta: float
    samples: int

    def format(self) -> str:
        """One human-readable block (what the CLI prints)."""
        vals = ", ".join(f"{k}={v:.4g}" for k, v in self.params.items())
        return (
            f"{self.robot}: {vals}  (n={self.samples}, rmse v_x {self.rmse_v:.3g} m/s, "
            f"rmse theta {self.rmse_theta:.3g} rad)"
        )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _speed_input(robot: str, u: np.ndarray) -> np.ndarray:
    return u[:, 0] + u[:, 1] if robot == "car" else u[:, 0]


def _fit_speed(v: np.ndarray, c: np.ndarray, v_next: np.ndarray, dt: np.ndarray) -> tuple[float, float, float]:
    """Fit ``v̇ = a·c − b·v``; returns ``(a, b, rmse)``."""
    from scipy.optimize import least_squares  # imported here: keeps `import resdob.dynamics` light

    design = np.column_stack([v, c])
    if np.linalg.matrix_rank(design) < 2:
        raise InvalidInputError("identify: speed data not exciting enough (need varied commands and speeds)")
    dt0 = float(np.median(dt))
    (alpha, beta), *_ = np.linalg.lstsq(design, v_next, rcond=None)
    alpha = float(np.clip(alpha, 1e-6, 1 - 1e-9))
    b0 = -math.log(alpha) / dt0
    a0 = max(float(beta) / (1.0 - alpha) * b0, 1e-6)

    def resid(z: np.ndarray) -> np.ndarray:
        a, b = np.exp(z)
        e = np.exp(-b * dt)
        return e * v + (1.0 - e) * (a / b) * c - v_next

    sol = least_squares(resid, np.log([a0, b0]), method="lm")
    a, b = (float(t) for t in np.exp(sol.x))
    return a, b, float(np.sqrt(np.mean(sol.fun**2)))


def identify_from_transitions(robot: str, batch: TransitionBatch) -> SysIdResult:
    """Fit ``robot``'s nominal parameters to recorded transitions.

    Args:
        robot: "point", "car" or "f110".
        batch: States/controls in the nominal layout, ``dt_s`` per transition.

    Raises:
        InvalidInputError: Unknown robot, wrong dimensions, or data that cannot
            identify the parameters (e.g. no turning commands).
    """
    if robot not in ROBOTS:
        raise InvalidInputError(f"identify: unknown robot {robot!r}; known: {', '.join(ROBOTS)}")
    x, u, xn = (np.asarray(a, dtype=np.float64) for a in (batch.x, batch.u, batch.x_next))
    dt = np.asarray(batch.dt_s, dtype=np.float64)
    if x.shape[1] != 6 or u.shape[1] != 2:
        raise InvalidInputError(f"identify: need 6 states and 2 controls, got {x.shape[1]} and {u.shape[1]}")
    if len(x) < 10:
        raise InvalidInputError(f"identify: need at least 10 transitions, got {len(x)}")
    a, b, rmse_v = _fit_speed(x[:, 3], _speed_input(robot, u), xn[:, 3], dt)
    dtheta = _wrap(xn[:, 2] - x[:, 2])
    if robot == "point":
        reg = u[:, 1] * dt
    elif robot == "car":
        reg = (u[:, 1] - u[:, 0]) * dt
    else:
        reg = u[:, 1] * 0.5 * (x[:, 3] + xn[:, 3]) * dt
    denom = float(reg @ reg)
    if denom <= 1e-12:
        raise InvalidInputError("identify: yaw data not exciting enough (no turning commands)")
    k_omega = float(reg @ dtheta) / denom
    rmse_theta = float(np.sqrt(np.mean((k_omega * reg - dtheta) ** 2)))
    if k_omega <= 0:
        raise InvalidInputError(f"identify: fitted k_omega = {k_omega:.3g} ≤ 0; data inconsistent with the model")
    if robot == "car":
        params = {"k_v1": b, "k_v2": a / b, "k_omega": k_omega}
    else:
        params = {"k_v1": a / b, "k_v2": b, "k_omega": k_omega}
    nominal = NOMINALS[robot](**params)
    return SysIdResult(robot, params, nominal, rmse_v, rmse_theta, len(x))


def excitation(
    robot: str, n_steps: int, dt_s: float, seed: int, hold_s: tuple[float, float] = (1.0, 3.0)
) -> np.ndarray:
    """Seeded piecewise-constant random commands inside the nominal control box, shape ``(n_steps, 2)``."""
    bounds = NOMINALS[robot]().control_bounds
    rng = np.random.default_rng(seed)
    out = np.empty((n_steps, 2))
    k = 0
    while k < n_steps:
        hold = max(1, round(rng.uniform(*hold_s) / dt_s))
        out[k : k + hold] = rng.uniform(bounds.lower_array, bounds.upper_array)
        k += hold
    return out


def rollout(plant: Any, commands: np.ndarray, dt_s: float, x0: np.ndarray | None = None) -> TransitionBatch:
    """Run ``plant`` under ``commands`` (one per sample) and record the transitions."""
    dt_ns = seconds_to_ns(dt_s)
    plant.reset(np.zeros(6) if x0 is None else x0)
    xs = [plant.state]
    for u in commands:
        xs.append(plant.step(u, dt_ns))
    states = np.asarray(xs)
    return TransitionBatch(x=states[:-1], u=np.asarray(commands), x_next=states[1:], dt_s=np.full(len(commands), dt_s))


def identify(
    robot: str,
    *,
    duration_s: float = 60.0,
    dt_s: float = 0.02,
    seed: int = 0,
    plant: Any | None = None,
    wind: Wind | None = None,
    data: TransitionBatch | None = None,
) -> SysIdResult:
    """Identify ``robot``'s nominal parameters.

    With ``data``, fit those transitions; otherwise roll out ``plant`` (default:
    the robot's plant with default config and ``wind``) for ``duration_s`` under
    seeded random commands sampled every ``dt_s`` and fit that.
    """
    if data is None:
        if robot not in ROBOTS:
            raise InvalidInputError(f"identify: unknown robot {robot!r}; known: {', '.join(ROBOTS)}")
        if not (duration_s > 0 and dt_s > 0 and duration_s / dt_s >= 10):
            raise InvalidInputError(f"identify: need duration_s ≥ 10·dt_s > 0, got {duration_s}, {dt_s}")
        plant = plant if plant is not None else PLANTS[robot](wind=wind)
        commands = excitation(robot, round(duration_s / dt_s), dt_s, seed)
        data = rollout(plant, commands, dt_s)
    return identify_from_transitions(robot, data)


def nominal_rollout(nominal: Any, commands: np.ndarray, dt_s: float, x0: np.ndarray | None = None, substeps: int = 5):
    """Integrate a nominal model (RK4, ``substeps`` per sample) under ``commands``; synthetic sysid data."""
    from resdob.core import xdot

    x = np.zeros(6) if x0 is None else np.asarray(x0, dtype=np.float64).copy()
    h = dt_s / substeps
    xs = [x.copy()]
    for u in commands:
        for _ in range(substeps):
            k1 = xdot(nominal, x, u)
            k2 = xdot(nominal, x + 0.5 * h * k1, u)
            k3 = xdot(nominal, x + 0.5 * h * k2, u)
            k4 = xdot(nominal, x + h * k3, u)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        xs.append(x.copy())
    states = np.asarray(xs)
    states[:, 2] = _wrap(states[:, 2])
    return TransitionBatch(x=states[:-1], u=np.asarray(commands), x_next=states[1:], dt_s=np.full(len(commands), dt_s))


CLI_HELP = "Identify the nominal models' parameters from plant rollouts (least squares) and print them."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the identification flags (for ``python -m resdob.dynamics`` and a ``resdob`` subcommand)."""
    parser.add_argument("robots", nargs="*", help=f"robots to identify, of {', '.join(ROBOTS)} (default: all)")
    parser.add_argument("--duration-s", type=float, default=60.0, help="rollout length per robot (s)")
    parser.add_argument("--dt-s", type=float, default=0.02, help="sample period of the recorded data (s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random excitation")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Fit every robot in ``args.robots`` (all when empty), print one line each, return the fits.

    Raises:
        InvalidInputError: Unknown robot or bad durations.
    """
    unknown = [r for r in args.robots if r not in ROBOTS]
    if unknown:
        raise InvalidInputError(f"identify: unknown robot(s) {unknown}; known: {', '.join(ROBOTS)}")
    fits: dict[str, Any] = {}
    for robot in args.robots or ROBOTS:
        fit = identify(robot, duration_s=args.duration_s, dt_s=args.dt_s, seed=args.seed)
        print(fit.format())
        fits[robot] = {**fit.params, "rmse_v": fit.rmse_v, "rmse_theta": fit.rmse_theta, "samples": fit.samples}
    return {"fits": fits}


def main(argv: list[str] | None = None) -> int:
    """``python -m resdob.dynamics [robots] [--duration-s …]``: print the fits."""
    parser = argparse.ArgumentParser(prog="python -m resdob.dynamics", description=CLI_HELP)
    configure(parser)
    args = parser.parse_args(argv)
    try:
        run(args)
    except InvalidInputError as err:
        parser.error(str(err))
    return 0


def physical_nominal(robot: str, params: Any | None = None) -> Any:
    """The nominal model whose parameters follow analytically from the plant physics.

    "Exact parameters" in the no-slip, no-lag, unsaturated limit: Point
    ``k_v2 = k_drive + drag/mass``, ``k_v1 = v_max·k_drive/k_v2``,
    ``k_omega = omega_max``; Car ``k_v2 = r·w_max/2``, ``k_omega = r·w_max/track``,
    ``k_v1 = k_motor/(J_w + r²·mass/2)`` (the wheel-servo pole with the body's
    inertia reflected through rigid tyres); F1/10 ``k_v1 = 1``,
    ``k_v2 = k_speed``, ``k_omega = 1/wheelbase``.
    """
    from resdob.dynamics.forces import CarParams, F110Params, PointParams

    if robot == "point":
        p = params if params is not None else PointParams()
        k_v2 = p.k_drive + p.drag / p.mass
        return PointNominal(k_v1=p.v_max * p.k_drive / k_v2, k_v2=k_v2, k_omega=p.omega_max)
    if robot == "car":
        c = params if params is not None else CarParams()
        r = c.wheel_radius
        return CarNominal(
            k_v1=c.k_motor / (c.wheel_inertia + r * r * c.mass / 2),
            k_v2=r * c.w_max / 2,
            k_omega=r * c.w_max / c.track,
        )
    if robot == "f110":
        f = params if params is not None else F110Params()
        return F110Nominal(k_v1=1.0, k_v2=f.k_speed, k_omega=1.0 / f.wheelbase, steer_max=f.steer_max)
    raise InvalidInputError(f"physical_nominal: unknown robot {robot!r}; known: {', '.join(ROBOTS)}")


def with_params(nominal: Any, params: dict[str, float]) -> Any:
    """``nominal`` with ``params`` replaced (for applying a fit to a configured model)."""
    return dataclasses.replace(nominal, **params)
