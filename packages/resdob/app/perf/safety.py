"""Safety filter: one full step (build rows for 8 moving obstacles + 4 walls, solve) per method.

Single environment and batched (N = 1024), next to a bare OSQP solve (warm
``update`` + ``solve``) and bare exact solves (vectorised and float) of the same
QPs, all in the same run. The scene is the Point robot in a 4 m arena with eight
moving discs; the states and nominal actions are random but seeded, so a share
of the steps have active constraints (the note says how many). The filter caches
nothing across steps, so a cycled context costs what a simulator's fresh one would.

The single-env step is the fused float path (``FilterConfig.fast_path``); the
vectorised reference path it replaced is measured in the same run for comparison.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Callable

import numpy as np

from resdob.app.perf import Measurement, rate, time_per_call
from resdob.core import DisturbanceEstimate, HalfPlane, MovingCircle, SafetyContext, ZeroResidual
from resdob.dynamics import PointNominal
from resdob.safety import (
    METHODS,
    CBFFilter,
    OsqpQP,
    method_preset,
    normalise_rows,
    pack_specs,
    solve_exact,
    solve_exact_2d,
)

DESCRIPTION = "CBF-QP safety filter step per method (single env and N=1024) vs bare OSQP/exact solves."

SUITE = "safety"
HALF = 2.0
R = 0.1


def _scene(rng: np.random.Generator) -> tuple[MovingCircle | HalfPlane, ...]:
    movers = tuple(
        MovingCircle(
            (float(rng.uniform(-HALF, HALF)), float(rng.uniform(-HALF, HALF))),
            (float(rng.normal(scale=0.2)), float(rng.normal(scale=0.2))),
            float(rng.uniform(0.1, 0.3)),
        )
        for _ in range(8)
    )
    walls = (
        HalfPlane((1.0, 0.0), -HALF),
        HalfPlane((-1.0, 0.0), -HALF),
        HalfPlane((0.0, 1.0), -HALF),
        HalfPlane((0.0, -1.0), -HALF),
    )
    return movers + walls


def _state(rng: np.random.Generator) -> np.ndarray:
    return np.array(
        [
            rng.uniform(-1.8, 1.8),
            rng.uniform(-1.8, 1.8),
            rng.uniform(-np.pi, np.pi),
            rng.uniform(0.0, 1.0),
            0.0,
            rng.normal(scale=0.3),
        ]
    )


def _filter(method: str, solver: str = "auto", fast_path: bool = True) -> CBFFilter:
    model = PointNominal()
    return CBFFilter(
        model,
        robot_radius=R,
        residual=ZeroResidual(6, 2),
        solver=solver,  # type: ignore[arg-type]
        config=method_preset(method, fast_path=fast_path),
    )


def _steps_per_call(call: Callable[[], object], n: int) -> int:
    call()
    return n


def run(quick: bool) -> list[Measurement]:
    """Measure every method single/batched, and the bare solvers on the same QPs."""
    rng = np.random.default_rng(0)
    n_cases = 64
    cases = []
    for _ in range(n_cases):
        est = DisturbanceEstimate(0, rng.normal(scale=0.02, size=6), 0.05)
        cases.append((_state(rng), rng.uniform(-1.0, 1.0, size=2), SafetyContext(_scene(rng), 0, est)))
    repeats = 5 if quick else 15
    out: list[Measurement] = []
    model = PointNominal()
    x1 = cases[0][0][None, :]
    out.append(
        time_per_call(
            lambda: (model.f(x1), model.g(x1), model.jac_f(x1)),
            suite=SUITE,
            name="reference: PointNominal f + g + jac_f, one state (the model calls inside every step)",
            repeats=repeats,
            note="measures the machine's load: ≈ 16 us on an idle machine of this kind",
        )
    )

    for method in METHODS:
        flt = _filter(method)
        cyc = itertools.cycle(cases)

        def step(flt: CBFFilter = flt, cyc: itertools.cycle = cyc) -> object:
            x, u, ctx = next(cyc)
            return flt.filter(x, u, ctx)

        active = np.mean([bool(flt.filter(x, u, c).active) for x, u, c in cases])
        out.append(
            time_per_call(
                step,
                suite=SUITE,
                clock="cpu",
                name=f"{method}: single-env step, process CPU time",
                repeats=repeats,
                number=n_cases * 4,
                note="same cases; CPU time is robust against other jobs' load",
            )
        )
        out.append(
            time_per_call(
                step,
                suite=SUITE,
                name=f"{method}: single-env step (8 moving + 4 walls), solver={flt.solver}",
                repeats=repeats,
                target=50.0,
                note=f"{100 * active:.0f}% of the {n_cases} cycled cases have an active constraint",
            )
        )

    ref = _filter("res-dob-cbf", fast_path=False)
    cyc_ref = itertools.cycle(cases)

    def ref_step() -> object:
        x, u, ctx = next(cyc_ref)
        return ref.filter(x, u, ctx)

    out.append(
        time_per_call(
            ref_step,
            suite=SUITE,
            name="res-dob-cbf: single-env step on the vectorised reference path (fast_path=False)",
            repeats=repeats,
            note="what the fused float path replaced; same cases",
        )
    )

    n = 1024
    xs = np.stack([_state(rng) for _ in range(n)])
    us = rng.uniform(-1.0, 1.0, size=(n, 2))
    scenes = [_scene(rng) for _ in range(n)]
    packed = pack_specs([list(s) for s in scenes])
    est = DisturbanceEstimate(0, rng.normal(scale=0.02, size=(n, 6)), np.full(n, 0.05))
    for method in METHODS:
        flt = _filter(method)
        res = flt.filter_batch(xs, us, packed, est)

        def batch_step(flt: CBFFilter = flt) -> object:
            return flt.filter_batch(xs, us, packed, est)

        cpu = time_per_call(
            batch_step,
            suite=SUITE,
            clock="cpu",
            name=f"{method}: batched step N={n}, process CPU time per batch",
            repeats=repeats,
            number=3,
            note="divide N by this for CPU-bound env-steps/s",
        )
        out.append(cpu)
        act = float(np.mean(res.active.any(axis=1)))
        infeasible = 100 * (1 - float(res.feasible.mean()))
        out.append(
            rate(
                functools.partial(_steps_per_call, batch_step, n),
                suite=SUITE,
                name=f"{method}: batched step, N={n} (specs pre-packed)",
                repeats=repeats,
                unit="env-steps/s",
                target=200_000.0,
                note=f"{100 * act:.0f}% of envs with an active constraint, {infeasible:.1f}% infeasible",
            )
        )
    packing = rate(
        lambda: (pack_specs([list(s) for s in scenes]), n)[1],
        suite=SUITE,
        name=f"pack_specs for N={n} (Python objects -> arrays), not part of the step above",
        repeats=repeats,
        unit="env-steps/s",
    )
    out.append(packing)

    # Bare solvers on the very QPs of the res-dob-cbf single-env cases.
    flt = _filter("res-dob-cbf")
    qps = []
    for x, u, ctx in cases:
        cs = flt.constraints(x, ctx)
        an, bn, _ = normalise_rows(cs.a, cs.b, np.ones(2))
        qps.append((u, an, bn))
    bounds = PointNominal().control_bounds
    lo, hi = bounds.lower_array, bounds.upper_array
    osqp_qp = OsqpQP(
        np.ones(2), lo, hi, capacity=16, slack_weight=100.0, eps_abs=1e-8, eps_rel=1e-8, max_iter=4000, polish=True
    )
    osqp_default = OsqpQP(
        np.ones(2), lo, hi, capacity=16, slack_weight=100.0, eps_abs=1e-3, eps_rel=1e-3, max_iter=4000, polish=False
    )
    for label, qp in (("eps 1e-8 + polish (the filter's setting)", osqp_qp), ("OSQP defaults eps 1e-3", osqp_default)):
        cyc_q = itertools.cycle(qps)

        def bare(qp: OsqpQP = qp, cyc_q: itertools.cycle = cyc_q) -> object:
            u, an, bn = next(cyc_q)
            return qp.solve(u, an[0], bn[0])

        out.append(
            time_per_call(
                bare,
                suite=SUITE,
                name=f"bare OSQP update+solve of the same QPs, warm, {label}",
                repeats=repeats,
                note="12 barrier rows + slack + box, 3 variables",
            )
        )
    cyc_e = itertools.cycle(qps)

    def bare_exact() -> object:
        u, an, bn = next(cyc_e)
        return solve_exact(u[None, :], an, bn, np.ones(2), lo, hi)

    out.append(
        time_per_call(
            bare_exact, suite=SUITE, name="bare exact solve of the same QPs (vectorised, N=1)", repeats=repeats
        )
    )
    lists = [(tuple(u.tolist()), an[0, :, 0].tolist(), an[0, :, 1].tolist(), bn[0].tolist()) for u, an, bn in qps]
    cyc_f = itertools.cycle(lists)
    lo_t, hi_t = (float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1]))

    def bare_float() -> object:
        u, ax, ay, bb = next(cyc_f)
        return solve_exact_2d(u, ax, ay, bb, (1.0, 1.0), lo_t, hi_t, 1e-9)

    out.append(
        time_per_call(
            bare_float,
            suite=SUITE,
            name="bare exact solve of the same QPs (float, solve_exact_2d: the single-env path)",
            repeats=repeats,
        )
    )
    return out
