"""``resdob bench``: the paper's comparisons as a resumable grid of independent cells.

``resdob bench paper --scale smoke --out runs/bench-smoke`` runs the grid (on
a local Ray instance when Ray is installed, ``--ray-address`` to join a
cluster, ``--no-ray`` for local processes), skips cells already finished in
``--out``, retries failed ones, then writes figures and tables to
``--out/report/``. ``resdob bench report --out DIR`` regenerates the report
from the run data alone. See docs/BENCH.md.
"""

from __future__ import annotations

import argparse
import datetime as dt
import functools
import os
import platform
import shlex
import statistics
import sys
from pathlib import Path
from typing import Any

from resdob.core import InvalidInputError, json_dumps

HELP = "Reproduce the paper's comparisons: grid of methods × tasks × seeds on Ray or local processes, then report."


def configure(parser: argparse.ArgumentParser) -> None:
    """``paper`` and ``report`` sub-subcommands."""
    from resdob.app.bench.ablation import VARIANTS
    from resdob.app.bench.grid import SCALE_NAMES

    sub = parser.add_subparsers(dest="bench_command", required=True, metavar="{paper,estimate,report,ablation}")
    p = sub.add_parser("paper", help="run the paper's grid at a scale, then write the report", description=__doc__)
    p.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    p.add_argument("--scale", choices=SCALE_NAMES, default="smoke", help="grid size (default: smoke)")
    p.add_argument("--out", type=Path, required=True, help="output folder: one sub-folder per cell, report/")
    p.add_argument("--ray-address", default=None, help="join this Ray cluster (default: a local Ray instance)")
    p.add_argument("--workers", type=int, default=2, help="cells run at once (default: 2)")
    p.add_argument("--no-ray", action="store_true", help="run cells in local processes even if Ray is installed")
    p.add_argument("--max-retries", type=int, default=2, help="retries of a failed cell (default: 2)")
    p.add_argument(
        "--dry-run",
        action="store_true",
        help="list the cells and estimate the run's time from a short measurement at the scale's settings; "
        "train nothing else",
    )
    p.add_argument(
        "--no-measure",
        action="store_true",
        help="with --dry-run: estimate from the built-in default throughput instead of measuring (instant, rough)",
    )
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files in the cells' folders")
    p.set_defaults(_bench=_paper)
    e = sub.add_parser(
        "estimate", help="measure per-step throughput at a scale's settings and estimate the grid's wall time"
    )
    e.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    e.add_argument("--scale", choices=SCALE_NAMES, default="small", help="grid to estimate (default: small)")
    e.add_argument("--workers", type=int, default=2, help="cells run at once (default: 2)")
    e.add_argument("--arena-seconds", type=float, default=10.0, help="emulated arena time measured per method")
    e.add_argument("--updates", type=int, default=2, help="policy updates trained per measured task and method")
    e.set_defaults(_bench=_estimate)
    r = sub.add_parser("report", help="regenerate figures and tables from the cell folders in --out")
    r.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    r.add_argument("--out", type=Path, required=True, help="a bench output folder")
    r.set_defaults(_bench=_report)
    a = sub.add_parser(
        "ablation",
        help="learning settings on the same seeds (PointGoal1, paper disturbances): curves and table",
        description="Each variant overrides the training defaults (`old`: the loop before issue 15); docs/LEARNING.md.",
    )
    a.add_argument("--json", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
    a.add_argument("--out", type=Path, required=True, help="output folder: <variant>/<method>/seed<S>/ run folders")
    a.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=["old", "new", "new-adam"])
    a.add_argument("--method", nargs="+", dest="methods", default=["ppo-lag", "res-dob-cbf"], help="methods")
    a.add_argument(
        "--seed", nargs="+", dest="seeds", type=int, default=[0, 1], help="seeds (the same for each variant)"
    )
    a.add_argument("--steps", type=int, default=60_000, help="environment steps per run")
    a.add_argument("--workers", type=int, default=2, help="runs at once (default: 2)")
    a.set_defaults(_bench=_ablation)


def run(args: argparse.Namespace) -> dict[str, Any]:
    """Dispatch to ``paper`` or ``report``."""
    summary: dict[str, Any] = args._bench(args)
    return summary


#: Fallback throughput (env steps/s of one worker; measured on this 2-core machine kind, shared)
#: used for estimates before any cell of a kind has run.
DEFAULT_SIM_RATE = {"ppo-lag": 300.0, "cbf": 200.0, "dob-cbf": 190.0, "res-cbf": 190.0, "res-dob-cbf": 180.0}
DEFAULT_ARENA_RATE = 220.0
DEFAULT_OVERHEAD_S = 4.0


