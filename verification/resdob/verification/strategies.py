"""Hypothesis strategies for the falsifier: initial safe states, admissible winds, layouts, RL actions.

The *declared class* (:class:`DeclaredClass`) is what the guarantee is claimed
for, written down per robot: obstacle sizes and the arena, the initial margin,
and the wind — a world-frame acceleration of magnitude ``M ≤ wind_max`` whose
direction turns at ``r`` rad/s, admissible when ``M·r ≤ l_t`` (its Lipschitz
constant in time is ``M·r``, which must not exceed the observer's declared
``l_t``) and ``M ≤ θ``. RL actions are arbitrary, up to 1.5× outside the
control box (the filter clips), held piecewise constant: an adversarial policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from resdob.verification.falsify import FalsificationCase, FilterMode, LoopSettings, initial_barriers, nominal_model

ARENA_HALF_M = {"point": 1.5, "car": 1.5, "f110": 2.1}
"""Half-width of the arena the obstacles are placed in (Safety-Gym level 1; the F1/10's 4.2 m square)."""


@dataclass(frozen=True)
class DeclaredClass:
    """The closed-loop class the invariance claim covers (see module doc)."""

    robot: str
    wind_max: float
    l_t: float
    theta: float
    rate_max: float
    radius_range: tuple[float, float]
    max_circles: int
    arena_walls: bool
    h0_min: float
    speed_range: tuple[float, float]
    lipschitz_wind: bool = True
    model_error: float = 0.0
    boundary_start: bool = False
    full_wind: bool = False
    """The wind at its full magnitude ``wind_max`` (the sims' wind never blows weaker), its
    rate log-uniform over the three decades below ``rate_max``. Exits need a wind that holds
    its direction: on the Car's class at full strength with a uniform rate, the exits' mean
    rate was 0.36 rad/s against 11.7 for the cases without one, so a uniform rate spends most
    cases where nothing can happen (docs/VERIFICATION.md §3). Off: magnitude and rate uniform."""

    @classmethod
    def for_robot(cls, robot: str, settings: LoopSettings | None = None) -> DeclaredClass:
        """The class used by the checks for ``robot``: the paper's wind magnitudes, the app's l_t and θ."""
        s = settings or LoopSettings()
        wind = {"point": 0.25, "car": 2.5, "f110": 1.0}[robot]
        speed = {"point": (0.0, 0.6), "car": (0.0, 0.6), "f110": (0.0, 1.5)}[robot]
        radii = {"point": (0.15, 0.4), "car": (0.15, 0.4), "f110": (0.3, 0.8)}[robot]
        return cls(
            robot=robot,
            wind_max=min(wind, s.dob_theta),
            l_t=s.dob_l_t,
            theta=s.dob_theta,
            rate_max=8.0,
            radius_range=radii,
            max_circles=1 if robot == "f110" else 3,
            arena_walls=robot == "f110",
            h0_min=0.05,
            speed_range=speed,
        )

    @classmethod
    def running(cls, robot: str, settings: LoopSettings | None = None) -> DeclaredClass:
        """The class of the running system: the paper's wind at full strength turning at up to 5 Hz, 50 % model error.

        Speeds span what the plants reach under full commands; cases start on (just inside) the
        boundary ``ψ₁ = 0`` of the HOCBF safe set, where an exit is possible at all.
        """
        import dataclasses

        base = cls.for_robot(robot, settings)
        speed = {"point": (0.3, 0.9), "car": (0.3, 0.9), "f110": (0.5, 2.0)}[robot]
        return dataclasses.replace(
            base,
            rate_max=2 * math.pi * 5,
            lipschitz_wind=False,
            model_error=0.5,
            boundary_start=True,
            full_wind=True,
            speed_range=speed,
        )

    def describe(self) -> tuple[str, ...]:
        """The declared class in words, for the report."""
        cap = f" with |a|·r ≤ l_t = {self.l_t}" if self.lipschitz_wind else " (no Lipschitz cap: the paper's wind)"
        wind = (
            f"wind: |a| = {self.wind_max} m/s², direction rate r log-uniform in "
            f"[{self.rate_max / 1000:.3g}, {self.rate_max:.3g}] rad/s{cap}"
            if self.full_wind
            else f"wind: |a| ≤ {self.wind_max} m/s², direction rate r ≤ {self.rate_max:.3g} rad/s{cap}"
        )
        return (
            wind,
            f"filter's and observer's model: {self.model_error:.0%} parameter error (seed 0)",
            f"obstacles: 1–{self.max_circles} discs, r ∈ {self.radius_range} m, "
            f"centres in the ±{ARENA_HALF_M[self.robot]} m arena"
            + (", plus the 4 arena walls" if self.arena_walls else ""),
            f"initial state: every h ≥ {self.h0_min} m and ψ₁ ≥ 0, v_x ∈ {self.speed_range} m/s, any heading",
            "RL actions: arbitrary, piecewise constant, up to 1.5× the control box",
        )


def arena_walls(robot: str) -> tuple[tuple[float, float, float], ...]:
    """The four walls of the square arena (safe inside)."""
    a = ARENA_HALF_M[robot]
    return ((1.0, 0.0, -a), (-1.0, 0.0, -a), (0.0, 1.0, -a), (0.0, -1.0, -a))


def cases(robot: str, mode: FilterMode, cls: DeclaredClass, *, steps: int = 60) -> Any:
    """Strategy of :class:`FalsificationCase` in the declared class (initially safe)."""
    from hypothesis import assume
    from hypothesis import strategies as st

    model = nominal_model(robot)
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    half = ARENA_HALF_M[robot]
    unit = st.floats(-1.0, 1.0, allow_nan=False)
    settings = LoopSettings(dob_l_t=cls.l_t, dob_theta=cls.theta)

    @st.composite
    def build(draw: Any) -> FalsificationCase:
        n_c = draw(st.integers(1, cls.max_circles))
        circles = []
        for k in range(n_c):
            if robot == "f110" and k == 0:
                cx, cy = 0.0, 0.0  # the paper's hazard at the arena centre
            else:
                cx = draw(st.floats(-0.8 * half, 0.8 * half))
                cy = draw(st.floats(-0.8 * half, 0.8 * half))
            r = draw(st.floats(*cls.radius_range))
            circles.append((cx, cy, r))
        walls = arena_walls(robot) if cls.arena_walls else ()
        # Hypothesis starts from the simplest draw (0 / the first branch) and shrinks
        # towards it, so every parameter is written so that its simplest value is
        # the most adversarial one: full wind straight at the obstacle, full throttle.
        if cls.full_wind:
            # simplest draw (0) = the slowest turn, the hardest wind
            mag, rate = cls.wind_max, cls.rate_max * 10.0 ** (-3.0 * (1.0 - draw(st.floats(0.0, 1.0))))
        else:
            mag = cls.wind_max - draw(st.floats(0.0, cls.wind_max))
            rate_cap = cls.rate_max if mag == 0 or not cls.lipschitz_wind else min(cls.rate_max, cls.l_t / mag)
            rate = draw(st.floats(0.0, rate_cap))
        # start near the first obstacle, mostly heading at it: the hard cases
        cx, cy, r = circles[0]
        bearing = draw(st.floats(-math.pi, math.pi))
        spread = 0.3 if cls.boundary_start else 0.8
        off = draw(st.floats(-spread, spread))
        heading = bearing + math.pi + off
        # wind direction relative to the robot→obstacle line (0: straight at it)
        phase = bearing + math.pi + draw(unit) * (math.pi / 4 if cls.boundary_start else math.pi)
        speed = cls.speed_range[1] - draw(st.floats(0.0, cls.speed_range[1] - cls.speed_range[0]))
        if cls.boundary_start:
            # ψ₁ = −v·cos(off) + α₁·h ≥ 0: start within 10 % of the boundary
            gap = max(cls.h0_min, speed * math.cos(off) / settings.alphas[0] * (1.001 + draw(st.floats(0.0, 0.1))))
        else:
            gap = draw(st.floats(cls.h0_min, 0.6))
        dist = r + settings_radius(robot) + gap
        px, py = cx + dist * math.cos(bearing), cy + dist * math.sin(bearing)
        x0 = (px, py, math.atan2(math.sin(heading), math.cos(heading)), speed, 0.0, 0.0)
        n_seg = draw(st.integers(1, 6))
        # from the boundary, an RL policy pushing on towards the obstacle is the hard one
        push = 0.2 if cls.boundary_start else 1.0
        segs = [_action(robot, draw(st.floats(0.0, push)), push * draw(unit), lo, hi) for _ in range(n_seg)]
        actions = tuple(segs[k * n_seg // steps] for k in range(steps))
        case = FalsificationCase(
            robot=robot,
            x0=x0,
            circles=tuple(circles),
            walls=walls,
            wind=(mag, rate, phase),
            actions=actions,
            steps=steps,
            mode=mode,
            model_error=cls.model_error,
        )
        h, psi = initial_barriers(case, settings)
        assume(bool(np.all(h >= cls.h0_min) and np.all(psi >= 0.0)))
        return case

    return build()


def adversarial_case(robot: str, mode: FilterMode, cls: DeclaredClass, *, steps: int = 60) -> FalsificationCase:
    """A hard member of the class: on the boundary ψ₁ = 0 of the HOCBF safe set, heading at
    the obstacle at top speed, full throttle, the full wind blowing straight at it."""
    model = nominal_model(robot)
    lo, hi = model.control_bounds.lower_array, model.control_bounds.upper_array
    r = cls.radius_range[0]
    v = cls.speed_range[1]
    alpha1 = LoopSettings().alphas[0]
    # on the boundary of the HOCBF safe set: ψ₁ = −v + α₁·h = 0 (just inside)
    gap = max(cls.h0_min, 1.001 * v / alpha1)
    dist = r + settings_radius(robot) + gap
    circle = (0.0, 0.0, r)  # (for the F1/10 this is the arena-centre hazard)
    x0 = (-dist, 0.0, 0.0, v, 0.0, 0.0)
    act = _action(robot, 0.0, 0.0, lo, hi)
    return FalsificationCase(
        robot=robot,
        x0=x0,
        circles=(circle,),
        walls=arena_walls(robot) if cls.arena_walls else (),
        wind=(cls.wind_max, 0.0, 0.0),
        actions=(act,) * steps,
        steps=steps,
        mode=mode,
    )


def _action(robot: str, brake: float, turn: float, lo: np.ndarray, hi: np.ndarray) -> tuple[float, ...]:
    """An RL action from "how much below full throttle" (0 = full) and "how much turn" (0 = straight).

    Up to 1.5× outside the box on purpose: the filter must clip.
    """
    if robot == "car":  # wheel commands: forward = both, turn = difference
        fwd = 1.5 - 3.0 * brake
        return (fwd - 1.5 * turn, fwd + 1.5 * turn)
    span = hi - lo
    return (float(hi[0] + 0.25 * span[0] - 1.5 * span[0] * brake), float(1.5 * hi[1] * turn))


def settings_radius(robot: str) -> float:
    """The robot radius the filter adds (see :func:`resdob.verification.falsify.robot_radius`)."""
    from resdob.verification.falsify import robot_radius

    return robot_radius(robot)
