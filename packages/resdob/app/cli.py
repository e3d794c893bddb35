"""The ``resdob`` command line: one entry point, one module per subcommand.

Each module in :mod:`resdob.app.commands` defines ``HELP``,
``configure(parser)`` and ``run(args) -> dict``. ``run`` prints human-readable
progress and returns a JSON-ready summary; with ``--json`` that summary is the
last line of output, for scripts. A summary may carry ``"exit_code"``.
Wrong arguments exit with status 2 (argparse), as do inputs rejected with
:class:`~resdob.core.InvalidInputError`; a mistyped subcommand, option or
choice gets one line with the closest names (difflib), not the whole usage.

Only the subcommand on the command line is configured: ``configure`` of
``train`` imports the training stack (torch) for its flags, which
``resdob --help`` and the other subcommands never need.
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import re
import sys
from collections.abc import Sequence
from typing import NoReturn

from resdob.core import ResdobError, json_dumps


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("resdob")
    except PackageNotFoundError:  # a source tree on sys.path without an install
        return "unknown"


COMMANDS = ("train", "eval", "bench", "perf", "hil", "verify")

_CHOICE = re.compile(r"invalid choice: '(?P<bad>[^']*)' \(choose from (?P<known>.*)\)")


def _close(word: str, known: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the names of ``known`` closest to ``word``, or nothing."""
    near = difflib.get_close_matches(word, list(known), n=3, cutoff=0.6)
    return f" (did you mean {' or '.join(repr(n) for n in near)}?)" if near else ""


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors that suggest the closest subcommand, option or choice."""

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (did you mean ...?)`` and a pointer to ``--help``; exit 2."""
        m = _CHOICE.search(message)
        if m is not None:
            known = [k.strip().strip("'") for k in m["known"].split(",")]
            message += _close(m["bad"], known)
        self.exit(2, f"{self.prog}: error: {message}\n{self.prog}: see '{self.prog} --help'\n")


def _subcommand(argv: Sequence[str]) -> str | None:
    """The subcommand on the command line (the first argument that is one), if any."""
    for a in argv:
        if a in COMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def build_parser(configure: Sequence[str] | None = None) -> Parser:
    """The parser; ``configure`` names the subcommands whose options to add (default: all).

    An unconfigured subcommand still appears in ``--help`` with its one-line help.
    """
    wanted = COMMANDS if configure is None else tuple(configure)
    parser = Parser(
        prog="resdob",
        description="Safe RL with residual-model + disturbance-observer robust CBFs (RES-DOB-CBF).",
    )
    parser.add_argument("--version", action="version", version=f"resdob {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        mod = importlib.import_module(f"resdob.app.commands.{name}_cmd")
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        if name in wanted:
            p.add_argument("--json", action="store_true", help="print a JSON summary as the last line of output")
            mod.configure(p)
        p.set_defaults(_module=mod, _parser=p)
    return parser


def _deepest(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.ArgumentParser:
    """The (sub-)parser the command line reaches: ``resdob hil run ...`` → ``hil run``'s."""
    current = parser
    for a in argv:
        subs = [act for act in current._actions if isinstance(act, argparse._SubParsersAction)]
        if subs and a in subs[0].choices:
            current = subs[0].choices[a]
    return current


def _unrecognized(parser: argparse.ArgumentParser, argv: Sequence[str], extras: list[str]) -> NoReturn:
    """One line naming the unknown arguments, each with its closest option."""
    target = _deepest(parser, argv)
    options = [o for act in target._actions for o in act.option_strings]
    parts = [a + _close(a.split("=", 1)[0], options) if a.startswith("-") else repr(a) for a in extras]
    target.error("unrecognized arguments: " + ", ".join(parts))


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    command = _subcommand(argv)
    parser = build_parser([] if command is None else [command])
    args, extras = parser.parse_known_args(argv)
    if extras:
        _unrecognized(parser, argv, extras)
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