def measured_throughput(results: list[dict[str, Any]]) -> Any:
    """Per-method steps/s and per-cell overhead from finished cells' results (defaults where none)."""
    from resdob.app.bench.grid import Throughput

    sim: dict[str, list[float]] = {}
    arena: list[float] = []
    overhead: list[float] = []
    for r in results:
        res = r["result"]
        rate = res.get("steps_per_s")
        if not rate:
            continue
        if res["kind"] == "sim":
            sim.setdefault(r["cell"]["method"], []).append(rate)
            overhead.append(max(0.0, res["cell_wall_s"] - res["train_wall_s"]))
        else:
            arena.append(rate)
    rates = {m: statistics.median(v) for m, v in sim.items()}
    return Throughput(
        sim_steps_per_s={**DEFAULT_SIM_RATE, **rates},
        arena_steps_per_s=statistics.median(arena) if arena else DEFAULT_ARENA_RATE,
        overhead_s=statistics.median(overhead) if overhead else DEFAULT_OVERHEAD_S,
    ), {"sim_measured": rates, "arena_measured": bool(arena)}


def _estimates(throughput: Any, workers: int) -> dict[str, float]:
    from resdob.app.bench.grid import SCALES, build_grid, estimate_seconds

    return {name: estimate_seconds(build_grid(s), throughput, workers) for name, s in SCALES.items()}


def estimate_worker_counts(workers: int) -> list[int]:
    """The worker counts a dry run estimates for: powers of two up to 16, and ``workers``."""
    return sorted({1, 2, 4, 8, 16, workers})


def format_estimates(
    table: dict[str, list[float]], counts: list[int], *, source: str = "the built-in default throughput"
) -> list[str]:
    """A table of estimated wall time, minutes: one row per scale, one column per worker count."""
    width = max(len(name) for name in table)
    cols = [f"{w} worker{'s' if w != 1 else ''}" for w in counts]
    colw = max(10, *(len(c) for c in cols)) + 1
    lines = [f"estimated wall time, min (from {source}):"]
    lines.append(" " * (width + 2) + "".join(c.rjust(colw) for c in cols))
    for name, secs in table.items():
        lines.append(name.ljust(width + 2) + "".join(f"{v / 60:.1f}".rjust(colw) for v in secs))
    return lines


def _paper(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.app.bench.cells import read_done, run_cell
    from resdob.app.bench.grid import SCALES, build_grid, estimate_seconds, get_scale
    from resdob.app.bench.report import build_report
    from resdob.app.bench.runner import ray_available, run_grid

    if args.workers < 1 or args.max_retries < 0:
        raise InvalidInputError("--workers must be ≥ 1 and --max-retries ≥ 0")
    scale = get_scale(args.scale)
    cells = build_grid(scale)
    use_ray = not args.no_ray and (ray_available() or args.ray_address)
    backend = "ray" if use_ray else "local"
    out: Path = args.out
    print(f"bench paper: scale {scale.name} — {scale.description}")
    print(f"  {len(cells)} cells → {out} on {backend}" + (f" ({args.ray_address})" if args.ray_address else ""))
    if not use_ray and not args.no_ray:
        print("  (Ray is not installed: running in local processes)")
    if args.dry_run:
        for c in cells:
            print(f"  {c.cell_id}")
        if args.no_measure:
            thr, _ = measured_throughput([])
            source = "the built-in default throughput"
        else:
            from resdob.app.bench.throughput import measure

            print(f"  measuring {scale.name}'s settings on {args.workers} processes at once ...", flush=True)
            thr, detail = measure(scale, workers=args.workers, arena_default=DEFAULT_ARENA_RATE)
            for k, v in detail["sim"].items():
                print(f"    {k:28s} {v:7.0f} env steps/s")
            source = f"throughput measured for {scale.name} on {args.workers} processes"
        est = _estimates(thr, args.workers)
        worker_counts = estimate_worker_counts(args.workers)
        table = {name: [estimate_seconds(build_grid(s), thr, w) for w in worker_counts] for name, s in SCALES.items()}
        for line in format_estimates(table, worker_counts, source=source):
            print("  " + line)
        return {
            "scale": scale.name,
            "cells": [c.cell_id for c in cells],
            "estimate_s": est,
            "estimate_s_by_workers": {name: dict(zip(worker_counts, v)) for name, v in table.items()},
            "estimate_source": source,
            "throughput": {
                "sim_steps_per_s": dict(thr.sim_steps_per_s),
                "task_steps_per_s": dict(thr.task_steps_per_s),
                "overhead_s": thr.overhead_s,
            },
            "dry_run": True,
        }
    started = dt.datetime.now(dt.UTC)

    def on_event(kind: str, cell: Any, info: dict[str, Any]) -> None:
        if kind == "done":
            rate = info.get("steps_per_s")
            print(
                f"  done    {cell.cell_id}  {info.get('cell_wall_s', 0):6.1f} s  {rate or 0:7.0f} steps/s", flush=True
            )
        elif kind in ("retry", "failed"):
            print(f"  {kind:7s} {cell.cell_id}: {info.get('error')}", flush=True)
        elif kind == "skipped":
            print(f"  skip    {cell.cell_id} (finished before)", flush=True)

    grid = run_grid(
        cells,
        out,
        backend=backend,  # type: ignore[arg-type]
        workers=args.workers,
        ray_address=args.ray_address,
        max_retries=args.max_retries,
        job=functools.partial(run_cell, tensorboard=not args.no_tensorboard),
        on_event=on_event,
    )
    results = [d for c in cells if (d := read_done(out / c.cell_id)) is not None]
    thr, measured = measured_throughput(results)
    est = _estimates(thr, args.workers)
    manifest = {
        "scale": scale.name,
        "description": scale.description,
        "command": "resdob bench " + " ".join(shlex.quote(a) for a in sys.argv[2:])
        if sys.argv[1:2] == ["bench"]
        else None,
        "backend": backend,
        "ray_address": args.ray_address,
        "workers": args.workers,
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()},
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_s": grid.wall_s,
        "counts": grid.counts(),
        "failures": {o.cell.cell_id: o.failures for o in grid.outcomes if o.failures},
        "throughput": {
            "sim_steps_per_s": dict(thr.sim_steps_per_s),
            "arena_steps_per_s": thr.arena_steps_per_s,
            "overhead_s": thr.overhead_s,
            **measured,
        },
        "estimate_s": est,
    }
    (out / "bench.json").write_text(json_dumps(manifest, indent=2, sort_keys=True))
    report = build_report(out)
    counts = grid.counts()
    print(
        f"bench paper: {counts['done']} run, {counts['skipped']} skipped, {counts['failed']} failed "
        f"in {grid.wall_s:.1f} s; report in {report['report']}"
    )
    print(
        f"  at this run's throughput, on {args.workers} workers: "
        + ", ".join(f"{k} ≈ {v / 60:.0f} min" for k, v in est.items())
        + " (short smoke epochs understate steady-state speed: `resdob bench estimate --scale small` measures it)"
    )
    summary: dict[str, Any] = {**manifest, "report": report["report"], "figures": report["figures"]}
    if counts["failed"]:
        summary["exit_code"] = 1
    return summary


