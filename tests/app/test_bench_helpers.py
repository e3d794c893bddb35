"""Fake cell jobs for the scheduler tests (importable by spawned workers as ``tests.app.test_bench_helpers``).

Each writes a line to ``calls.log`` in its cell folder, so a test can count attempts.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from resdob.app.bench.grid import Cell


def _attempt(cell_dir: Path) -> int:
    cell_dir.mkdir(parents=True, exist_ok=True)
    log = cell_dir / "calls.log"
    with log.open("a") as fh:
        fh.write("call\n")
    return len(log.read_text().splitlines())


def ok_job(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """Always succeeds."""
    n = _attempt(cell_dir)
    return {"kind": cell.kind, "attempt": n, "seed": cell.seed}


def flaky_job(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """Raises on the first attempt of seed-0 cells, succeeds after."""
    n = _attempt(cell_dir)
    if cell.seed == 0 and n == 1:
        raise RuntimeError("injected failure")
    return {"kind": cell.kind, "attempt": n, "seed": cell.seed}


def crashing_job(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """Kills its worker process on the first attempt of seed-0 cells."""
    n = _attempt(cell_dir)
    if cell.seed == 0 and n == 1:
        os._exit(3)
    return {"kind": cell.kind, "attempt": n, "seed": cell.seed}


def always_failing_job(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """Never succeeds."""
    _attempt(cell_dir)
    raise ValueError("always broken")


def blocking_job(cell: Cell, cell_dir: Path) -> dict[str, Any]:
    """Reports ``started <pid>`` on stdout, then blocks for good (a cell that outlives its scheduler)."""
    import threading

    _attempt(cell_dir)
    print(f"started {os.getpid()}", flush=True)
    threading.Event().wait()
    return {}
