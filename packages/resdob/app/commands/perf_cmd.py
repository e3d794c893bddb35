"""``resdob perf``: run benchmark suites and report medians with their spread."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from resdob.core import InvalidInputError, json_dumps

HELP = "Run performance benchmarks (medians with p10/p90) against the project's targets."


def configure(parser: argparse.ArgumentParser) -> None:
    """Add perf's flags."""
    from resdob.app import perf

    parser.add_argument(
        "--suite",
        action="append",
        default=None,
        help=f"suite to run (repeatable); default all of: {', '.join(perf.suite_names())}",
    )
    parser.add_argument("--quick", action="store_true", help="fewer repeats and smaller problems (CI smoke run)")
    parser.add_argument("--out", type=Path, default=None, help="write all measurements to this JSON file")


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Run the chosen suites and print a table."""
    from rich.console import Console
    from rich.table import Table

    from resdob.app import perf

    names = args.suite or perf.suite_names()
    unknown = sorted(set(names) - set(perf.suite_names()))
    if unknown:
        raise InvalidInputError(f"unknown perf suite(s) {unknown}; known: {perf.suite_names()}")
    console = Console(width=max(Console().width, 180))
    results: list[perf.Measurement] = []
    for name in names:
        mod = perf.load(name)
        console.print(f"[bold]suite {name}[/bold]: {mod.DESCRIPTION}")
        results.extend(mod.run(quick=args.quick))
    table = Table(title="resdob perf")
    for col in ("suite", "name", "median", "p10–p90", "unit", "target", "ok"):
        table.add_column(col)
    for m in results:
        ok = {None: "", True: "yes", False: "NO"}[m.meets_target]
        target = "" if m.target is None else f"{'≥' if m.higher_is_better else '≤'}{m.target:g}"
        table.add_row(m.suite, m.name, f"{m.median:.4g}", f"{m.p10:.4g}–{m.p90:.4g}", m.unit, target, ok)
    console.print(table)
    rows = [m.to_dict() for m in results]
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json_dumps(rows, indent=2))
    missed = [m.name for m in results if m.meets_target is False]
    return {"suites": names, "measurements": rows, "targets_missed": missed}