def _estimate(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.app.bench.grid import build_grid, estimate_seconds, get_scale
    from resdob.app.bench.throughput import measure

    if args.workers < 1 or args.updates < 1 or not args.arena_seconds > 0:
        raise InvalidInputError("--workers and --updates must be ≥ 1 and --arena-seconds > 0")
    scale = get_scale(args.scale)
    print(f"bench estimate: scale {scale.name} — {scale.description}")
    print(f"  measuring {args.updates} updates per task and method, {args.workers} at a time ...", flush=True)
    thr, detail = measure(
        scale, workers=args.workers, updates=args.updates, arena_s=args.arena_seconds, arena_default=DEFAULT_ARENA_RATE
    )
    for k, v in detail["sim"].items():
        print(f"  {k:28s} {v:7.0f} env steps/s")
    if "arena" in detail:
        print(f"  arena (median of methods)    {thr.arena_steps_per_s:7.0f} control steps/s")
    cells = build_grid(scale)
    est = estimate_seconds(cells, thr, args.workers)
    print(f"  {len(cells)} cells on {args.workers} workers: about {est / 60:.0f} min ({est / 3600:.2f} h)")
    return {
        "scale": scale.name,
        "cells": len(cells),
        "workers": args.workers,
        "estimate_s": est,
        "throughput": {
            "sim_steps_per_s": dict(thr.sim_steps_per_s),
            "arena_steps_per_s": thr.arena_steps_per_s,
            "overhead_s": thr.overhead_s,
            "task_steps_per_s": dict(thr.task_steps_per_s),
        },
        "measured": detail,
    }


def _ablation(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.app.bench.ablation import format_table, run_ablation
    from resdob.core import METHOD_NAMES

    bad = [m for m in args.methods if m not in METHOD_NAMES]
    if bad:
        raise InvalidInputError(f"unknown method {bad[0]!r}; methods: {', '.join(METHOD_NAMES)}")
    result = run_ablation(
        args.out, variants=args.variants, methods=args.methods, seeds=args.seeds, steps=args.steps, workers=args.workers
    )
    for line in format_table(result):
        print(line)
    return {"table": result["table"], "curves": result["curves"], "runs": len(result["runs"])}


def _report(args: argparse.Namespace) -> dict[str, Any]:
    from resdob.app.bench.report import build_report

    out: Path = args.out
    if not out.is_dir():
        raise InvalidInputError(f"{out}: no such bench folder")
    report = build_report(out)
    print(f"bench report: {report['cells']} cells, {len(report['figures'])} figures → {report['report']}")
    return report
