"""Forward invariance by falsification: try hard to drive the closed loop out of the safe set.

A :class:`FalsificationCase` is everything one closed-loop run needs — robot,
initial state, obstacle layout, wind, the (adversarial) RL actions and which
filter — as plain numbers, so a failing case found by the search is written to
JSON and replayed bit-for-bit by :func:`replay` (every part is deterministic:
the plant, the observer, the filter and the integer-ns clock).

:func:`simulate` runs Algorithm 1's inner loop on the project's own parts: the
high-fidelity plant (:mod:`resdob.dynamics`), the disturbance observer
(:mod:`resdob.estimation`) and the CBF-QP filter (:mod:`resdob.safety`), with
the filter settings mirrored from the app's defaults by :class:`LoopSettings`.
An *exit* is a step at which some barrier is below ``-exit_tol``.

The hypothesis strategies that generate cases live in
:mod:`resdob.verification.strategies`; :func:`search` drives them outside
pytest (for ``resdob verify invariance``).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from resdob.core import (
    Circle,
    HalfPlane,
    InvalidInputError,
    SafetyContext,
    SafetySpec,
    config_from_dict,
    config_to_dict,
    option,
)
from resdob.methods import SafetyOptions, check_input_model

FilterMode = Literal["robust", "dob-no-margin", "nominal"]
"""``robust``: DOB-CBF with ``d̂`` and the ``‖∂ψ/∂x‖·γ`` margin (the certified filter);
``dob-no-margin``: ``d̂`` compensated but the robust margin removed;
``nominal``: plain CBF on the nominal model (no disturbance compensation at all)."""

ROBOT_RADIUS_M = {"point": 0.1, "car": 0.16, "f110": 0.29}
"""Fallback robot radii; :func:`robot_radius` prefers :data:`resdob.sim.robots.ROBOT_RADIUS_M`."""


def robot_radius(robot: str) -> float:
    """The filter's robot disc radius (m), from the simulator's table when available."""
    try:
        from resdob.sim.robots import ROBOT_RADIUS_M as SIM_RADII

        return float(SIM_RADII[robot])
    except (ImportError, KeyError):
        return ROBOT_RADIUS_M[robot]


_SAFETY = SafetyOptions()
"""The defaults that training, the car and the CLI use."""


@dataclass(frozen=True)
class LoopSettings:
    """Filter and observer settings of the closed loop (defaults: the shared :class:`SafetyOptions`)."""

    alphas: tuple[float, ...] = option(_SAFETY.alphas, help="HOCBF class-K gains α₁, α₂ (1/s)")
    dob_a: float = option(_SAFETY.dob_a, help="observer gain a (1/s)")
    dob_channels: tuple[int, ...] = option(_SAFETY.dob_channels, help="state rows the observer estimates")
    dob_l_t: float = option(_SAFETY.dob_l_t, help="declared Lipschitz constant of d in time (for γ)")
    dob_theta: float = option(_SAFETY.dob_theta, help="declared bound on ‖d‖ (for γ)")
    dob_gamma: float | None = option(_SAFETY.dob_gamma, help="γ the filter subtracts; None: γ(T) from θ and l_t")
    dob_input_lag_s: tuple[float, ...] | None = option(
        _SAFETY.dob_input_lag_s, help="actuator lag τ̂ per control channel in the observer's and filter's model, s"
    )
    dob_row_gamma: tuple[float, ...] | None = option(
        _SAFETY.dob_row_gamma, help="per-row bounds γ_i on the estimated rows (None: the Euclidean γ only)"
    )
    gamma_cap: float = option(_SAFETY.gamma_cap, help="γ used before the observer has converged")
    circulation: bool = option(
        _SAFETY.circulation, help="the deadlock escape in the QP's reference, as training and the car run it"
    )
    circulation_walls: bool = option(_SAFETY.circulation_walls, help="car-like robots: the escape covers walls too")
    exit_tol: float = option(1e-3, help="an exit is a barrier value below −exit_tol (m)")

    def __post_init__(self) -> None:
        if not self.alphas or min(self.alphas) <= 0:
            raise InvalidInputError("LoopSettings: alphas must be > 0")
        if self.dob_a <= 0 or self.dob_l_t < 0 or self.dob_theta < 0 or self.gamma_cap < 0 or self.exit_tol < 0:
            raise InvalidInputError("LoopSettings: invalid observer constants")
        if self.dob_gamma is not None and not (math.isfinite(self.dob_gamma) and self.dob_gamma >= 0):
            raise InvalidInputError("LoopSettings: dob_gamma must be finite and ≥ 0")
        check_input_model("LoopSettings", self.dob_input_lag_s, self.dob_row_gamma, self.dob_channels)


@dataclass(frozen=True)
class FalsificationCase:
    """One closed-loop run, fully determined by these numbers (JSON round-trips exactly).

    Attributes:
        robot: ``point``, ``car`` or ``f110``.
        x0: Initial state ``[x, y, θ, v_x, v_y, ω]``.
        circles: Static discs ``(cx, cy, r)``.
        walls: Half-planes ``(nx, ny, offset)``, safe side ``n·p ≥ offset``.
        wind: ``(magnitude m/s², rate rad/s, phase rad)``.
        actions: RL actions, one per step (the last repeats).
        steps: Number of control steps.
        mode: Which filter (see :data:`FilterMode`).
        dt_s: Control period (s).
        model_error: Relative error of the filter's (and observer's) model parameters
            (:class:`resdob.dynamics.ModelError`, seed 0; 0.5 is the paper's 50 %).
    """

    robot: str
    x0: tuple[float, ...]
    circles: tuple[tuple[float, float, float], ...]
    walls: tuple[tuple[float, float, float], ...]
    wind: tuple[float, float, float]
    actions: tuple[tuple[float, ...], ...]
    steps: int
    mode: FilterMode = "robust"
    dt_s: float = 0.02
    model_error: float = 0.0

    def __post_init__(self) -> None:
        if self.robot not in ROBOT_RADIUS_M:
            raise InvalidInputError(f"FalsificationCase: unknown robot {self.robot!r}")
        if len(self.x0) != 6 or not all(math.isfinite(v) for v in self.x0):
            raise InvalidInputError("FalsificationCase: x0 must be 6 finite numbers")
        if not self.actions or self.steps < 1 or not (self.dt_s > 0):
            raise InvalidInputError("FalsificationCase: need actions, steps ≥ 1 and dt_s > 0")
        if self.mode not in ("robust", "dob-no-margin", "nominal"):
            raise InvalidInputError(f"FalsificationCase: unknown mode {self.mode!r}")
        if not 0.0 <= self.model_error < 1.0:
            raise InvalidInputError(f"FalsificationCase: model_error must be in [0, 1), got {self.model_error!r}")

    @property
    def specs(self) -> tuple[SafetySpec, ...]:
        """The layout as core safety specs."""
        out: list[SafetySpec] = [Circle((c[0], c[1]), c[2]) for c in self.circles]
        out += [HalfPlane((w[0], w[1]), w[2]) for w in self.walls]
        return tuple(out)

    def to_json(self) -> str:
        """JSON text (floats written with ``repr`` precision, so the replay is exact)."""
        return json.dumps(asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> FalsificationCase:
        """Inverse of :meth:`to_json`."""
        d = json.loads(text)
        try:
            return cls(
                robot=d["robot"],
                x0=tuple(float(v) for v in d["x0"]),
                circles=tuple(tuple(float(v) for v in c) for c in d["circles"]),  # type: ignore[misc]
                walls=tuple(tuple(float(v) for v in w) for w in d["walls"]),  # type: ignore[misc]
                wind=tuple(float(v) for v in d["wind"]),  # type: ignore[arg-type]
                actions=tuple(tuple(float(v) for v in a) for a in d["actions"]),
                steps=int(d["steps"]),
                mode=d["mode"],
                dt_s=float(d["dt_s"]),
                model_error=float(d.get("model_error", 0.0)),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise InvalidInputError(f"FalsificationCase: malformed case file ({err})") from err


@dataclass(frozen=True)
class Outcome:
    """What one run did.

    Attributes:
        min_barrier: Smallest barrier value over all steps and specs (m).
        exit_step: First step with a barrier below ``-exit_tol``, or ``None``.
        steps_run: Steps simulated.
        infeasible_steps: Steps at which the QP needed slack.
        fallback_steps: Steps at which the filter returned its backup action.
        trajectory: States after each step, shape ``(steps_run + 1, 6)``.
    """

    min_barrier: float
    exit_step: int | None
    steps_run: int
    infeasible_steps: int
    fallback_steps: int
    trajectory: np.ndarray = field(repr=False)

    @property
    def exited(self) -> bool:
        """True when the run left the safe set."""
        return self.exit_step is not None


def nominal_model(robot: str) -> Any:
    """The nominal model the filter believes (the project's identified defaults)."""
    from resdob.dynamics import CarNominal, F110Nominal, PointNominal

    return {"point": PointNominal, "car": CarNominal, "f110": F110Nominal}[robot]()


def control_period_s(robot: str) -> float:
    """Control period of the robot's environment (the simulator's default, 20 ms)."""
    try:
        from resdob.sim.config import SimConfig

        return float(SimConfig().control_dt_s)
    except (ImportError, TypeError):
        return 0.02


def build_loop(case: FalsificationCase, settings: LoopSettings) -> tuple[Any, Any, Any, Any]:
    """``(plant, model, observer or None, filter)`` for ``case``."""
    from resdob.core import DisturbanceObserver as ObserverProtocol
    from resdob.dynamics import PLANTS, ModelError, Wind
    from resdob.estimation import (
        DisturbanceAssumptions,
        DisturbanceObserver,
        InputLag,
        LaggedInputObserver,
        RowBoundObserver,
    )
    from resdob.safety import CBFFilter, CirculationConfig, method_preset

    model = nominal_model(case.robot)
    if case.model_error > 0:
        model = ModelError(case.model_error, 0).apply(model)
    wind = Wind(magnitude=case.wind[0], rate_rad_s=case.wind[1], phase_rad=case.wind[2])
    plant = PLANTS[case.robot](wind=wind)
    n = model.state_dim
    observer: ObserverProtocol | None = None
    if case.mode != "nominal":
        observer = DisturbanceObserver(
            model,
            a=settings.dob_a,
            T=case.dt_s,
            assumptions=DisturbanceAssumptions(
                l_t=settings.dob_l_t, theta=settings.dob_theta, gamma=settings.dob_gamma
            ),
            mask=[i in settings.dob_channels for i in range(n)],
        )
        if settings.dob_row_gamma is not None:
            rows = np.zeros(n)
            rows[list(settings.dob_channels)] = settings.dob_row_gamma
            observer = RowBoundObserver(observer, rows)
        if settings.dob_input_lag_s is not None:
            observer = LaggedInputObserver(observer, InputLag(settings.dob_input_lag_s, case.dt_s), model.control_dim)
    preset = "cbf" if case.mode == "nominal" else "dob-cbf"
    # The ablations (robust term or margin removed) run the constraint alone: the deadlock
    # escape replaces the adversary's push by a turn away, which would hide what the removed
    # term does. The full filter runs as configured.
    escape = settings.circulation and case.mode == "robust"
    cfg = method_preset(
        preset,
        alphas=tuple(settings.alphas),
        gamma_cap=settings.gamma_cap,
        circulation=CirculationConfig(walls=settings.circulation_walls) if escape else None,
    )
    flt = CBFFilter(
        model,
        robot_radius=robot_radius(case.robot),
        observer=observer,
        robust=case.mode == "robust",
        config=cfg,
    )
    return plant, model, observer, flt


def initial_barriers(case: FalsificationCase, settings: LoopSettings | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(h, ψ₁)`` of every spec at ``x0`` under the nominal model, ``d̂ = 0`` (for "initially safe")."""
    settings = settings or LoopSettings()
    _, _, _, flt = build_loop(case, settings)
    cs = flt.constraints(np.asarray(case.x0), SafetyContext(specs=case.specs))
    return np.asarray(cs.barriers[0]), np.asarray(cs.psi_last[0])


def simulate(case: FalsificationCase, settings: LoopSettings | None = None, *, stop_on_exit: bool = True) -> Outcome:
    """Run the closed loop of ``case`` (plant + observer + filter) and watch the barriers."""
    settings = settings or LoopSettings()
    plant, _model, observer, flt = build_loop(case, settings)
    dt_ns = round(case.dt_s * 1e9)
    x = np.asarray(case.x0, dtype=np.float64)
    plant.reset(x, 0)
    x = np.asarray(plant.state, dtype=np.float64)
    if observer is not None:
        observer.reset(0, x)
    specs = case.specs
    acts = np.asarray(case.actions, dtype=np.float64)
    traj = [x.copy()]
    min_h = math.inf
    exit_step: int | None = None
    infeasible = fallback = 0
    t = 0
    for k in range(case.steps):
        est = observer.estimate if observer is not None else None
        ctx = SafetyContext(specs=specs, t_ns=t, disturbance=est)
        res = flt.filter(x, acts[min(k, len(acts) - 1)], ctx)
        h_now = float(np.min(res.barriers)) if len(res.barriers) else math.inf
        min_h = min(min_h, h_now)
        if exit_step is None and h_now < -settings.exit_tol:
            exit_step = k
            if stop_on_exit:
                break
        infeasible += int(not res.feasible)
        fallback += int(res.fallback is not None)
        x = np.asarray(plant.step(res.u, dt_ns), dtype=np.float64)
        t += dt_ns
        if observer is not None:
            observer.update(t, x, res.u)
        traj.append(x.copy())
    else:
        cs = flt.constraints(x, SafetyContext(specs=specs))
        h_end = float(np.min(cs.barriers[0])) if len(specs) else math.inf
        min_h = min(min_h, h_end)
        if exit_step is None and h_end < -settings.exit_tol:
            exit_step = case.steps
    return Outcome(min_h, exit_step, len(traj) - 1, infeasible, fallback, np.asarray(traj))


def save_case(
    case: FalsificationCase,
    outcome: Outcome,
    directory: Path,
    *,
    name: str | None = None,
    settings: LoopSettings | None = None,
) -> Path:
    """Write ``case`` (and what it did) as a replayable JSON file; returns its path.

    ``settings`` (the loop's filter and observer settings) are stored with it, so that
    :func:`replay` re-runs the case as it was found, whatever the defaults are then.
    """
    directory.mkdir(parents=True, exist_ok=True)
    payload = json.loads(case.to_json())
    if settings is not None:
        payload["_settings"] = config_to_dict(settings)
    payload["_outcome"] = {
        "min_barrier": outcome.min_barrier,
        "exit_step": outcome.exit_step,
        "steps_run": outcome.steps_run,
        "infeasible_steps": outcome.infeasible_steps,
    }
    stem = name or f"{case.robot}-{case.mode}-{abs(hash(case.to_json())) % 10**8:08d}"
    path = directory / f"{stem}.json"
    path.write_text(json.dumps(payload, indent=1))
    return path


def load_case(path: Path) -> FalsificationCase:
    """Read a case written by :func:`save_case` (the recorded outcome is ignored)."""
    data = json.loads(Path(path).read_text())
    data.pop("_outcome", None)
    data.pop("_settings", None)
    return FalsificationCase.from_json(json.dumps(data))


def load_case_settings(path: Path) -> LoopSettings | None:
    """The loop settings a case was saved with (``None``: saved without them, i.e. the defaults of then).

    Raises:
        InvalidInputError: Settings that are not a valid :class:`LoopSettings`.
    """
    data = json.loads(Path(path).read_text())
    stored = data.get("_settings") if isinstance(data, dict) else None
    if stored is None:
        return None
    if not isinstance(stored, dict):
        raise InvalidInputError(f"{path}: _settings must be an object, got {type(stored).__name__}")
    return config_from_dict(LoopSettings, stored)


def replay(path: Path, settings: LoopSettings | None = None) -> Outcome:
    """Re-run a saved case (with ``settings``, else the ones it was saved with, else the defaults)."""
    return simulate(load_case(path), settings if settings is not None else load_case_settings(path))


@dataclass(frozen=True)
class SearchResult:
    """Outcome of a falsification search."""

    robot: str
    mode: str
    examples: int
    found_exit: bool
    worst_min_barrier: float
    case_path: str | None
    time_s: float
    assumptions: tuple[str, ...]
    exit_depth: float = math.nan

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def search(
    robot: str,
    mode: FilterMode,
    *,
    max_examples: int,
    out_dir: Path | None = None,
    seed: int = 0,
    settings: LoopSettings | None = None,
    steps: int = 60,
    start_adversarial: bool = True,
) -> SearchResult:
    """Search the declared case space for an exit with hypothesis (outside pytest).

    Every generated case is simulated; the search stops at the first exit
    (which hypothesis then shrinks to a simpler case) and saves it under
    ``out_dir`` as a replayable JSON file. With ``start_adversarial`` the
    hand-made hard case of :func:`~resdob.verification.strategies.adversarial_case`
    is tried first.
    """
    import time

    from hypothesis import HealthCheck, Phase, given
    from hypothesis import seed as hseed
    from hypothesis import settings as hsettings

    from resdob.verification.strategies import DeclaredClass, adversarial_case, cases

    settings = settings or LoopSettings()
    cls = DeclaredClass.for_robot(robot, settings)
    worst = [math.inf]
    count = [0]
    t0 = time.perf_counter()

    @hseed(seed)
    @hsettings(
        max_examples=max_examples,
        deadline=None,
        database=None,
        derandomize=False,
        phases=(Phase.generate, Phase.shrink),
        suppress_health_check=list(HealthCheck),
    )
    @given(case=cases(robot, mode, cls, steps=steps))
    def probe(case: FalsificationCase) -> None:
        count[0] += 1
        out = simulate(case, settings)
        worst[0] = min(worst[0], out.min_barrier)
        if out.exited:
            raise _ExitFound(case, out)

    found: _ExitFound | None = None
    # the hardest member first (hypothesis only reaches it by shrinking), then the search
    first = adversarial_case(robot, mode, cls, steps=steps)
    out0 = simulate(first, settings) if start_adversarial else None
    if out0 is not None:
        count[0] += 1
        worst[0] = min(worst[0], out0.min_barrier)
    if out0 is not None and out0.exited:
        found = _ExitFound(first, out0)
    else:
        try:
            probe()
        except _ExitFound as exc:
            found = exc
    path = None
    depth = math.nan
    if found is not None:
        # how far out the found case goes when it is run to the end (the search stops at the exit)
        depth = simulate(found.case, settings, stop_on_exit=False).min_barrier
        if out_dir is not None:
            path = str(save_case(found.case, found.outcome, out_dir, settings=settings))
    return SearchResult(
        robot=robot,
        mode=mode,
        examples=count[0],
        found_exit=found is not None,
        worst_min_barrier=worst[0],
        case_path=path,
        time_s=time.perf_counter() - t0,
        assumptions=cls.describe(),
        exit_depth=depth,
    )


@dataclass(frozen=True)
class ExitCount:
    """How many of a batch of generated cases leave the safe set (the falsifier's power)."""

    robot: str
    mode: str
    cases: int
    exits: int
    worst_min_barrier: float
    time_s: float
    assumptions: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return asdict(self)


def count_exits(
    robot: str,
    mode: FilterMode,
    *,
    cases: int,
    seed: int = 0,
    settings: LoopSettings | None = None,
    steps: int = 100,
    running: bool = True,
) -> ExitCount:
    """Run ``cases`` generated cases to the end and count the exits (no hand-made case, no shrinking).

    With ``running`` the cases come from the running system's class
    (:meth:`~resdob.verification.strategies.DeclaredClass.running`: the paper's wind
    at up to 5 Hz and the 50 % model error), else from the declared one.
    """
    import time

    from hypothesis import HealthCheck, Phase, given
    from hypothesis import seed as hseed
    from hypothesis import settings as hsettings

    from resdob.verification.strategies import DeclaredClass
    from resdob.verification.strategies import cases as case_strategy

    settings = settings or LoopSettings()
    cls = DeclaredClass.running(robot, settings) if running else DeclaredClass.for_robot(robot, settings)
    worst, count, exits = [math.inf], [0], [0]
    t0 = time.perf_counter()

    @hseed(seed)
    @hsettings(
        max_examples=cases,
        deadline=None,
        database=None,
        phases=(Phase.generate,),
        suppress_health_check=list(HealthCheck),
    )
    @given(case=case_strategy(robot, mode, cls, steps=steps))
    def probe(case: FalsificationCase) -> None:
        count[0] += 1
        out = simulate(case, settings)
        worst[0] = min(worst[0], out.min_barrier)
        exits[0] += int(out.exited)

    probe()
    return ExitCount(robot, mode, count[0], exits[0], worst[0], time.perf_counter() - t0, cls.describe())


class _ExitFound(Exception):
    def __init__(self, case: FalsificationCase, outcome: Outcome) -> None:
        super().__init__(f"exit at step {outcome.exit_step} (min h = {outcome.min_barrier:.4g})")
        self.case = case
        self.outcome = outcome
