"""The ``resdob`` command line: one entry point, one module per subcommand.

Each module in :mod:`resdob.app.commands` defines ``HELP``,
``configure(parser)`` and ``run(args) -> dict``. ``run`` prints human-readable
progress and returns a JSON-ready summary; with ``--json`` that summary is the
last line of output, for scripts. A summary may carry ``"exit_code"``.
Wrong arguments exit with status 2 (argparse), as do inputs rejected with
:class:`~resdob.core.InvalidInputError`.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from resdob.core import ResdobError, json_dumps


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("resdob")
    except PackageNotFoundError:  # a source tree on sys.path without an install
        return "unknown"


COMMANDS = ("train", "eval", "bench", "perf", "hil", "verify")


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every subcommand's options."""
    parser = argparse.ArgumentParser(
        prog="resdob",
        description="Safe RL with residual-model + disturbance-observer robust CBFs (RES-DOB-CBF).",
    )
    parser.add_argument("--version", action="version", version=f"resdob {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        mod = importlib.import_module(f"resdob.app.commands.{name}_cmd")
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        p.add_argument("--json", action="store_true", help="print a JSON summary as the last line of output")
        mod.configure(p)
        p.set_defaults(_module=mod)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        summary = args._module.run(args)
    except ResdobError as err:
        print(f"resdob {args.command}: error: {err}", file=sys.stderr)
        summary = {"command": args.command, "error": str(err), "exit_code": 2}
    except KeyboardInterrupt:
        print(f"resdob {args.command}: interrupted", file=sys.stderr)
        summary = {"command": args.command, "error": "interrupted", "exit_code": 130}
    summary = {"command": args.command, **summary}
    code = int(summary.get("exit_code", 0))
    summary["exit_code"] = code
    if args.json:
        sys.stdout.flush()
        print(json_dumps(summary, sort_keys=True))
    return code


if __name__ == "__main__":
    raise SystemExit(main())
