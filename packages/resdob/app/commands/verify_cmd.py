"""``resdob verify``: formal checks and falsification of the safety layer's assumptions.

``resdob verify {dob-bound,cbf-validity,invariance,all} [--robot R] [--out DIR]``
runs the checks of :mod:`resdob.verification` at the safety options training
and the car use (:class:`resdob.methods.SafetyOptions`, the same ``--safety-*``
flags and defaults as ``resdob train`` and ``resdob hil run``) and writes ``report.md`` and
``report.json`` (each check, its assumptions, result, certificate degree,
solver and time) plus replayable failing cases under ``DIR/cases``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

HELP = "Verify the DOB error bound (reachability), CBF validity (SOS) and forward invariance (falsification)."

CHECKS = ("dob-bound", "cbf-validity", "invariance", "all")
DEFAULT_OUT = Path("runs/verify")  # under runs/ like `resdob train`'s runs/train (git-ignored)


def configure(parser: argparse.ArgumentParser) -> None:
    """Add verify's flags (and the shared ``--safety-*`` options)."""
    from resdob.core import add_config_arguments
    from resdob.methods import SAFETY_PREFIX, SafetyOptions

    parser.add_argument("check", choices=CHECKS, help="which check to run ('all' runs the three)")
    parser.add_argument(
        "--robot",
        action="append",
        choices=("point", "car", "f110"),
        default=None,
        help="robot to check (repeatable; default: all three)",
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"report directory (default: {DEFAULT_OUT})")
    parser.add_argument("--examples", type=int, default=None, help="falsification cases per robot and filter mode")
    parser.add_argument("--seed", type=int, default=0, help="seed of the falsification search")
    parser.add_argument("--no-sweep", action="store_true", help="skip the T/a sweep of the DOB check")
    parser.add_argument("--solver", choices=("clarabel", "scs", "csdp"), default="clarabel", help="SOS solver")
    parser.add_argument(
        "--claim",
        choices=("system", "declared"),
        default="system",
        help="system (default): a claim whose assumptions the running system leaves is NOT COVERED and fails; "
        "declared: narrow every claim to its declared assumptions (not covered is reported, not failed)",
    )
    parser.add_argument(
        "--replay", type=Path, default=None, help="with 'invariance': re-run one saved case file instead of searching"
    )
    add_config_arguments(parser, SafetyOptions, prefix=SAFETY_PREFIX)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the chosen checks, print a summary, write the report."""
    from resdob.core import InvalidInputError, config_from_args
    from resdob.methods import SAFETY_PREFIX, SafetyOptions
    from resdob.verification import (
        Report,
        SosConfig,
        VerifySettings,
        cbf_validity_checks,
        dob_bound_checks,
        gamma_at,
        invariance_checks,
    )

    if args.replay is not None:
        return _replay(args.check, args.replay)
    app = config_from_args(SafetyOptions, args, prefix=SAFETY_PREFIX)
    robots = tuple(dict.fromkeys(args.robot or ("point", "car", "f110")))
    if args.examples is not None and args.examples < 1:
        raise InvalidInputError("--examples must be ≥ 1")
    s = VerifySettings(
        alphas=tuple(app.alphas) if len(app.alphas) >= 2 else (app.alphas[0], app.alphas[0]),
        dob_a=app.dob_a,
        dob_period_steps=app.dob_period_steps,
        dob_channels=tuple(app.dob_channels),
        dob_l_t=app.dob_l_t,
        dob_theta=app.dob_theta,
        dob_gamma=app.dob_gamma,
        dob_input_lag_s=app.dob_input_lag_s,
        dob_row_gamma=app.dob_row_gamma,
        disturbance_class=app.disturbance_class,
        circulation=app.circulation,
        circulation_walls=app.circulation_walls,
        gamma_cap=app.gamma_cap,
        examples=args.examples or VerifySettings().examples,
        seed=args.seed,
        sweep=not args.no_sweep,
        claim=args.claim,
    )
    report = Report(
        meta={
            "robots": ", ".join(robots),
            "settings": f"α = {s.alphas}, a = {s.dob_a}, T = {s.dob_period_steps} step(s), l_t = {s.dob_l_t}, "
            f"θ = {s.dob_theta}, rows {s.dob_channels}, disturbance class {s.disturbance_class}, "
            f"input lag {s.dob_input_lag_s}, row bounds {s.dob_row_gamma}, deadlock escape "
            f"{'on' if s.circulation else 'off'} (--safety-* options)",
            "γ the filter subtracts per robot": ", ".join(f"{r} {gamma_at(s, r):.4g}" for r in robots),
        }
    )
    t0 = time.perf_counter()
    todo = CHECKS[:3] if args.check == "all" else (args.check,)
    for check in todo:
        t1 = time.perf_counter()
        if check == "dob-bound":
            recs = dob_bound_checks(robots, s)
        elif check == "cbf-validity":
            recs = cbf_validity_checks(robots, s, SosConfig(solver=args.solver))
        else:
            recs = invariance_checks(robots, s, args.out)
        for r in recs:
            report.add(r)
            mark = "ok " if r.passed else "FAIL"
            print(f"[{mark}] {r.check:12s} {r.name:45s} {r.result}  ({r.time_s:.1f} s)")
        print(f"{check}: {time.perf_counter() - t1:.1f} s")
    total = time.perf_counter() - t0
    report.meta["total time (s)"] = f"{total:.1f}"
    pj, pm = report.write(args.out)
    print(f"report: {pm} and {pj}  ({total:.1f} s, {'all passed' if report.passed else 'FAILURES'})")
    return {
        "check": args.check,
        "robots": list(robots),
        "passed": report.passed,
        "checks": [{"check": r.check, "name": r.name, "passed": r.passed, "result": r.result} for r in report.records],
        "falsifier": [
            {"robot": r.name.split(" / ")[0], **r.details}
            for r in report.records
            if r.check == "invariance" and "exits_with_full_filter" in r.details
        ],
        "report_md": str(pm),
        "report_json": str(pj),
        "time_s": total,
        "exit_code": 0 if report.passed else 1,
    }


def _replay(check: str, path: Path) -> dict[str, Any]:
    """Re-run one saved falsification case and print what it does."""
    from resdob.core import InvalidInputError
    from resdob.verification import load_case, simulate
    from resdob.verification.falsify import load_case_settings

    if check != "invariance":
        raise InvalidInputError("--replay goes with the 'invariance' check")
    if not path.is_file():
        raise InvalidInputError(f"--replay: no such case file {path}")
    case = load_case(path)
    out = simulate(case, load_case_settings(path), stop_on_exit=False)
    print(
        f"replay {path}: {case.robot} · {case.mode} · {out.steps_run} steps · min h {out.min_barrier:.4g} m · "
        f"{'EXIT at step ' + str(out.exit_step) if out.exited else 'no exit'} · {out.infeasible_steps} infeasible steps"
    )
    return {
        "replay": str(path),
        "robot": case.robot,
        "mode": case.mode,
        "exited": out.exited,
        "exit_step": out.exit_step,
        "min_barrier": out.min_barrier,
        "exit_code": 0,
    }
