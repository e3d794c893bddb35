"""``resdob hil``: drive the F1/10 car over CAN (or its emulator), record and replay runs.

``resdob hil run --interface virtual --emulate --method res-dob-cbf --duration 30 --record run.mcap``
runs the arena commute against the emulated car and prints commute time and
violations per trip; on the car use ``--interface socketcan --channel can0 --arm``.
``--policy checkpoint:runs/f110/last.pt --train`` drives with a policy pre-trained in
the simulator (``resdob train --robot f110 --task arena --method ppo-lag
--ppo-lagrange-fixed``: the hazard ignored) and keeps training it on the car with
PPO-Lagrangian (``--update-every`` decisions per update); the default is the
scripted goal-seeking stand-in.
``resdob hil replay run.mcap --check`` re-runs observer, residual and filter on
the log and verifies the safety properties; it exits 1 on any failure.
``export-can``, ``decode-can``, ``dbc`` and ``replay`` of a candump/ASC/BLF log:
see :mod:`resdob.app.commands.hil_can`.
"""

from __future__ import annotations

import argparse
from typing import Any

from resdob.core import add_config_arguments, config_from_args

HELP = "hardware-in-the-loop: run the F1/10 car (or its emulator) over CAN; record and replay MCAP logs"


def configure(parser: argparse.ArgumentParser) -> None:
    """``run`` and ``replay`` sub-subcommands."""
    from resdob.app.commands import hil_can
    from resdob.hil.agent import PolicyConfig
    from resdob.hil.emulator import EmulatorConfig, FaultPlan
    from resdob.hil.harness import HarnessConfig
    from resdob.hil.methods import MethodConfig, WorldConfig

    sub = parser.add_subparsers(dest="hil_command", required=True, metavar="{run,replay,export-can,decode-can,dbc}")
    run_p = sub.add_parser("run", help="run the arena commute through the harness", description=__doc__)
    run_p.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    run_p.add_argument("--interface", default="virtual", help="python-can interface: virtual, socketcan, ...")
    run_p.add_argument("--channel", default="", help="CAN channel (default: a fresh virtual channel; can0 on the car)")
    run_p.add_argument("--emulate", action="store_true", help="put the emulated car on the (virtual) bus")
    run_p.add_argument(
        "--realtime",
        action="store_true",
        help="with --emulate: run the emulator as a real-time thread (default: lock-step, faster than real time)",
    )
    run_p.add_argument("--duration", type=float, default=30.0, help="run length in seconds (default: 30)")
    run_p.add_argument("--record", default=None, metavar="FILE.mcap", help="write the run log here")
    add_config_arguments(run_p, MethodConfig)
    add_config_arguments(run_p, HarnessConfig)
    add_config_arguments(run_p, WorldConfig)
    add_config_arguments(run_p, PolicyConfig)
    add_config_arguments(run_p, EmulatorConfig, prefix="emu-")
    add_config_arguments(run_p, FaultPlan, prefix="fault-")
    run_p.set_defaults(_hil=_run)

    rep = sub.add_parser("replay", help="replay a run log; --check verifies safety and watchdogs")
    rep.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    rep.add_argument("file", metavar="FILE.mcap|.log|.asc|.blf")
    rep.add_argument(
        "--check", action="store_true", help="also check barriers and watchdog reactions; exit 1 on failure"
    )
    rep.add_argument("--tolerance", type=float, default=1e-6, help="allowed |replayed - logged| (default: 1e-6)")
    rep.add_argument("--barrier-tol", type=float, default=1e-3, help="allowed barrier violation while feasible (m)")
    hil_can.add_replay_options(rep)
    rep.set_defaults(_hil=_replay)
    hil_can.configure(sub)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Dispatch to ``run`` or ``replay``."""
    summary: dict[str, Any] = args._hil(args)
    return summary


def _run(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.hil.agent import PolicyConfig
    from resdob.hil.emulator import EmulatorConfig, FaultPlan
    from resdob.hil.harness import HarnessConfig
    from resdob.hil.methods import MethodConfig, WorldConfig
    from resdob.hil.session import SessionSpec, run_session

    spec = SessionSpec(
        method=config_from_args(MethodConfig, args),
        harness=config_from_args(HarnessConfig, args),
        emulator=config_from_args(EmulatorConfig, args, prefix="emu-"),
        world=config_from_args(WorldConfig, args),
        faults=config_from_args(FaultPlan, args, prefix="fault-"),
        policy=config_from_args(PolicyConfig, args),
        interface=args.interface,
        channel=args.channel,
        emulate=bool(args.emulate),
        lockstep=not args.realtime,
        duration_s=float(args.duration),
    )
    where = "emulated car" if spec.emulate else f"{spec.interface}:{spec.channel or '?'}"
    mode = "lock-step" if (spec.emulate and spec.lockstep) else "real time"
    pol = spec.policy.policy + (" (training on the car)" if spec.policy.train else "")
    print(
        f"hil run: {spec.method.method} on {where}, {spec.duration_s:g} s at {spec.harness.rate_hz:g} Hz ({mode}), "
        f"policy {pol}"
    )
    summary = run_session(spec, args.record, quiet=False)
    ct = summary.get("commute_time_s")
    vpt = summary.get("violations_per_trip")
    print(
        f"trips {summary['trips']}, commute time {'-' if ct is None else f'{ct:.2f} s'}, "
        f"violations per trip {'-' if vpt is None else f'{vpt:.2f}'}, violation steps {summary['violation_steps']}"
    )
    h = summary["harness"]
    modes = summary["modes"]
    print(
        f"steps {summary['steps']} (driving {modes.get('driving', 0)}, e-stop {modes.get('estop', 0)}), "
        f"rejected frames {sum(h['rejected'].values())}, deadline misses {h['deadline_missed']}, "
        f"e-stop: {h['estop_reason'] or 'none'}"
    )
    learning = summary.get("learning", {})
    if "policy" in learning:
        lp = learning["policy"]
        print(
            f"policy: {lp['decisions']} decisions (every {lp['decimation']} periods), PPO-Lagrangian updates "
            f"{lp['updates']}/{lp['submitted']} ({lp['worker']}), multiplier {lp['multiplier']:.4g}"
            + (f", update error: {lp['error']}" if lp["error"] else "")
        )
    if "residual" in learning:
        lr = learning["residual"]
        print(f"residual: {lr['updates']}/{lr['submitted']} online updates ({lr['worker']})")
    if h.get("compute_max_us"):
        print(
            f"control step: p50 {h['compute_p50_us']:.0f} µs, p99 {h['compute_p99_us']:.0f} µs, "
            f"max {h['compute_max_us']:.0f} µs"
        )
    if args.record:
        print(f"log: {args.record}")
    return summary


def _replay(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.app.commands import hil_can
    from resdob.hil.canlog import can_log_format
    from resdob.hil.replay import check_log, replay_log, summarise

    if can_log_format(args.file) is not None:
        return hil_can.replay(args)
    report = (
        check_log(args.file, tolerance=args.tolerance, barrier_tol=args.barrier_tol)
        if args.check
        else replay_log(args.file, tolerance=args.tolerance)
    )
    summarise(report)
    out = report.to_dict()
    out["exit_code"] = 0 if report.ok else 1
    print("replay: " + ("OK" if report.ok else f"FAILED ({len(report.failures)} failures)"))
    return out
