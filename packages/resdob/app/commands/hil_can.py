"""``resdob hil export-can | decode-can | dbc`` and ``hil replay`` of a CAN log: standard CAN tools.

``resdob hil export-can run.mcap --format log`` writes the run's frames as a
candump ``-l`` log (``asc``/``blf``: Vector formats), ``resdob hil decode-can
run.log`` decodes such a log with the DBC for the configured controller id,
keeping each frame's extended flag, and ``resdob hil dbc --controller-id 5``
prints that DBC. ``resdob hil replay bus.log --check`` drives the harness with
the car's frames of a CAN log and checks what it did.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any


def configure(sub: Any) -> None:
    """Add the CAN tool sub-subcommands to ``resdob hil``'s subparsers."""
    from resdob.hil.canlog import FORMATS

    exp = sub.add_parser("export-can", help="write a run log's CAN frames as a candump/ASC/BLF file")
    exp.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    exp.add_argument("file", metavar="FILE.mcap")
    exp.add_argument("--format", choices=tuple(FORMATS), default="log", help="log (candump -l), asc or blf")
    exp.add_argument("-o", "--output", default=None, help="output file (default: FILE with the format's suffix)")
    exp.add_argument("--channel", default="can0", help="channel name written into the log (default: can0)")
    exp.set_defaults(_hil=_export)

    dec = sub.add_parser("decode-can", help="decode a candump/ASC/BLF log with the DBC, keeping extended ids")
    dec.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    dec.add_argument("file", metavar="FILE.log|.asc|.blf")
    dec.add_argument("--controller-id", type=int, default=0, help="VESC controller id (default: 0)")
    dec.add_argument("--dbc", default=None, help="decode with this DBC instead of the project's")
    dec.add_argument("--limit", type=int, default=None, help="print at most this many lines")
    dec.set_defaults(_hil=_decode)

    dbc = sub.add_parser("dbc", help="print (or write) the DBC for a VESC controller id")
    dbc.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    dbc.add_argument("--controller-id", type=int, default=0, help="VESC controller id (default: 0)")
    dbc.add_argument("-o", "--output", default=None, help="write here instead of standard output")
    dbc.add_argument(
        "--cantools-decode-compat",
        action="store_true",
        help="declare SET_RPM/SET_CURRENT_BRAKE as 11-bit frames, only so that `cantools decode` "
        "(which looks every id <= 0x7FF up as 11-bit) finds them; not a true description of the bus",
    )
    dbc.set_defaults(_hil=_dbc)


def add_replay_options(rep: argparse.ArgumentParser) -> None:
    """Options ``hil replay`` needs for a CAN log (an MCAP log carries its own configuration)."""
    rep.add_argument("--method", default="res-dob-cbf", help="CAN log only: method the harness runs")
    rep.add_argument("--controller-id", type=int, default=0, help="CAN log only: VESC controller id")
    rep.add_argument("--record", default=None, metavar="FILE.mcap", help="CAN log only: keep the harness's log here")


def _codec(controller_id: int) -> Any:
    from resdob.firmware_bridge import Codec

    return Codec(controller_id=controller_id)


def _export(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.hil.canlog import FORMATS, export_can

    out = Path(args.output) if args.output else Path(args.file).with_suffix(FORMATS[args.format])
    n = export_can(args.file, out, args.format, channel=args.channel)
    print(f"export-can: {n} frames -> {out}")
    return {"frames": n, "output": str(out), "format": args.format}


def _decode(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.core import InvalidInputError
    from resdob.hil.canlog import decode_can_log, load_dbc

    if args.limit is not None and args.limit < 0:
        raise InvalidInputError(f"--limit must be >= 0, got {args.limit}")
    db = load_dbc(args.dbc) if args.dbc else _codec(args.controller_id).bus_database()
    counts: dict[str, int] = {}
    shown = 0
    for d in decode_can_log(args.file, db):
        key = d.name or "unknown"
        counts[key] = counts.get(key, 0) + 1
        if args.limit is None or shown < args.limit:
            print(d.line())
            shown += 1
    return {"messages": counts, "frames": sum(counts.values())}


def _dbc(args: argparse.Namespace) -> dict[str, Any]:
    text = _codec(args.controller_id).dbc_text(cantools_decode_compat=args.cantools_decode_compat)
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"dbc: controller id {args.controller_id} -> {args.output}")
    else:
        print(text, end="")
    return {"controller_id": args.controller_id, "output": args.output}


def replay(args: argparse.Namespace) -> dict[str, Any]:
    """``hil replay`` of a CAN log: run the harness on its car frames, then replay/check the MCAP it recorded."""
    from dataclasses import replace

    from resdob.hil.canlog import replay_can_log
    from resdob.hil.harness import HarnessConfig
    from resdob.hil.methods import MethodConfig
    from resdob.hil.replay import check_log, replay_log, summarise
    from resdob.hil.session import SessionSpec

    spec = SessionSpec(  # the configs validate the method name and the controller id
        method=replace(MethodConfig(), method=args.method),
        harness=replace(HarnessConfig(), controller_id=args.controller_id),
        interface="canlog",
        emulate=False,
    )
    with tempfile.TemporaryDirectory(prefix="resdob-canlog-") as tmp:
        record = Path(args.record) if args.record else Path(tmp) / "replay.mcap"
        run = replay_can_log(args.file, spec, record)
        print(
            f"harness on {Path(args.file).name}: {run['steps']} steps, {run['frames_in']} car frames in, "
            f"{run['frames_out']} frames out"
        )
        report = (
            check_log(record, tolerance=args.tolerance, barrier_tol=args.barrier_tol)
            if args.check
            else replay_log(record, tolerance=args.tolerance)
        )
    summarise(report)
    out = report.to_dict()
    out["harness_run"] = run
    out["exit_code"] = 0 if report.ok else 1
    print("replay: " + ("OK" if report.ok else f"FAILED ({len(report.failures)} failures)"))
    return out
